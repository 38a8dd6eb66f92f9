"""``lanegame compose`` / ``lanegame evaluate``: files and columns with tiny budgets, composite
reuse, metrics on hand-made records, the thesis tables, and one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from lanegame import cli
from lanegame.adapters import registry
from lanegame.evaluation.runs import targets, thesis_tables
from lanegame.evaluation.tables import reference_tables
from lanegame.grid import Records, expert_policy
from lanegame.learning.planning import COLLISION_BUDGET, COLLISION_WEIGHT, weight_ladder
from lanegame.pipeline.compose import EXPERIMENTS
from lanegame.pipeline.evaluate import (
    COLUMNS,
    REPLICATE_COLUMNS,
    EvaluateConfig,
    metrics_from_records,
    metrics_from_replicates,
)
from lanegame.scenarios import load_road

TINY = ["--iterations", "4", "--refresh-every", "2"]


@pytest.fixture(autouse=True)
def only_my_commands(monkeypatch):
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.compose",
                                           "lanegame.cli.evaluate"))


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code, err, *needles):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lanegame: error: "), err
    for n in needles:
        assert n in lines[0], lines[0]


def _wrote(stdout: str, out) -> set[str]:
    """The files evaluate's "wrote" line names, each checked to exist in ``out``."""
    line = next(x for x in stdout.splitlines() if x.startswith(f"wrote {out}/"))
    names = set(line.removeprefix(f"wrote {out}/").split(", "))
    missing = [n for n in names if not (out / n.rstrip("/")).exists()]
    assert not missing, f"the wrote line names files that are not there: {missing}"
    return names


def test_compose_writes_everything(capsys, tmp_path, basis_dir):
    out = tmp_path / "c"
    code, stdout, _ = run(capsys, "compose", "road1", "--basis", str(basis_dir), "--use",
                          "R7,R8,R2", *TINY, "--out", str(out))
    assert code == 0, stdout
    for f in ("weights.csv", "game_values.csv", "games.csv", "nature.csv", "worst_case.csv",
              "composite.npz", "composite_purified.npz", "composite_assigned.npz",
              "composite_gpi.npz", "composite_gated.npz", "gate.csv", "gate.npz",
              "assignment.csv", "figure.png", "manifest.json"):
        assert (out / f).is_file(), f
    w = pd.read_csv(out / "weights.csv")
    assert list(w.columns) == ["iteration", "region", "player", "strategy", "weight"]
    assert len(w) == 5 * 2 * 3 and set(w.strategy) == {"R7", "R8", "R2"}
    sums = w.groupby(["iteration", "region"]).weight.sum()
    np.testing.assert_allclose(sums, 1.0)
    gv = pd.read_csv(out / "game_values.csv")
    assert len(gv) == 4 * 2
    games = pd.read_csv(out / "games.csv")
    assert {"lp_value", "mw_value", "mw_check"} <= set(games.columns)
    nat = pd.read_csv(out / "nature.csv")
    assert len(nat) == 12 * 8  # 5 composites + 3 primitives, 12 processes
    worst = pd.read_csv(out / "worst_case.csv")
    assert list(worst.policy) == ["composite", "composite-purified", "composite-assigned",
                                  "composite-gpi", "composite-gated", "R7", "R8", "R2"]
    for _, row in worst.iterrows():
        assert row.reward_per_step == pytest.approx(
            nat[nat.policy == row.policy].reward_per_step.min())
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["composition"]["iterations"] == 4
    assert man["config"]["composition"]["collision_weight"] == COLLISION_WEIGHT
    assert man["config"]["composition"]["collision_budget"] == COLLISION_BUDGET
    assert "worst case" in stdout
    # the assignment search: one primitive per region, its cost in the manifest, and a
    # composite at least as good as each primitive on the exact road model
    asg = pd.read_csv(out / "assignment.csv")
    assert list(asg.segment) == [1, 2] and set(asg.primitive) <= {"R7", "R8", "R2"}
    search = man["assignment_search"]["composite-assigned"]
    assert search["evaluations"] >= 3 + 1 and search["seconds"] >= 0
    base = nat[nat.process == "p0.5-uniform"].set_index("policy").reward_per_step
    assert base["composite-assigned"] >= base[["R7", "R8", "R2"]].max() - 1e-9
    assert base["composite-assigned"] >= base["composite-purified"] - 1e-9
    assert "composite-assigned:" in stdout and "exact evaluations" in stdout
    # the state-level composites: their cost and measured discounted guarantee in the
    # manifest, the gate as shares per region, and never below a primitive on the grid
    for name in ("composite-gpi", "composite-gated"):
        st = man["state_composition"][name]
        assert st["guarantee_margin"] >= -1e-9 and st["seconds"] >= 0
        assert st["peak_memory_mb"] > 0 and st["exact_evaluations"] >= 5 + 2
        assert st["reward_per_step"] == pytest.approx(base[name], abs=1e-6)
        # the default criterion: the first weight of the ladder that meets the budget
        assert st["collision_weight"] in weight_ladder(COLLISION_WEIGHT, COLLISION_BUDGET)
        assert st["collision_rate"] <= COLLISION_BUDGET or st["collision_weight"] == 64.0
        assert f"{name}:" in stdout
    assert man["state_composition"]["composite-gpi"]["library"] == [
        "composite-assigned", "composite-purified", "R7", "R8", "R2"]
    gate = pd.read_csv(out / "gate.csv")
    assert set(gate.composite) == {"composite-gpi", "composite-gated"}
    shares = gate.groupby(["composite", "region"])[["state_share", "occupancy_share"]].sum()
    np.testing.assert_allclose(shares.to_numpy(), 1.0)
    assert set(gate[gate.composite == "composite-gated"].member) <= {"R7", "R8", "R2"}
    g = np.load(out / "gate.npz")
    assert g["gate"].shape == g["gpi_member"].shape == (1546, 5, 10)  # (C, L, N)
    assert g["gate"].max() < 3 and g["gpi_member"].max() < 5
    assert list(g["primitives"]) == ["R7", "R8", "R2"]
    assert g["gated_occupancy"].shape == (10, 5, 3)
    assert g["gated_occupancy"].sum() == pytest.approx(1.0)


