"""Bad input and environment faults, across every command: one table of cases.

Each case runs ``lanegame`` (in this process, through ``cli.main``) inside a work directory
that holds the inputs (roads, a tiny basis, run directories, damaged files) and asserts:

* the exit status: 2 for bad input, 1 for a fault of the environment (an unwritable path);
* exactly one line on stderr, starting ``lanegame: error:``, holding the case's needles;
* no traceback and no internal-error line (the crash guard of ``lanegame.cli``);
* nothing changed in the work directory: the same files, sizes, modes and times after the
  run as before it (the run-directory rule of ``lanegame.runio``).

A few cases that need the console script itself (a closed pipe, the exit status seen by the
shell) run in a subprocess at the end.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lanegame import cli
from lanegame.scenarios.catalogue import SUITES_DIR

ROAD4 = ('name = "four"\nlanes = 4\nregion_length = 5\nspawn_probability = 0.5\n'
         'terrain = """\n' + "#..#\n" * 10 + '"""\n')


def _big(lanes: int, d: int, name: str) -> str:
    row = "#" + "." * (lanes - 2) + "#\n"
    return (f'name = "{name}"\nlanes = {lanes}\nregion_length = {d}\nspawn_probability = 0.5\n'
            f'terrain = """\n{row * d}"""\n')


def _suite(roads: str = '["R1"]', settings: str = "steps = 10\nreplicates = 2\n",
           extra: str = "") -> str:
    return (f'name = "s"\nbasis = ["R1", "R2"]\nroads = {roads}\n[batch]\nkind = "grid-expert"\n'
            f'backends = ["grid"]\n[batch.settings]\n{settings}{extra}')


SCENARIO = SUITES_DIR.parent / "sumo" / "five_lane.sumocfg"

METRIC_HEADER = ("road,policy,backend,steps,replicates,off_paved_rate,off_paved_ci95,"
                 "collision_rate,collision_ci95,reward_per_step,reward_ci95\n")


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """The inputs every case may use (built once; the cases must leave them unchanged)."""
    w = tmp_path_factory.mktemp("bad-input")
    (w / "four.toml").write_text(ROAD4)
    (w / "big12.toml").write_text(_big(12, 10, "big12"))
    (w / "big8.toml").write_text(_big(8, 10, "big8"))
    (w / "bom.toml").write_bytes(b"\xef\xbb\xbf" + _big(5, 5, "bom").encode())
    (w / "afile").write_text("a file, not a directory\n")
    (w / "userdir").mkdir()
    (w / "userdir" / "notes.txt").write_text("not a lanegame run\n")
    # a tiny basis (R1, R2), which is also "a previous run" for --out
    code = cli.main(["basis", "R1", "R2", "--demos", "4", "--demo-steps", "50",
                     "--iterations", "2", "--no-figures", "--out", str(w / "basis")])
    assert code == 0
    for name, damage in (("trunc", lambda b: b[: len(b) // 3]), ("garbage", lambda b: b"x" * 99)):
        (w / name / "policies").mkdir(parents=True)
        shutil.copy(w / "basis" / "policies" / "R1.npz", w / name / "policies" / "R1.npz")
        data = (w / "basis" / "policies" / "R2.npz").read_bytes()
        (w / name / "policies" / "R2.npz").write_bytes(damage(data))
    # report inputs: a non-numeric metrics cell; a calibration.json without its fields
    (w / "nonnum").mkdir()
    (w / "nonnum" / "metrics.csv").write_text(
        METRIC_HEADER + "road1,R1,grid,10,2,0.1,0.01,0.0,0.0,0.5,0.01\n"
                        "road1,R2,grid,10,2,abc,0.01,0.0,0.0,0.5,0.01\n")
    (w / "nocal").mkdir()
    (w / "nocal" / "metrics.csv").write_text(
        METRIC_HEADER + "road1,R1,grid,10,2,0.1,0.01,0.0,0.0,0.5,0.01\n")
    (w / "nocal" / "calibration.json").write_text(json.dumps({"backend": "sumo"}))
    (w / "nofields.json").write_text(json.dumps({"backend": "sumo"}))
    # an evaluate run whose metrics.csv holds its header only (an evaluate run has no ledger)
    (w / "norows").mkdir()
    (w / "norows" / "metrics.csv").write_text(METRIC_HEADER)
    (w / "norows" / "manifest.json").write_text(json.dumps({"command": "evaluate"}))
    (w / "zerobytes").mkdir()
    (w / "zerobytes" / "metrics.csv").write_text("")
    # two files that define the same road name
    (w / "dup_a.toml").write_text(_big(5, 5, "dupe"))
    (w / "dup_b.toml").write_text(_big(5, 5, "dupe").replace("#", "."))
    # a SUMO scenario whose routes hold no vehicle
    (w / "empty").mkdir()
    for f in ("five_lane.sumocfg", "five_lane.net.xml"):
        shutil.copy(SCENARIO.parent / f, w / "empty" / f)
    (w / "empty" / "five_lane.rou.xml").write_text(
        '<routes>\n  <vType id="car"/>\n  <route id="r" edges="approach"/>\n'
        '  <flow id="f" type="car" route="r" begin="0" end="10" number="0"/>\n</routes>\n')
    (w / "dangling").symlink_to(w / "nowhere")
    # a road file a script truncated (or never wrote) before lanegame read it
    (w / "emptyfile.toml").write_text("")
    (w / "cut.toml").write_text(ROAD4[:7])
    # a finished compose run given where a basis belongs
    (w / "composed").mkdir()
    (w / "composed" / ".lanegame-run").write_text(json.dumps({"command": "compose"}))
    (w / "composed" / "manifest.json").write_text(json.dumps({"command": "compose"}))
    (w / "composed" / "composite.npz").write_bytes(b"")
    # suites a careless script writes
    for name, text in {
        "s-rep1": _suite(settings="steps = 10\nreplicates = 1\n"),
        "s-repstr": _suite(settings='steps = 10\nreplicates = "20"\n'),
        "s-repbool": _suite(settings="steps = 10\nreplicates = true\n"),
        "s-repsweep": _suite(settings="steps = 10\nreplicates = [20, 1]\n"),
        "s-steps0": _suite(settings="steps = 0\nreplicates = 2\n"),
        "s-quick1": _suite(extra="[batch.quick]\nreplicates = 1\n"),
        "s-duproad": _suite(roads='["road1", "road2", "road1"]'),
        "s-budget": _suite(settings="steps = 1000000000000\nreplicates = 20\n"),
        "s-float": _suite(settings="steps = 10.5\nreplicates = 2\n"),
        "s-cw": _suite(settings="steps = 10\nreplicates = 2\ncollision_weight = 0.5\n"),
        "s-cb": _suite(settings="steps = 10\nreplicates = 2\ncollision_budget = -1\n"),
        "s-coll-tol": _suite(settings="steps = 10\nreplicates = 2\n"
                                      "collision_tolerance = -0.001\n"),
    }.items():
        (w / f"{name}.toml").write_text(text)
    thesis = (SUITES_DIR / "thesis.toml").read_text()
    (w / "typo.toml").write_text(thesis.replace("[batch.settings]\n",
                                                "[batch.settings]\nreplicats = 2\n"))
    # the third round: a basis of every thesis basis road (R3..R8 the expert's tables beside
    # the learned R1 and R2), the same without R1; a folder that holds a road and a suite file
    from lanegame.evaluation.files import write_policy
    from lanegame.grid import expert_policy
    from lanegame.scenarios import load_road

    for i in range(3, 9):
        write_policy(expert_policy(load_road(f"R{i}").terrain, 5, name=f"R{i}"),
                     w / "basis" / "policies" / f"R{i}.npz")
    (w / "noR1" / "policies").mkdir(parents=True)
    for i in range(2, 9):
        shutil.copy(w / "basis" / "policies" / f"R{i}.npz", w / "noR1" / "policies")
    (w / "inputs").mkdir()
    (w / "inputs" / "four.toml").write_text(ROAD4)
    (w / "inputs" / "s.toml").write_text(_suite())
    (w / "s-manyreps.toml").write_text(_suite(settings="steps = 2\nreplicates = 5000000\n"))
    _damaged_demonstrations(w)
    return w


def _damaged_demonstrations(w: Path) -> None:
    """The third round's inputs: demonstration sets damaged after they were written (an
    episode's arrow file cut short, emptied, an episode directory gone), key files that are
    binary or out of time order, policy archives without a policy."""
    assert cli.main(["demos", "R3", "--episodes", "3", "--steps", "20", "--out",
                     str(w / "set")]) == 0
    data = Path("minari", "lanegame", "R3", "expert-v0", "data")
    for name in ("set-cut", "set-empty", "set-gone"):
        shutil.copytree(w / "set", w / name)
    arrow = w / "set-cut" / data / "1" / "part-0.arrow"
    arrow.write_bytes(arrow.read_bytes()[: arrow.stat().st_size // 2])
    (w / "set-empty" / data / "0" / "part-0.arrow").write_bytes(b"")
    shutil.rmtree(w / "set-gone" / data / "2")
    (w / "binary.keys").write_bytes(bytes(range(256)))
    (w / "unordered.keys").write_text("# a press moved by hand\n2 left\n9 right\n5 left\n")
    np.savez(w / "wrongkeys.npz", weights=np.zeros(3))
    np.save(w / "lone.npy", np.zeros(3))
    shutil.copy(w / "lone.npy", w / "lone.npz")


def snapshot(root: Path) -> dict[str, tuple]:
    out = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        out[str(p.relative_to(root))] = (st.st_mode, st.st_size if p.is_file() else 0,
                                         st.st_mtime_ns if p.is_file() else 0)
    return out


B = "--basis=basis"
# (id, argv, exit status, needles in the one line)
CASES = [
    # roads
    ("roads-unknown", ["roads", "nosuchroad"], 2, ["nosuchroad"]),
    ("roads-bom", ["roads", "bom.toml"], 2, ["byte-order mark"]),
    ("roads-png-file", ["roads", "R3", "--png", "afile"], 2, ["afile", "existing file"]),
    ("roads-png-empty", ["roads", "R3", "--png", ""], 2, ["--png", "empty path"]),
    ("roads-png-userdir", ["roads", "R3", "--png", "userdir", "--overwrite"], 2,
     ["not a lanegame run"]),
    ("roads-png-proc", ["roads", "R3", "--png", "/proc/x"], 1, ["/proc/x", "cannot create"]),
    # demo
    ("demo-seed", ["demo", "R3", "--seed", "-1"], 2, ["--seed", "-1"]),
    ("demo-parent-file", ["demo", "R3", "--out", "afile/sub"], 2, ["afile", "is a file"]),
    ("demo-out-empty", ["demo", "R3", "--out", ""], 2, ["--out", "empty path"]),
    ("demo-out-proc", ["demo", "R3", "--out", "/proc/x"], 1, ["/proc/x"]),
    ("demo-previous-run", ["demo", "R3", "--out", "basis"], 2, ["previous run", "--overwrite"]),
    ("demo-size-12x10", ["demo", "big12.toml"], 2, ["big12", "reduce lanes or region_length"]),
    ("demo-size-8x10", ["demo", "big8.toml"], 2, ["12,975,561 car configurations"]),
    ("demo-max-memory", ["demo", "R3", "--max-memory", "1K"], 2, ["over the limit", "1.0 KiB"]),
    ("demo-max-memory-bad", ["demo", "R3", "--max-memory", "lots"], 2, ["--max-memory"]),
    ("demo-episodes", ["demo", "R3", "--episodes", "1"], 2, ["--episodes"]),
    ("demo-policy", ["demo", "R3", "--policy", "god"], 2, ["--policy", "god"]),
    # basis
    ("basis-seed", ["basis", "R3", "--seed", "-1", "--out", "x"], 2, ["--seed"]),
    ("basis-workers", ["basis", "R3", "--workers", "0", "--out", "x"], 2, ["--workers"]),
    ("basis-solver", ["basis", "R3", "--solver", "dp", "--out", "x"], 2, ["--solver", "dp"]),
    ("basis-size", ["basis", "big12.toml", "--out", "x"], 2, ["reduce lanes or region_length"]),
    ("basis-out-proc", ["basis", "R3", "--out", "/proc/x"], 1, ["/proc/x"]),
    ("basis-previous-run", ["basis", "R3", "--out", "basis"], 2, ["--resume", "--overwrite"]),
    ("basis-resume-and-overwrite", ["basis", "R3", "--out", "basis", "--resume", "--overwrite"],
     2, ["exclude each other"]),
    ("basis-out-empty", ["basis", "R3", "--out", ""], 2, ["empty path"]),
    ("basis-multi-region", ["basis", "road6", "--out", "x"], 2, ["regions"]),
    # compose
    ("compose-lanes", ["compose", "four.toml", B, "--out", "x"], 2, ["5 lanes", "has 4"]),
    ("compose-no-basis-dir", ["compose", "road6", "--basis", "nodir", "--out", "x"], 2,
     ["nodir"]),
    ("compose-truncated-npz", ["compose", "road6", "--basis", "trunc", "--out", "x"], 2,
     ["R2.npz", "truncated"]),
    ("compose-garbage-npz", ["compose", "road6", "--basis", "garbage", "--out", "x"], 2,
     ["R2.npz", "not an .npz archive"]),
    ("compose-out-proc", ["compose", "road6", B, "--out", "/proc/x"], 1, ["/proc/x"]),
    ("compose-previous-run", ["compose", "road6", B, "--out", "composed"], 2, ["previous run"]),
    ("compose-no-out", ["compose", "road6", B], 2, ["--out"]),
    ("compose-no-road", ["compose", B, "--out", "x"], 2, ["ROAD"]),
    ("compose-use", ["compose", "road6", B, "--use", "R9", "--out", "x"], 2, ["R9"]),
    ("compose-seed", ["compose", "road6", B, "--seed", "-1", "--out", "x"], 2, ["--seed"]),
    ("compose-experiment", ["compose", "--experiment", "nope", B, "--out", "x"], 2, ["nope"]),
    # evaluate
    ("evaluate-workers", ["evaluate", B, "--workers", "0", "--out", "x"], 2, ["--workers"]),
    ("evaluate-seed", ["evaluate", B, "--seed", "-1", "--out", "x"], 2, ["--seed"]),
    ("evaluate-lanes", ["evaluate", B, "--roads", "four.toml", "--out", "x"], 2, ["5 lanes"]),
    ("evaluate-calibration-fields", ["evaluate", B, "--roads", "road6", "--calibrated",
                                     "nofields.json", "--out", "x"], 2, ["spawn_probability"]),
    ("evaluate-out-proc", ["evaluate", B, "--roads", "road6", "--out", "/proc/x"], 1,
     ["/proc/x"]),
    ("evaluate-backend", ["evaluate", B, "--backend", "carla", "--out", "x"], 2, ["carla"]),
    ("evaluate-render-grid", ["evaluate", B, "--roads", "road6", "--render", "r", "--out", "x"],
     2, ["--render"]),
    ("evaluate-previous-run", ["evaluate", B, "--roads", "road6", "--out", "composed"], 2,
     ["previous run"]),
    # batch
    ("batch-setting-typo", ["batch", "typo.toml", "--out", "x"], 2,
     ["batch.settings.replicats"]),
    ("batch-unknown-suite", ["batch", "nosuite", "--out", "x"], 2, ["nosuite"]),
    ("batch-workers", ["batch", "thesis", "--workers", "0", "--out", "x"], 2, ["--workers"]),
    ("batch-previous-run", ["batch", "thesis", "--out", "basis"], 2, ["previous run"]),
    ("batch-out-empty", ["batch", "thesis", "--out", ""], 2, ["empty path"]),
    # report
    ("report-non-numeric", ["report", "nonnum"], 2, ["row 3", "off_paved_rate", "'abc'"]),
    ("report-calibration-fields", ["report", "nocal"], 2, ["calibration.json",
                                                          "spawn_probability"]),
    ("report-no-dir", ["report", "nodir"], 2, ["nodir"]),
    # calibrate
    ("calibrate-seed", ["calibrate", "--backend", "highway", "R3", "--seed", "-1", "--out", "x"],
     2, ["--seed"]),
    ("calibrate-backend", ["calibrate", "--backend", "carla", "R3", "--out", "x"], 2, ["carla"]),
    ("calibrate-steps", ["calibrate", "--backend", "highway", "R3", "--steps", "0", "--out",
                         "x"], 2, ["--steps"]),
    # sumo-net
    ("sumo-net-out-proc", ["sumo-net", "R3", "--out", "/proc/x"], 1, ["/proc/x"]),
    ("sumo-net-out-file", ["sumo-net", "R3", "--out", "afile"], 2, ["existing file"]),
    ("sumo-net-unknown", ["sumo-net", "nosuchroad", "--out", "x"], 2, ["nosuchroad"]),
    # reproduce
    ("reproduce-out-empty", ["reproduce", "--out", ""], 2, ["empty path"]),
    ("reproduce-workers", ["reproduce", "--workers", "0", "--out", "x"], 2, ["--workers"]),
    ("reproduce-basis", ["reproduce", "--basis", "nodir", "--out", "x"], 2, ["nodir"]),
    # --- the second round (mistakes caught before the work) ---
    # 1. duplicate roads, refused when the road list is read (before any composing)
    ("evaluate-duplicate-road", ["evaluate", B, "--roads", "road1", "road1", "--out", "x"], 2,
     ["--roads", "'road1'", "twice"]),
    ("evaluate-duplicate-file", ["evaluate", B, "--roads", "dup_a.toml", "dup_b.toml",
                                 "--out", "x"], 2, ["'dupe'", "dup_a.toml", "dup_b.toml"]),
    ("evaluate-duplicate-resume", ["evaluate", B, "--roads", "road1", "road1", "--resume",
                                   "--out", "x"], 2, ["'road1'", "twice"]),
    ("evaluate-duplicate-in-suite", ["evaluate", B, "--roads", "thesis", "road3", "--out", "x"],
     2, ["'road3'", "twice"]),
    ("calibrate-duplicate-road", ["calibrate", "--backend", "sumo", "R1", "R1", "--out", "x"], 2,
     ["ROAD", "'R1'"]),
    ("batch-suite-duplicate-road", ["batch", "s-duproad.toml", "--out", "x"], 2,
     ["s-duproad.toml", "roads: entry 3", "repeats entry 1"]),
    # 2. a budget mistake names the budget, before anything runs
    ("evaluate-steps-budget", ["evaluate", B, "--roads", "road6", "--steps", "1000000000000",
                               "--out", "x"], 2,
     ["--steps 1,000,000,000,000 x --replicates 20", "drive records", "lower --steps"]),
    # 3. the 10^7 x 20 budget past a given limit: refused with its estimate
    ("evaluate-budget-limit", ["evaluate", B, "--roads", "road6", "--steps", "10000000",
                               "--replicates", "20", "--max-memory", "4G", "--out", "x"], 2,
     ["about 7.5 GiB", "over the limit of 4.0 GiB", "--max-memory"]),
    ("demo-steps-budget", ["demo", "R3", "--steps", "100000000000", "--episodes", "2"], 2,
     ["--steps 100,000,000,000 x --episodes 2", "lower --steps"]),
    ("batch-settings-budget", ["batch", "s-budget.toml", "--out", "x"], 2,
     ["s-budget.toml: batch.settings: steps = 1,000,000,000,000 x replicates = 20",
      "lower steps or replicates"]),
    # 4. a scenario's demand is not silently replaced by the grid's traffic
    ("evaluate-scenario-grid", ["evaluate", B, "--scenario", str(SCENARIO), "--out", "x"], 2,
     ["--scenario", "lanegame calibrate", "--calibrated", "--backend sumo"]),
    ("evaluate-scenario-as-road-grid", ["evaluate", B, "--roads", str(SCENARIO), "--out", "x"],
     2, ["--scenario", "lanegame calibrate", "--calibrated"]),
    # 5. a scenario without vehicles, on every backend
    ("calibrate-scenario-empty", ["calibrate", "--scenario", "empty/five_lane.sumocfg", "--out",
                                  "x"], 2, ["five_lane.sumocfg", "no vehicle, trip or flow"]),
    ("evaluate-scenario-empty-sumo", ["evaluate", B, "--backend", "sumo", "--scenario",
                                      "empty/five_lane.sumocfg", "--out", "x"], 2,
     ["no vehicle, trip or flow"]),
    ("roads-scenario-empty", ["roads", "empty/five_lane.sumocfg"], 2, ["no vehicle"]),
    # a config field named otherwise on the command line: the option, not the field
    ("demos-fcd-missing-trace", ["demos", "--from-fcd", "none.xml", "--scenario", str(SCENARIO),
                                 "--ego", "e", "--out", "x"], 2,
     ["--from-fcd: none.xml: no such file"]),
    # 6. a dangling symbolic link as the output directory
    ("evaluate-out-dangling", ["evaluate", B, "--roads", "road6", "--out", "dangling"], 2,
     ["dangling", "symbolic link", "does not exist"]),
    ("demo-out-dangling", ["demo", "R3", "--out", "dangling"], 2, ["symbolic link"]),
    # 7, 8. --resume on a complete run: said, nothing changed (status 0; see the table test)
    ("basis-resume-complete", ["basis", "R1", "R2", "--resume", "--out", "basis"], 0,
     ["basis: the run is complete", "changed nothing"]),
    ("evaluate-resume-other-command", ["evaluate", B, "--roads", "road6", "--resume", "--out",
                                       "composed"], 2, ["`lanegame compose` run", "--resume"]),
    # 9. an empty --use is not "all"
    ("compose-use-empty", ["compose", "road6", B, "--use", "", "--out", "x"], 2,
     ["--use", "no basis policy"]),
    ("compose-use-commas", ["compose", "road6", B, "--use", " , ", "--out", "x"], 2, ["--use"]),
    # 11. one replicate has no interval
    ("evaluate-replicates-1", ["evaluate", B, "--replicates", "1", "--out", "x"], 2,
     ["--replicates: 1", "at least 2 drives"]),
    ("evaluate-replicates-negative", ["evaluate", B, "--replicates", "-3", "--out", "x"], 2,
     ["--replicates: -3"]),
    ("evaluate-steps-0", ["evaluate", B, "--steps", "0", "--out", "x"], 2, ["--steps: 0"]),
    ("batch-suite-replicates-1", ["batch", "s-rep1.toml", "--out", "x"], 2,
     ["s-rep1.toml: batch.settings.replicates: 1", "at least 2 drives"]),
    ("batch-suite-replicates-sweep", ["batch", "s-repsweep.toml", "--out", "x"], 2,
     ["batch.settings.replicates: 1"]),
    ("batch-suite-quick-replicates-1", ["batch", "s-quick1.toml", "--quick", "--out", "x"], 2,
     ["batch.quick.replicates: 1"]),
    # wrong types in suites
    ("batch-suite-replicates-string", ["batch", "s-repstr.toml", "--out", "x"], 2,
     ["batch.settings.replicates", "expected an integer", "'20'"]),
    ("batch-suite-replicates-bool", ["batch", "s-repbool.toml", "--out", "x"], 2,
     ["batch.settings.replicates", "expected an integer", "True"]),
    ("batch-suite-steps-float", ["batch", "s-float.toml", "--out", "x"], 2,
     ["batch.settings.steps", "expected an integer", "10.5"]),
    ("batch-suite-steps-0", ["batch", "s-steps0.toml", "--out", "x"], 2,
     ["batch.settings.steps: 0"]),
    # files a script left empty or cut short; a device as the output directory
    ("roads-empty-file", ["roads", "emptyfile.toml"], 2, ["emptyfile.toml", "name: missing key"]),
    ("evaluate-cut-file", ["evaluate", B, "--roads", "cut.toml", "--out", "x"], 2,
     ["cut.toml", "malformed TOML"]),
    ("demo-out-device", ["demo", "R3", "--out", "/dev/null"], 2, ["/dev/null", "existing file"]),
    # 12. the size guard names a built-in road once
    ("demo-max-memory-name", ["demo", "R1", "--max-memory", "10"], 2,
     ["builtin:R1: its exact model", "over the limit of 10 B"]),
    # 13. a compose run given as --basis: advice the run-directory rule accepts
    ("compose-basis-is-compose-run", ["compose", "road6", "--basis", "composed", "--out", "x"],
     2, ["composed: --basis", "`lanegame compose` run", "--out NEWDIR"]),
    ("evaluate-basis-is-compose-run", ["evaluate", "--basis", "composed", "--roads", "road6",
                                       "--out", "x"], 2, ["`lanegame compose` run"]),
    # --- the third round: resources, interruption, inputs ---
    # --workers past a few per core: refused at the option, for every command that takes it
    ("reproduce-workers-huge", ["reproduce", "--quick", "--workers", "100000", "--out", "x"], 2,
     ["argument --workers: 100000", "processes per core"]),
    ("basis-workers-huge", ["basis", "R3", "--workers", "100000", "--out", "x"], 2,
     ["argument --workers: 100000", "processes per core"]),
    ("evaluate-workers-huge", ["evaluate", B, "--workers", "100000", "--out", "x"], 2,
     ["argument --workers: 100000", "processes per core"]),
    ("batch-workers-huge", ["batch", "thesis", "--workers", "100000", "--out", "x"], 2,
     ["argument --workers: 100000", "processes per core"]),
    # the memory guard counts what a run holds: per episode, per replicate row, per step
    ("demo-many-short-episodes", ["demo", "R3", "--episodes", "1000000000", "--steps", "1"], 2,
     ["--steps 1 x --episodes 1,000,000,000", "the run needs about 350 GiB",
      "episodes' statistics", "376 bytes each", "over the limit"]),
    ("demo-episodes-max-memory", ["demo", "R3", "--episodes", "1000000", "--steps", "1",
                                  "--max-memory", "300M"], 2,  # R3's model: ~204 MiB
     ["the run needs about 397 MiB", "over the limit of 300 MiB (--max-memory)"]),
    ("demos-many-episodes", ["demos", "R3", "--episodes", "1000000000", "--out", "x"], 2,
     ["--steps 2,500 x --episodes 1,000,000,000", "recorded steps of the set",
      "over the limit"]),
    ("evaluate-many-replicates", ["evaluate", B, "--roads", "road6", "--steps", "2",
                                  "--replicates", "5000000", "--out", "x"], 2,
     ["--steps 2 x --replicates 5,000,000", "75,000,000 rows of replicates.csv",
      "over the limit"]),
    ("batch-many-replicates", ["batch", "s-manyreps.toml", "--out", "x"], 2,
     ["s-manyreps.toml: batch.settings: steps = 2 x replicates = 5,000,000",
      "rows of replicates.csv", "over the limit"]),
    # an --out that is an input of the run, holds one or lies inside one: refused, even with
    # --overwrite (the basis was replaced by the evaluation)
    ("evaluate-out-is-basis", ["evaluate", B, "--roads", "road6", "--out", "basis",
                               "--overwrite"], 2,
     ["basis: --out: is the --basis this run reads", "even with --overwrite"]),
    ("evaluate-out-inside-basis", ["evaluate", B, "--roads", "road6", "--out",
                                   "basis/policies/x", "--overwrite"], 2,
     ["--out: is inside basis, the --basis this run reads"]),
    ("evaluate-out-holds-basis", ["evaluate", "--basis", "inputs/../basis", "--roads", "road6",
                                  "--out", ".", "--overwrite"], 2,
     ["--out: contains inputs/../basis, the --basis this run reads"]),
    ("evaluate-out-resume-is-basis", ["evaluate", B, "--roads", "road6", "--out", "basis",
                                      "--resume"], 2, ["is the --basis this run reads"]),
    ("compose-out-is-basis", ["compose", "road6", B, "--out", "basis", "--overwrite"], 2,
     ["basis: --out: is the --basis"]),
    ("reproduce-out-is-basis", ["reproduce", "--quick", B, "--out", "basis", "--overwrite"], 2,
     ["basis: --out: is the --basis"]),
    ("basis-out-is-demos", ["basis", "R3", "--demos", "basis", "--out", "basis",
                            "--overwrite"], 2, ["basis: --out: is the --demos"]),
    ("evaluate-out-holds-calibration", ["evaluate", B, "--roads", "road6", "--calibrated",
                                        "nocal/calibration.json", "--out", "nocal",
                                        "--overwrite"], 2,
     ["nocal: --out: contains nocal/calibration.json, the --calibrated"]),
    ("demo-out-holds-road-file", ["demo", "inputs/four.toml", "--out", "inputs",
                                  "--overwrite"], 2,
     ["inputs: --out: contains inputs/four.toml, the road this run reads"]),
    ("evaluate-out-holds-road-file", ["evaluate", B, "--roads", "inputs/four.toml", "--out",
                                      "inputs", "--overwrite"], 2,
     ["contains inputs/four.toml, the road"]),
    ("batch-out-holds-suite", ["batch", "inputs/s.toml", "--out", "inputs", "--overwrite"], 2,
     ["inputs: --out: contains inputs/s.toml, the suite this run reads"]),
    ("roads-png-is-road-file", ["roads", "inputs/four.toml", "--png", "inputs/four.toml"], 2,
     ["--png: is the road this run reads"]),
    # a basis without a primitive the road's plan needs; duplicates; empty names
    ("compose-basis-lacks-plan-primitive", ["compose", "road6", "--basis", "noR1", "--out",
                                            "x"], 2,
     ["noR1: --basis: has no R1 (policies/R1.npz)", "road6", "region 3 is R1",
      "R3 -> R4 -> R1", "--use"]),
    ("evaluate-basis-lacks-plan-primitive", ["evaluate", "--basis", "noR1", "--roads", "road6",
                                             "--out", "x"], 2,
     ["has no R1", "road6", "learn it into the basis, or give a basis that has it"]),
    ("compose-use-duplicate", ["compose", "road6", B, "--use", "R1,R3,R1", "--out", "x"], 2,
     ["--use: 'R1,R3,R1': R1 named more than once"]),
    ("evaluate-roads-empty-name", ["evaluate", B, "--roads", "", "--out", "x"], 2,
     ["an empty road name was given", "shell variable"]),
    ("demo-empty-road-name", ["demo", ""], 2, ["an empty road name was given"]),
    ("compose-empty-road-name", ["compose", "", B, "--out", "x"], 2,
     ["an empty road name was given"]),
    ("compose-experiment-empty", ["compose", "--experiment", "", B, "--out", "x"], 2,
     ["--experiment: '': the ID is empty", "road1-R7R8"]),
    # --- the third round: demonstrations and damaged files ---
    # 7. an episode's arrow file cut short (or emptied): the file, the episode, "damaged"
    ("basis-demos-cut-arrow", ["basis", "R3", "--demos", "set-cut", "--out", "x"], 2,
     ["set-cut/minari/lanegame/R3/expert-v0/data/1/part-0.arrow: episode 1: unreadable",
      "Not an Arrow file", "damaged"]),
    ("basis-demos-empty-arrow", ["basis", "R3", "--demos", "set-empty", "--out", "x"], 2,
     ["set-empty/minari/lanegame/R3/expert-v0/data/0/part-0.arrow", "episode 0", "damaged"]),
    # 8. an episode directory deleted: named, with the count the metadata promises
    ("basis-demos-episode-gone", ["basis", "R3", "--demos", "set-gone", "--out", "x"], 2,
     ["set-gone/minari/lanegame/R3/expert-v0/data/2: missing", "lists 3 episodes"]),
    # 9. a binary key file; key times out of order
    ("record-keys-binary", ["record", "R3", "--keys", "binary.keys", "--out", "x"], 2,
     ["binary.keys: line 1: byte 0 (0x00)"]),
    ("record-keys-unordered", ["record", "R3", "--keys", "unordered.keys", "--out", "x"], 2,
     ["unordered.keys: line 4: time 5 is before line 3's 9"]),
    # 10. an .npz that is no policy: the array it lacks, in plain words
    ("demos-policy-no-table", ["demos", "R3", "--policy", "wrongkeys.npz", "--out", "x"], 2,
     ["--policy: wrongkeys.npz: no 'table' array (the archive holds 'weights')"]),
    ("demos-policy-lone-npy", ["demos", "R3", "--policy", "lone.npz", "--out", "x"], 2,
     ["lone.npz", "a single .npy array"]),
    # 11. the root directory as a run directory
    ("demo-out-root", ["demo", "R3", "--out", "/"], 2, ["/: --out: the root directory"]),
    ("demos-out-root", ["demos", "R3", "--out", "//", "--episodes", "1", "--steps", "1"], 2,
     ["--out: the root directory"]),
    # a negative --max-memory, however it is spelled
    ("demo-max-memory-negative", ["demo", "R3", "--max-memory", "-1G"], 2,
     ["--max-memory", "'-1G': must be positive"]),
    ("demo-max-memory-negative-equals", ["demo", "R3", "--max-memory=-1.5GiB"], 2,
     ["'-1.5GiB': must be positive"]),
    ("demo-max-memory-negative-bytes", ["demo", "R3", "--max-memory", "-1"], 2,
     ["'-1': must be positive"]),
    # --- the third round: reports ---
    # an evaluate run with no metrics rows: advice for an evaluate run, not a batch's ledger
    ("report-evaluate-no-rows", ["report", "norows"], 2,
     ["norows/metrics.csv: no rows", "`lanegame evaluate ... --out norows --overwrite`"]),
    ("report-metrics-0-bytes", ["report", "zerobytes"], 2,
     ["zerobytes/metrics.csv: empty (0 bytes)", "--out zerobytes --overwrite"]),
    # --- the third round: collision-aware composition ---
    ("compose-collision-weight", ["compose", "road6", B, "--collision-weight", "0.5", "--out",
                                  "x"], 2, ["--collision-weight: 0.5", "need a number >= 1"]),
    ("evaluate-collision-weight-nan", ["evaluate", B, "--roads", "road6", "--collision-weight",
                                       "nan", "--out", "x"], 2, ["--collision-weight: nan"]),
    ("reproduce-collision-weight", ["reproduce", "--collision-weight", "0", "--out", "x"], 2,
     ["--collision-weight: 0"]),
    ("batch-suite-collision-weight", ["batch", "s-cw.toml", "--out", "x"], 2,
     ["batch.settings.collision_weight: 0.5", "need a number >= 1"]),
    ("compose-collision-budget", ["compose", "road6", B, "--collision-budget", "few", "--out",
                                  "x"], 2, ["--collision-budget: few", "or off"]),
    ("batch-suite-collision-budget", ["batch", "s-cb.toml", "--out", "x"], 2,
     ["batch.settings.collision_budget: -1", "or \"off\""]),
    # --- the third round: the demonstrator's tolerances ---
    ("evaluate-collision-tolerance", ["evaluate", B, "--collision-tolerance", "-0.1",
                                      "--out", "x"], 2, ["--collision-tolerance: -0.1",
                                                         "rate >= 0"]),
    ("evaluate-off-paved-tolerance-nan", ["evaluate", B, "--off-paved-tolerance", "nan",
                                          "--out", "x"], 2, ["--off-paved-tolerance: nan"]),
    ("reproduce-collision-tolerance", ["reproduce", "--collision-tolerance", "-1", "--out",
                                       "x"], 2, ["--collision-tolerance: -1"]),
    ("batch-suite-collision-tolerance", ["batch", "s-coll-tol.toml", "--out", "x"], 2,
     ["s-coll-tol.toml: batch.settings.collision_tolerance: -0.001", "rate >= 0"]),
    # --- the third round: one home for every vocabulary ---
    ("basis-unknown-learner", ["basis", "R3", "--learner", "uniform", "--out", "x"], 2,
     ["--learner: 'uniform': unknown learner", "mwal, lpal, projection, bc"]),
    ("basis-records-from-a-simulator", ["basis", "R3", "--learner", "mwal,bc", "--demos-from",
                                        "highway", "--out", "x"], 2,
     ["bc: needs state-action records", "got highway"]),
    ("basis-step-size", ["basis", "R3", "--step-size", "fast", "--out", "x"], 2,
     ["--step-size", "'fast'", "tuned", "optimistic"]),
    ("evaluate-scenario-suffix", ["evaluate", B, "--scenario", "five_lane.net.xml", "--out",
                                  "x"], 2, ["--scenario: five_lane.net.xml", "(.sumocfg)"]),
]


def test_the_table_is_large():
    assert len(CASES) >= 85 and len({c[0] for c in CASES}) == len(CASES)
    assert {c[1][0] for c in CASES} == {"roads", "demo", "basis", "compose", "evaluate",
                                         "batch", "report", "calibrate", "sumo-net",
                                         "reproduce", "demos", "record"}


@pytest.mark.parametrize("argv, status, needles",
                         [pytest.param(*c[1:], id=c[0]) for c in CASES])
def test_bad_input(work, monkeypatch, capsys, argv, status, needles):
    monkeypatch.chdir(work)
    before = snapshot(work)
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == status, err
    # status 0: a request already met (--resume on a complete run) is one line, not an error
    prefix = "lanegame: error: " if status else "lanegame: "
    assert len(lines) == 1 and lines[0].startswith(prefix), err
    assert status != 0 or "error" not in lines[0], err
    assert "Traceback" not in err and "internal error" not in err and "allow_pickle" not in err
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert snapshot(work) == before, "the command changed the work directory"


def _lanegame(*argv: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lanegame.cli", *argv], capture_output=True,
                          text=True, check=False, **kw)


def test_console_exit_status_and_one_line(work):
    r = _lanegame("demo", "R3", "--seed", "-1", cwd=work)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    r = _lanegame("demo", "R3", "--out", "/proc/x", cwd=work)
    assert r.returncode == 1 and r.stderr.startswith("lanegame: error: /proc/x")


def test_closed_pipe_is_quiet():
    # `lanegame roads thesis | head -3`: the reader leaves; no BrokenPipeError traceback
    proc = subprocess.Popen([sys.executable, "-m", "lanegame.cli", "roads", "thesis"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.readline()
    proc.stdout.close()  # before the command has written everything
    err = proc.stderr.read().decode()
    proc.wait()
    assert "Traceback" not in err and "BrokenPipe" not in err


def test_unexpected_exception_is_one_line_and_a_log(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))

    def boom(args):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr("lanegame.cli.roads.run", boom)
    code = cli.main(["roads", "R3"])
    err = capsys.readouterr().err
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "internal error: ZeroDivisionError: a bug" in err
    log = Path(err.split("traceback in ")[1].split(";")[0])
    assert log.parent == tmp_path / "lanegame" and "Traceback" in log.read_text()


def test_files_get_the_umask_mode(tmp_path):
    from lanegame.runio import atomic_write_bytes

    old = os.umask(0o022)
    try:
        atomic_write_bytes(tmp_path / "a.csv", b"x")
        os.umask(0o027)
        atomic_write_bytes(tmp_path / "b.csv", b"x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.csv").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "b.csv").stat().st_mode & 0o777 == 0o640
    assert np.array_equal(np.frombuffer((tmp_path / "a.csv").read_bytes(), np.uint8), [120])


def test_report_on_a_read_only_run_fails_at_once(tmp_path, monkeypatch, capsys):
    """lanegame report on a run directory it cannot write into: one line naming the
    directory, exit 1, before any of the report is built. As root (these tests' usual user)
    a chmod does not stop a write: there the refusal of a read-only mount is simulated where
    the directory is tried."""
    import errno
    import tempfile

    from lanegame.evaluation import run_report

    run = tmp_path / "ro"
    run.mkdir()
    (run / "metrics.csv").write_text(METRIC_HEADER + "road1,R1,grid,10,2,0.1,0.01,0.0,0.0,"
                                                     "0.5,0.01\n")
    before = snapshot(tmp_path)
    monkeypatch.setattr(run_report, "build_report",
                        lambda d: pytest.fail("the report was built before the check"))
    if os.geteuid() != 0:
        run.chmod(0o555)
    else:
        real = tempfile.mkstemp

        def refuse(*a, dir=None, **k):
            if dir is not None and Path(dir) == run:
                raise PermissionError(errno.EROFS, os.strerror(errno.EROFS))
            return real(*a, dir=dir, **k)

        monkeypatch.setattr("lanegame.runio.tempfile.mkstemp", refuse)
    try:
        code = cli.main(["report", str(run)])
    finally:
        run.chmod(0o755)
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(lines) == 1, lines
    assert lines[0].startswith(f"lanegame: error: {run}: cannot write the report"), lines
    assert "Traceback" not in lines[0] and "internal error" not in lines[0]
    assert snapshot(tmp_path) == before


def test_a_full_disk_is_one_line_exit_1_and_leaves_nothing(work, monkeypatch, capsys):
    import errno

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.chdir(work)
    before = snapshot(work)
    monkeypatch.setattr("lanegame.runio.os.fsync", full)
    code = cli.main(["demo", "R3", "--episodes", "2", "--steps", "10", "--out", "full"])
    err = capsys.readouterr().err
    assert code == 1 and err.strip().splitlines() == [
        "lanegame: error: full.incomplete/.lanegame-run: cannot write (No space left on device)"]
    assert snapshot(work) == before


def test_a_disk_that_fills_during_the_run_names_the_file(work, monkeypatch, capsys):
    import errno

    from lanegame import runio

    real = runio.os.fsync

    def full_for_csv(fd):
        if os.readlink(f"/proc/self/fd/{fd}").split("/")[-1].startswith(".demo.csv"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd)

    monkeypatch.chdir(work)
    before = snapshot(work)
    monkeypatch.setattr("lanegame.runio.os.fsync", full_for_csv)
    code = cli.main(["demo", "R3", "--episodes", "2", "--steps", "10", "--out", "full"])
    err = capsys.readouterr().err
    # the drive ran (its progress bar is on stderr too); the error is the one line after it
    assert code == 1 and "Traceback" not in err and err.strip().splitlines()[-1] == (
        "lanegame: error: full.incomplete/demo.csv: cannot write (No space left on device)")
    assert snapshot(work) == before


def test_a_disk_that_fills_during_demos_names_the_file(work, monkeypatch, capsys):
    """pyarrow's write error names no file ("Error writing bytes to file. Detail: [errno 28]
    No space left on device", as a full tmpfs gives it): the line names the episode's file,
    as typed under the relative --out, and nothing is left."""
    import pyarrow.dataset

    real, calls = pyarrow.dataset.write_dataset, []

    def full_at_second_episode(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise OSError("Error writing bytes to file. Detail: [errno 28] No space left on "
                          "device")
        return real(*a, **k)

    monkeypatch.chdir(work)
    before = snapshot(work)
    monkeypatch.setattr(pyarrow.dataset, "write_dataset", full_at_second_episode)
    code = cli.main(["demos", "R3", "--episodes", "3", "--steps", "10", "--out", "full"])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err and err.strip().splitlines()[-1] == (
        "lanegame: error: full.incomplete/minari/lanegame/R3/expert-v0/data/1/part-0.arrow: "
        "cannot write (No space left on device)")
    assert snapshot(work) == before


def test_a_bad_tqdm_variable_is_one_warning_and_the_run_goes_on(work):
    """tqdm reads TQDM_* when it is imported and keeps a value it cannot convert as text,
    which failed mid-run ("'>=' not supported between 'float' and 'str'"): a warning line
    naming the variable, the variable ignored, the command's own result."""
    src = str(Path(cli.__file__).resolve().parents[2])  # this lanegame, from any directory
    env = {**os.environ, "TQDM_MININTERVAL": "abc", "TQDM_POSITION": "1.5",
           "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    r = _lanegame("demo", "R3", "--episodes", "2", "--steps", "10", cwd=work, env=env)
    lines = [x for x in re.split(r"[\r\n]", r.stderr) if x.startswith("lanegame")]
    assert r.returncode == 0 and "internal error" not in r.stderr, r.stderr
    assert lines == [
        "lanegame: warning: TQDM_MININTERVAL='abc' is not a number (tqdm's mininterval); "
        "ignored",
        "lanegame: warning: TQDM_POSITION='1.5' is not an integer (tqdm's position); ignored"]
    assert "road R3" in r.stdout


def test_the_tqdm_check_knows_every_numeric_parameter():
    """TQDM_NUMERIC against tqdm's own signature: every parameter whose default is a number,
    and those tqdm's environment reader types as numbers, are checked."""
    import inspect

    from tqdm.std import tqdm

    from lanegame.cli.options import TQDM_BAR_FIELDS, TQDM_NUMERIC, check_progress_environment

    params = inspect.signature(tqdm.__init__).parameters
    numeric = {k for k, p in params.items()
               if isinstance(p.default, int | float) and not isinstance(p.default, bool)}
    assert numeric | {"total", "ncols", "miniters", "position", "nrows"} <= set(TQDM_NUMERIC)
    # every bar_format field the check knows, tqdm formats
    fields = "".join(f"{{{k}}}" for k in TQDM_BAR_FIELDS) + "{eta:%H:%M}"
    assert tqdm.format_meter(1, 2, 1.0, bar_format=fields, ncols=200)
    kept = {"TQDM_NCOLS": "80", "TQDM_UNIT_SCALE": "true", "TQDM_DESC": "x", "HOME": "/h",
            "TQDM_BAR_FORMAT": "{l_bar}{bar}| {n_fmt}/{total_fmt} {percentage:3.0f}%"}
    env = {**kept, "TQDM_DELAY": "x", "TQDM_NROWS": "2.5", "TQDM_FILE": "log.txt",
           "TQDM_POSTFIX": "{", "TQDM_ASCII": " 123456789#"}
    bad = {"TQDM_BAR_FORMAT": "{bogus}", "TQDM_COLOUR": "red"}
    warnings = check_progress_environment(env)
    assert env == {**kept, "TQDM_POSTFIX": "{", "TQDM_ASCII": " 123456789#"}
    assert [w.split("=")[0] for w in warnings] == ["lanegame: warning: TQDM_DELAY",
                                                   "lanegame: warning: TQDM_FILE",
                                                   "lanegame: warning: TQDM_NROWS"]
    warnings = check_progress_environment(bad)
    assert bad == {"TQDM_COLOUR": "red"} and warnings == [
        "lanegame: warning: TQDM_BAR_FORMAT='{bogus}' names no field of tqdm's bar_format: "
        "{bogus}; ignored"]


# -- signals: SIGTERM as Ctrl-C ------------------------------------------------------------------
@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_sigterm_is_handled_as_ctrl_c(tmp_path, monkeypatch, capsys, sig, status):
    """The signal arrives while the second basis road is learned: the same message, the
    finished road kept for --resume, exit 128 + the signal's number; the previous SIGTERM
    handler is back afterwards."""
    from lanegame.evaluation.basis_runs import PARTIAL
    from lanegame.pipeline import basis

    real, calls = basis.learn_road, []

    def signalled(road, *a, **k):
        calls.append(road.name)
        if len(calls) == 2:
            os.kill(os.getpid(), sig)
            time.sleep(5)  # the handler raises here, at the next bytecode
        return real(road, *a, **k)

    monkeypatch.setattr(basis, "learn_road", signalled)
    out = tmp_path / "run"
    before = signal.getsignal(signal.SIGTERM)
    code = cli.main(["basis", "R1", "R2", "--demos", "4", "--demo-steps", "50", "--iterations",
                     "2", "--no-figures", "--out", str(out)])
    # the lanegame lines, apart from the progress bars' carriage-return updates
    err = [x[x.index("lanegame: "):] for x in re.split(r"[\r\n]", capsys.readouterr().err)
           if "lanegame: " in x]
    assert code == status and signal.getsignal(signal.SIGTERM) is before
    assert err == [f"lanegame: interrupted; the unfinished run is kept in {out}.incomplete "
                   f"(--resume finishes it)"]
    assert not out.exists() and sorted(p.name for p in (
        tmp_path / "run.incomplete" / PARTIAL).iterdir()) == ["R1.pkl"]


def test_sigterm_from_outside_exits_143_with_one_line(tmp_path):
    # a long demo killed by `kill` (a scheduler's time limit): one line, nothing left behind
    proc = subprocess.Popen([sys.executable, "-m", "lanegame.cli", "demo", "R1", "--episodes",
                             "400000", "--steps", "1000", "--out", "d"], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "TQDM_DISABLE": "1"})
    deadline = time.time() + 120
    while not (tmp_path / "d.incomplete").exists() and time.time() < deadline:
        assert proc.poll() is None
        time.sleep(0.1)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 143 and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("lanegame: interrupted")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# -- the budget estimate is printed before the drives ---------------------------------------------
def test_a_long_evaluate_prints_its_estimate_before_driving(tmp_path, monkeypatch, capsys,
                                                            basis_dir):
    """evaluate --steps 10^7 --replicates 20 on road6 (within the default memory limit
    here or refused before driving): when accepted, the estimate is the first line on
    stderr, before anything is composed or driven (the work itself is stopped there)."""
    from lanegame.cli import evaluate
    from lanegame.grid.size import default_limit

    def stop(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(evaluate, "_run", stop)
    code = cli.main(["evaluate", "--basis", str(basis_dir), "--roads", "road6", "--steps",
                     "10000000", "--replicates", "20", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    limit = default_limit()
    if limit is not None and limit < 10**7 * 20 * 40:
        assert code == 2 and "the run needs about 7.5 GiB" in err[0]
        return
    # the composites, the oracle, the demonstrator and the eight primitives of the stand-in
    # basis
    from lanegame.pipeline.evaluate import COMPOSITES
    policies = len(COMPOSITES) + 2 + 8
    assert code == 130 and err[0].startswith(f"lanegame: estimate: driving {policies} policies x "
                                             "1 road x 20 replicates x 10,000,000 steps on "
                                             "grid: ~")
    assert "records ~7.5 GiB at a time" in err[0] and err[1] == "lanegame: interrupted"
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# --- the third round: compiled layer kernels ---
def test_unknown_layer_kernels(work, monkeypatch, capsys):
    """An unknown LANEGAME_KERNELS (docs/development.md, "Compiled kernels") is bad input: one
    line naming the variable and its value, exit status 2, nothing changed."""
    from lanegame.grid import kernels

    monkeypatch.chdir(work)
    monkeypatch.setenv(kernels.ENV, "fortran")
    kernels.use(None)
    before = snapshot(work)
    try:
        code = cli.main(["demo", "R3", "--episodes", "2", "--steps", "5"])
    finally:
        kernels.use(None)
        monkeypatch.delenv(kernels.ENV)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith("lanegame: error: environment variable LANEGAME_KERNELS='fortran'")
    assert "numba, numpy" in lines[0] and "Traceback" not in err
    assert snapshot(work) == before


def test_many_short_drives_print_an_estimate_that_counts_the_replicates(tmp_path, monkeypatch,
                                                                         capsys, basis_dir):
    """evaluate --steps 2 --replicates 5000000 (accepted with --max-memory 1T): the estimate
    is printed first, and it counts the rows of replicates.csv (hours, not the seconds the
    two steps of driving take); the work itself is stopped there."""
    from lanegame.cli import evaluate
    from lanegame.pipeline.budget import REPLICATE_ROW_SECONDS

    def stop(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(evaluate, "_run", stop)
    code = cli.main(["evaluate", "--basis", str(basis_dir), "--roads", "road6", "--steps", "2",
                     "--replicates", "5000000", "--max-memory", "1T",
                     "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    from lanegame.pipeline.evaluate import COMPOSITES
    policies = len(COMPOSITES) + 2 + 8  # the composites, the oracle, the demonstrator, R1..R8
    hours = policies * 5_000_000 * REPLICATE_ROW_SECONDS / 3600
    assert code == 130 and err[0].startswith(
        f"lanegame: estimate: driving {policies} policies x 1 road x 5,000,000 replicates x 2 "
        "steps on grid: ~")
    shown = float(err[0].split(": ~")[1].split(" h,")[0])
    assert abs(shown - hours) <= 0.1 and "GiB at a time" in err[0]
    assert err[1] == "lanegame: interrupted"
