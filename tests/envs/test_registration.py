"""Every lanegame environment id works after ``import lanegame``, which imports neither
highway-env nor SUMO; the ``"module:id"`` form works from a fresh interpreter."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

SIMULATORS = ("highway_env", "libsumo", "sumolib", "traci", "pygame")


def run_fresh(code: str) -> dict:
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                       text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_import_lanegame_registers_every_id_without_simulators():
    found = run_fresh(f"""
        import json, sys
        import lanegame
        from gymnasium.envs.registration import registry
        ids = sorted(k for k in registry if k.startswith("lanegame/"))
        specs = {{k: [str(registry[k].entry_point), str(registry[k].vector_entry_point)]
                 for k in ids}}
        loaded = sorted(m for m in sys.modules if m.split(".")[0] in {SIMULATORS!r})
        heavy = sorted(m for m in ("lanegame.grid", "lanegame.adapters", "scipy")
                       if m in sys.modules)
        print(json.dumps({{"ids": ids, "specs": specs, "loaded": loaded, "heavy": heavy}}))
        """)
    assert found["ids"] == ["lanegame/GridRoad-v0", "lanegame/TerrainHighway-v0"]
    assert found["loaded"] == []  # registering imports no simulator
    assert found["heavy"] == []  # nor the grid's numerics: string entry points only
    assert found["specs"]["lanegame/GridRoad-v0"] == [
        "lanegame.envs.grid_road:GridRoadEnv", "lanegame.envs.vector:GridRoadVectorEnv"]
    assert found["specs"]["lanegame/TerrainHighway-v0"][0] == (
        "lanegame.adapters.highway:TerrainHighwayEnv")


def test_module_colon_id_form_from_a_fresh_interpreter():
    found = run_fresh("""
        import json, sys
        import gymnasium as gym
        env = gym.make("lanegame:lanegame/GridRoad-v0", road="road6")
        obs, _ = env.reset(seed=0)
        vec = gym.make_vec("lanegame:lanegame/GridRoad-v0", num_envs=3, road="R1",
                           vectorization_mode="vector_entry_point")
        vobs, _ = vec.reset(seed=0)
        print(json.dumps({"obs": obs.tolist(), "vec": list(vobs.shape),
                          "highway": "highway_env" in sys.modules}))
        """)
    assert len(found["obs"]) == 8 and found["vec"] == [3, 8] and not found["highway"]


@pytest.mark.highway
def test_terrain_highway_after_import_lanegame():
    found = run_fresh("""
        import json
        import gymnasium as gym
        import lanegame
        env = gym.make("lanegame/TerrainHighway-v0", road="R3")
        obs, _ = env.reset(seed=0)
        _o, reward, _te, _tr, info = env.step(1)
        from lanegame.adapters.highway import TerrainHighwayEnv
        print(json.dumps({"cls": isinstance(env.unwrapped, TerrainHighwayEnv),
                          "features": sorted(info["features"]), "reward": reward}))
        """)
    assert found["cls"]
    assert found["features"] == ["lane_1", "lane_2", "lane_3", "lane_4", "lane_5",
                                 "no_collision"]


def test_import_lanegame_without_gymnasium():
    found = run_fresh("""
        import json, sys
        sys.modules["gymnasium"] = None  # as if gymnasium were not installed
        import lanegame
        from lanegame.envs import register_envs
        from lanegame.grid import RoadModel  # the grid works without it
        print(json.dumps({"registered": register_envs()}))
        """)
    assert found == {"registered": False}