def test_compose_experiment_and_listing(capsys, tmp_path, basis_dir):
    code, stdout, _ = run(capsys, "compose", "--list-experiments")
    assert code == 0 and all(e.id in stdout for e in EXPERIMENTS)
    assert len(EXPERIMENTS) == 11
    out = tmp_path / "e"
    code, _, _ = run(capsys, "compose", "--experiment", "road1-R7R8", "--basis",
                     str(basis_dir), *TINY, "--values", "thesis", "--out", str(out))
    assert code == 0
    assert set(pd.read_csv(out / "weights.csv").strategy) == {"R7", "R8"}


def test_evaluate_files_columns_and_reuse(capsys, tmp_path, basis_dir):
    out = tmp_path / "ev"
    args = ["evaluate", "--basis", str(basis_dir), "--roads", "road1", "--steps", "60",
            "--replicates", "3", *TINY, "--no-nature-table", "--out", str(out)]
    code, stdout, _ = run(capsys, *args)
    assert code == 0
    assert _wrote(stdout, out) >= {"front.csv", "model_check.csv", "manifest.json"}
    m = pd.read_csv(out / "metrics.csv")
    assert tuple(m.columns) == COLUMNS
    assert list(m.policy) == ["composite-assigned", "composite-gpi", "composite-gated",
                              "composite", "composite-purified",
                              "optimal", "expert"] + [f"R{i}" for i in range(1, 9)]
    # the equal-weights optimum is the ceiling of every policy's exact long-run reward; the
    # oracle, optimised with the collision weight, reaches it up to what its fewer
    # collisions cost
    gaps = pd.read_csv(out / "gaps.csv")
    assert list(gaps.policy) == list(m.policy)
    ex = gaps.set_index("policy").exact_reward_per_step
    ceiling = gaps.optimal_reward_per_step.iloc[0]
    assert (ex <= ceiling + 1e-9).all() and ex["optimal"] >= ceiling - 0.01
    g = gaps.set_index("policy").gap_closed
    assert g["optimal"] <= 1.0 + 1e-9 and (g <= 1.0 + 1e-9).all()
    assert (gaps.random_reward_per_step < ex.min()).all()  # every policy beats random here
    search = pd.read_csv(out / "assignment_search.csv")
    assert list(search.composite) == ["composite-assigned"] and search.evaluations[0] >= 9
    assert search.reward_per_step[0] == pytest.approx(ex["composite-assigned"], abs=1e-6)
    assert (m.steps == 60).all() and (m.replicates == 3).all() and (m.backend == "grid").all()
    assert m.exact_off_paved_rate.between(0, 1).all()
    assert pd.read_parquet(out / "metrics.parquet").shape == m.shape
    c1 = pd.read_csv(out / "table_c1.csv", index_col=0)
    assert list(c1.columns) == ["road1", "road1 thesis"]
    assert c1.at["composite", "road1 thesis"] == pytest.approx(0.4009)
    for f in ("table_c2.csv", "tables.md", "figure_4_24.png", "figure_4_25.png",
              "manifest.json", "composites/road1.npz"):
        assert (out / f).is_file(), f
    assert "composite against the best primitive (paired 95% t interval" in stdout
    assert "of 1 roads" in stdout
    # one row per drive; metrics.csv is its summary (means, Student-t half-widths)
    reps = pd.read_csv(out / "replicates.csv")
    assert list(reps.columns) == list(REPLICATE_COLUMNS)
    assert len(reps) == 3 * len(m) and set(reps.replicate) == {0, 1, 2}
    pd.testing.assert_frame_equal(pd.read_parquet(out / "replicates.parquet"), reps)
    # common random numbers: replicate j has one seed whatever the policy
    assert (reps.groupby("replicate").seed.nunique() == 1).all()
    summary = metrics_from_replicates(reps)
    for c in ("off_paved_rate", "reward_per_step", "reward_ci95", "collision_ci95"):
        np.testing.assert_allclose(summary[c], m[c], rtol=1e-12, atol=1e-15)
    comp = pd.read_csv(out / "comparisons.csv")
    assert {"road", "backend", "traffic", "policy", "baseline", "diff", "diff_low",
            "diff_high", "verdict"} <= set(comp.columns)
    assert set(comp.policy) == {"composite-assigned", "composite-gpi", "composite-gated",
                                "composite", "composite-purified"}
    assert set(comp.baseline) == {f"R{i}" for i in range(1, 9)}
    assert comp.groupby("policy").best.sum().eq(1).all()
    assert set(comp.verdict) <= {"better", "worse", "tied", "equivalent"}
    agg = pd.read_csv(out / "aggregates.csv")
    assert {"mean_reward", "p_beats_best", "mean_gap_closed"} <= set(agg.statistic)
    # a second run into the same directory is refused; with --resume it reuses the composite
    # (same basis hash and settings): same numbers
    stamp = (out / "composites" / "road1.npz").stat().st_mtime_ns
    code, _, err = run(capsys, *args)
    assert code == 2 and "holds a previous run" in err
    code, _, _ = run(capsys, *args, "--resume")
    assert code == 0
    assert (out / "composites" / "road1.npz").stat().st_mtime_ns == stamp
    pd.testing.assert_frame_equal(pd.read_csv(out / "metrics.csv"), m)


