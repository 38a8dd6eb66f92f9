"""The Q-learning example of docs/environments.md runs as printed (with a smaller budget)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

PAGE = Path(__file__).resolve().parents[2] / "docs" / "environments.md"


def test_readme_q_learning_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(encoding="utf-8"), re.DOTALL)
    code = next(b for b in blocks if "lanegame/GridRoad-v0" in b and "Q-learning" in b)
    assert "range(300_000)" in code
    code = code.replace("range(300_000)", "range(5_000)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    m = re.search(r"Q-learning (-?[\d.]+), exact optimum (-?[\d.]+), random (-?[\d.]+)",
                  r.stdout)
    assert m, r.stdout
    learned, optimum, rand = map(float, m.groups())
    assert optimum == 0.888  # exact on the road model (no sampling)
    assert rand == -0.05 and rand <= learned <= optimum + 1e-9
