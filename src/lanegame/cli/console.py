"""Tables as the console shows them: at most :data:`WIDTH` characters a line, no column that
holds nothing. The files keep every column; a console table is what a person reads after a
run, with the run's files named for the rest."""

from __future__ import annotations

import pandas as pd

from ..fmt import fixed

__all__ = ["WIDTH", "metrics_text"]

#: The widest line a console table prints.
WIDTH = 100

# each rate with its 95% half-width, as one column "rate ± half-width" under a short header
_RATES = (("off_paved_rate", "off_paved_ci95", "off-paved"),
          ("collision_rate", "collision_ci95", "collisions"),
          ("reward_per_step", "reward_ci95", "reward/step"))
_EXACT = (("exact_off_paved_rate", "exact off-paved"), ("exact_collision_rate", "exact coll."))


def metrics_text(metrics: pd.DataFrame, width: int = WIDTH) -> str:
    """The metrics table (one row per road and policy, the columns of ``metrics.csv``) in at
    most ``width`` characters a line: the columns every row shares (backend, traffic, steps,
    replicates) said once above it, each rate beside its 95% half-width (``0.0767 ±0.0587``),
    the exact long-run rates where there are any; a column that is blank in every row (NaN)
    is left out. When even that is too wide, the columns on the right go, and a last line
    says so."""
    m = metrics.dropna(axis=1, how="all")
    shared = [c for c in ("backend", "traffic", "steps", "replicates")
              if c in m and m[c].nunique(dropna=False) == 1]
    head = ("every row: " + ", ".join(f"{c} {m[c].iloc[0]}" for c in shared)
            if len(m) and shared else "")
    rate = fixed(4)
    cols: dict[str, list[str]] = {}
    for c in ("road", "policy", "backend", "traffic", "steps", "replicates"):
        if c in m and c not in shared:
            cols[c] = [str(v) for v in m[c]]
    for value, ci, name in _RATES:
        if value in m:
            half = (m[ci] if ci in m else pd.Series(float("nan"), index=m.index)).astype(float)
            cols[name] = [rate(v) + ("" if pd.isna(h) else f" ±{rate(h)}")
                          for v, h in zip(m[value].astype(float), half, strict=True)]
    for value, name in _EXACT:
        if value in m:
            cols[name] = ["" if pd.isna(v) else rate(v) for v in m[value]]
    table = pd.DataFrame(cols)
    dropped: list[str] = []
    text = table.to_string(index=False)
    while max(map(len, text.splitlines()), default=0) > width and table.shape[1] > 2:
        dropped.insert(0, str(table.columns[-1]))
        table = table.iloc[:, :-1]
        text = table.to_string(index=False)
    lines = ([head] if head else []) + [text]
    if dropped:
        lines.append(f"(not shown here: {', '.join(dropped)}; every column is in metrics.csv)")
    return "\n".join(lines)