def test_evaluate_with_calibrated_traffic(capsys, tmp_path, basis_dir):
    cal = tmp_path / "calibration.json"
    cal.write_text(json.dumps({"spawn_probability": 0.0, "lane_weights": [1, 1, 1, 1, 1]}))
    out = tmp_path / "evc"
    code, _, _ = run(capsys, "evaluate", "--basis", str(basis_dir), "--roads", "road1",
                     "--steps", "40", "--replicates", "2", *TINY, "--no-nature-table",
                     "--calibrated", str(cal),
                     "--out", str(out))
    assert code == 0
    m = pd.read_csv(out / "metrics.csv")
    assert (m.collision_rate == 0).all() and (m.exact_collision_rate.abs() < 1e-12).all()


@pytest.mark.parametrize("content,needle", [
    (None, "no such file"),
    ("{not json", "not a JSON file"),
    ('{"spawn_probability": 1.5, "lane_weights": [1, 1, 1, 1, 1]}', "spawn_probability"),
    ('{"spawn_probability": 0.5, "lane_weights": [1, -1]}', "lane_weights"),
    ('{"spawn_probability": 0.5, "lane_weights": [1, 1]}', "2 weights"),
])
def test_bad_calibration_file(capsys, tmp_path, basis_dir, content, needle):
    cal = tmp_path / "cal.json"
    if content is not None:
        cal.write_text(content)
    out = tmp_path / "never"
    code, _, err = run(capsys, "evaluate", "--basis", str(basis_dir), "--roads", "road1",
                       *TINY, "--calibrated", str(cal), "--out", str(out))
    one_line_error(code, err, needle)
    assert not out.exists()  # validated before anything is written


