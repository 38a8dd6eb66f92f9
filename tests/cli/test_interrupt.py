"""Ctrl-C stops a command and its worker processes at once: the parent terminates its pools
(:mod:`lanegame.workers`) instead of letting them finish the queued tasks. Each case starts the
command in a session of its own, waits until its workers run, sends SIGINT to the whole
process group (what a terminal's Ctrl-C does) and checks the exit: within 5 s, status 130,
the last line ``lanegame: interrupted``, no traceback, and no process of the group left."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import lanegame

# the subprocess runs the lanegame this test imported (a relative PYTHONPATH would not hold
# in the subprocess's own working directory)
_ENV = {**os.environ, "TQDM_DISABLE": "1",
        "PYTHONPATH": str(Path(lanegame.__file__).resolve().parents[1])}


def _group(pgid: int) -> list[int]:
    """The live (not zombie) processes of process group ``pgid``, from /proc."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(entry))
    return out


@pytest.mark.parametrize("argv, pid_only", [
    (["reproduce", "--quick", "--out", "d"], False),
    (["basis", "R1", "R2", "R3", "R4", "--workers", "2", "--out", "b"], False),
    # SIGINT to the parent alone (kill -INT PID): the workers are stopped by the parent
    (["basis", "R1", "R2", "R3", "R4", "--workers", "2", "--out", "b"], True),
], ids=["reproduce-quick", "basis-workers-2", "basis-workers-2-parent-only"])
def test_ctrl_c_stops_the_command_and_its_workers_within_5_s(tmp_path, argv, pid_only):
    proc = subprocess.Popen([sys.executable, "-m", "lanegame.cli", *argv], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=_ENV)
    try:
        deadline = time.time() + 240
        while len(_group(proc.pid)) < 3:  # the parent and two workers
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.time() < deadline, "the workers never started"
            time.sleep(0.2)
        time.sleep(1.0)  # the workers are inside their tasks
        (os.kill if pid_only else os.killpg)(proc.pid, signal.SIGINT)
        sent = time.time()
        err = proc.communicate(timeout=60)[1]
        elapsed = time.time() - sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert elapsed < 5, f"{elapsed:.1f} s from Ctrl-C to exit"
    assert err.strip().splitlines()[-1].startswith("lanegame: interrupted"), err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    time.sleep(0.5)
    assert _group(proc.pid) == [], "worker processes were left running"
