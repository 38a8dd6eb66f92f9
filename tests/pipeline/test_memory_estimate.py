"""The memory guard's estimate (lanegame.pipeline.budget.run_bytes) against what a run really
holds: the peak resident memory (``VmHWM``) of a command at two sizes, in fresh
subprocesses; the growth between them is what the extra episodes or replicates cost, and the
estimate's growth must be within a factor of two of it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import lanegame
from lanegame.pipeline.budget import demo_episode_bytes, run_bytes
from lanegame.pipeline.evaluate import EvaluateConfig, policy_count

# The child's own high-water mark, VmHWM, not ru_maxrss: Linux carries the parent's peak into
# ru_maxrss across fork and exec, so under a pytest process that has grown past the command's
# peak (the full suite) both sizes read the parent's figure and the growth measures as 0.
_PEAK = """
import contextlib, io, json, sys
from lanegame import cli
with contextlib.redirect_stdout(io.StringIO()):
    code = cli.main(json.loads(sys.argv[1]))
with open("/proc/self/status") as f:
    kib = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
print(json.dumps({"code": code, "peak": kib * 1024}))
"""


def _peak(argv: list[str], cwd: Path) -> int:
    # the numpy layer operators: loading the compiled kernels (LLVM) sets a peak of its own,
    # the same at both sizes, that can hide the growth measured here (docs/development.md,
    # "Compiled kernels"); the guard counts what the run's data holds
    env = {**os.environ, "TQDM_DISABLE": "1", "LANEGAME_KERNELS": "numpy",
           "PYTHONPATH": str(Path(lanegame.__file__).resolve().parents[1])}
    r = subprocess.run([sys.executable, "-c", _PEAK, json.dumps(argv)], cwd=cwd, env=env,
                       capture_output=True, text=True, check=False, timeout=900)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["code"] == 0, r.stderr
    return int(out["peak"])


def _within_a_factor_of_two(estimated: int, measured: int) -> None:
    assert 0.5 * measured <= estimated <= 2 * measured, (estimated, measured)


def test_demo_holds_what_the_guard_counts_per_episode(tmp_path):
    """demo R3 --steps 1 at 0.5 and 1.5 million episodes: the extra million episodes'
    statistics (the records are driven in chunks of a bounded size, the same at both)."""
    small, large = 500_000, 1_500_000
    grown = (_peak(["demo", "R3", "--episodes", str(large), "--steps", "1"], tmp_path)
             - _peak(["demo", "R3", "--episodes", str(small), "--steps", "1"], tmp_path))
    estimated = (run_bytes(1, large, large, demo_episode_bytes(5))
                 - run_bytes(1, small, small, demo_episode_bytes(5)))
    _within_a_factor_of_two(estimated, grown)


def test_evaluate_holds_what_the_guard_counts_per_replicate_row(tmp_path, basis_dir):
    """evaluate road1 (basis R7, R8: 8 policies) at 2 steps and 1,000 and 5,000 replicates:
    the extra rows of replicates.csv, their statistics and files."""
    from lanegame.evaluation.basis_runs import load_basis

    basis = tmp_path / "basis"
    (basis / "policies").mkdir(parents=True)
    for name in ("R7", "R8"):
        (basis / "policies" / f"{name}.npz").write_bytes(
            (basis_dir / "policies" / f"{name}.npz").read_bytes())
    policies = policy_count(EvaluateConfig(), len(load_basis(basis)))

    def run(replicates: int) -> int:
        return _peak(["evaluate", "--basis", str(basis), "--roads", "road1", "--steps", "2",
                      "--replicates", str(replicates), "--iterations", "4",
                      "--refresh-every", "2", "--no-nature-table",
                      "--out", str(tmp_path / f"ev{replicates}")], tmp_path)

    small, large = 1_000, 5_000
    grown = run(large) - run(small)
    estimated = (run_bytes(2, large, policies * large) - run_bytes(2, small, policies * small))
    _within_a_factor_of_two(estimated, grown)


@pytest.mark.parametrize("lanes, expected", [(5, 376), (2, 160)])
def test_the_episode_arithmetic(lanes, expected):
    # four float64 arrays of L, L, L and L + 1 columns, twice, and one of L columns
    assert demo_episode_bytes(lanes) == expected == 2 * 8 * (4 * lanes + 1) + 8 * lanes