def test_bad_basis_and_use(capsys, tmp_path, basis_dir):
    code, _, err = run(capsys, "compose", "road1", "--basis", str(tmp_path / "missing"),
                       "--out", str(tmp_path / "o1"))
    one_line_error(code, err, "--basis", "no such directory")
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run(capsys, "evaluate", "--basis", str(empty), "--out", str(tmp_path / "o2"))
    one_line_error(code, err, "no policies")
    code, _, err = run(capsys, "compose", "road1", "--basis", str(basis_dir), "--use", "R1,R9",
                       "--out", str(tmp_path / "o3"))
    one_line_error(code, err, "--use", "R9")
    assert not (tmp_path / "o3").exists()
    code, _, err = run(capsys, "compose", "--experiment", "nope", "--basis", str(basis_dir),
                       "--out", str(tmp_path / "o4"))
    one_line_error(code, err, "--experiment", "nope")
    f = tmp_path / "file"
    f.write_text("x")
    code, _, err = run(capsys, "compose", "road1", "--basis", str(basis_dir), *TINY,
                       "--out", str(f))
    one_line_error(code, err, "--out", "existing file")
    assert f.read_text() == "x"


def test_metrics_from_records_known_answer():
    # 2 replicates x 4 steps: replicate 0 off-paved twice and one collision
    terrain = np.array([[0.5, 0.5], [-1.0, 0.5], [-1.0, 0.5], [0.5, 0.5]], dtype=np.float32)
    collision = np.array([[False, False], [True, False], [False, False], [False, False]])
    z = np.zeros((4, 2), dtype=np.int8)
    rec = Records(z, z, z, z, z, terrain, collision, z)
    m = metrics_from_records([rec])
    assert m["off_paved_rate"] == pytest.approx(0.25)
    assert m["collision_rate"] == pytest.approx(0.125)
    # replicate 0: (1 - 2 - 1.5 + 1 + ... ) per step; replicate 1: 1.0 per step
    r0 = np.mean([0.5 + 0.5, -1.0 - 1.0, -1.0 + 0.5, 0.5 + 0.5])
    assert m["reward_per_step"] == pytest.approx((r0 + 1.0) / 2)
    # the Student-t half-width with one degree of freedom: t_{0.975,1} = 12.706
    assert m["reward_ci95"] == pytest.approx(12.7062 * np.std([r0, 1.0], ddof=1) / np.sqrt(2),
                                             rel=1e-4)


def test_one_replicate_is_refused():
    with pytest.raises(ValueError, match="at least 2 .*two drives"):
        EvaluateConfig(replicates=1)
    EvaluateConfig(replicates=2)


def test_evaluate_refuses_one_replicate(capsys, tmp_path, basis_dir):
    code, _, err = run(capsys, "evaluate", "--basis", str(basis_dir), "--roads", "road1",
                       "--replicates", "1", "--out", str(tmp_path / "never"))
    one_line_error(code, err, "--replicates", "at least 2 drives")
    assert not (tmp_path / "never").exists()


def test_reference_tables_and_targets():
    ref = reference_tables()
    assert ref["off_paved_rate"].shape == (9, 11)
    assert ref["collision_rate"].at["R3", "road1"] == pytest.approx(0.0582)
    # Table C.1: the thesis's composite is best on 5 of the 11 roads (road1, 6, 7, 10, 11;
    # the issue text says 6, the table's numbers say 5)
    t = ref["off_paved_rate"]
    best = [r for r in t.columns if t.at["composite", r] <= t[r].drop("composite").min()]
    assert best == ["road1", "road6", "road7", "road10", "road11"]
    rows = []
    for road, comp, prim in (("road1", 0.8, 0.7), ("road2", 0.5, 0.7)):
        for pol, reward in (("composite", comp), ("R1", prim)):
            rows.append({"road": road, "policy": pol, "reward_per_step": reward,
                         "reward_ci95": 0.01, "off_paved_rate": 1 - reward,
                         "collision_rate": 0.0})
    m = pd.DataFrame(rows)
    tg = targets(m)
    assert tg["reward_ok"] == 1 and tg["off_paved_best"] == 1 and tg["roads"] == 2
    tabs = thesis_tables(m)
    assert list(tabs["c1"].columns) == ["road1", "road1 thesis", "road2", "road2 thesis"]


def test_backend_registry():
    assert set(registry.BACKENDS) == {"grid", "highway", "sumo"}
    from lanegame.errors import UserError

    with pytest.raises(UserError, match="unknown backend"):
        registry.get_backend("carla")
    road = load_road("R1")
    pol = expert_policy(road.terrain, 5)
    a = registry.drive("grid", road, pol, 30, [5, 6, 7])
    b = registry.drive("grid", road, pol, 30, [5, 6, 7])
    assert a[0].lane.shape == (30, 3)
    np.testing.assert_array_equal(a[0].lane, b[0].lane)


@pytest.mark.parametrize("opt,value,needle", [("--refresh-every", "0", "--refresh-every"),
                                              ("--gain-scale", "0", "--gain-scale"),
                                              ("--iterations", "0", "--iterations")])
def test_bad_composition_options(capsys, tmp_path, basis_dir, opt, value, needle):
    code, _, err = run(capsys, "compose", "road1", "--basis", str(basis_dir), opt, value,
                       "--out", str(tmp_path / "o"))
    one_line_error(code, err, needle)
    assert not (tmp_path / "o").exists()


@pytest.mark.highway
def test_evaluate_on_highway_renders_frames(capsys, tmp_path, basis_dir):
    out, frames = tmp_path / "ev", tmp_path / "frames"
    code, stdout, _ = run(capsys, "evaluate", "--basis", str(basis_dir), "--roads", "road1",
                          "--backend", "highway", "--steps", "12", "--replicates", "2", *TINY,
                          "--no-nature-table", "--render", str(frames), "--out", str(out))
    assert code == 0
    m = pd.read_csv(out / "metrics.csv")
    assert (m.backend == "highway").all() and (m.steps == 12).all()
    assert m.exact_off_paved_rate.isna().all()  # no exact model of a simulator
    # and no exact front or model check: the "wrote" line names only what is there
    assert not _wrote(stdout, out) & {"front.csv", "model_check.csv"}
    pngs = sorted((frames / "road1").glob("*.png"))
    assert len(pngs) >= 2 and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert "rendered" in stdout


def test_render_needs_the_highway_backend(capsys, tmp_path, basis_dir):
    code, _, err = run(capsys, "evaluate", "--basis", str(basis_dir), "--roads", "road1",
                       "--render", str(tmp_path / "f"), "--out", str(tmp_path / "ev"))
    one_line_error(code, err, "--render", "highway")
    assert not (tmp_path / "ev").exists()


def _csvs(d):
    """Every CSV of a run directory, by relative path; the wall-clock columns (``seconds``,
    which differ between any two runs) left out."""
    out = {}
    for p in sorted(d.rglob("*.csv")):
        t = pd.read_csv(p)
        out[str(p.relative_to(d))] = t.drop(columns=[c for c in t.columns if c == "seconds"])
    return out


def test_interrupted_evaluate_keeps_finished_roads_and_resume_drives_the_rest(
        capsys, tmp_path, basis_dir, monkeypatch):
    """Ctrl-C after the first of three roads keeps that road; --resume drives only the other
    two, and every table equals an uninterrupted run's."""
    from lanegame.pipeline import evaluate

    args = ["evaluate", "--basis", str(basis_dir), "--roads", "road1", "road2", "road3",
            "--steps", "40", "--replicates", "3", *TINY, "--no-nature-table"]
    code, _, _ = run(capsys, *args, "--out", str(tmp_path / "full"))
    assert code == 0
    real, driven = evaluate.evaluate_road, []

    def interrupted(road, *a, **k):
        driven.append(road.name)
        if len(driven) == 2:
            raise KeyboardInterrupt  # Ctrl-C while the second road drives
        return real(road, *a, **k)

    monkeypatch.setattr(evaluate, "evaluate_road", interrupted)
    part = tmp_path / "part"
    code, _, err = run(capsys, *args, "--out", str(part))
    # one line: the interruption and where the finished road is kept
    assert code == 130 and [x for x in err.splitlines() if "lanegame: " in x] == [
        f"lanegame: interrupted; the unfinished run is kept in {part}.incomplete "
        f"(--resume finishes it)"]
    assert not part.exists()
    assert sorted(p.name for p in (tmp_path / "part.incomplete" / ".finished-roads").iterdir()
                  ) == ["road1.pkl"]
    driven.clear()
    monkeypatch.setattr(evaluate, "evaluate_road",
                        lambda road, *a, **k: (driven.append(road.name), real(road, *a, **k))[1])
    code, _, err = run(capsys, *args, "--out", str(part), "--resume")
    assert code == 0, err
    assert driven == ["road2", "road3"]
    assert "1 of 3 roads already evaluated (road1)" in err
    assert not (part / ".finished-roads").exists() and not (tmp_path / "part.incomplete").exists()
    full, resumed = _csvs(tmp_path / "full"), _csvs(part)
    assert list(resumed) == list(full) and len(full) > 10
    for name, table in full.items():
        pd.testing.assert_frame_equal(resumed[name], table, check_exact=True, obj=name)
