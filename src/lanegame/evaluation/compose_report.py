"""The report of a ``lanegame compose`` run directory (Phase 2 on one road, thesis Algorithm 3;
docs/model.md section 4), built through the report engine
(:func:`lanegame.evaluation.report.write_report`) from the run read back
(:func:`lanegame.evaluation.runs.load_composition`).

It answers first: a verdict of at most five lines (the road and the basis, the dominant
primitive of each region, how close the multiplicative-weights game values are to the linear
programme's, the composites' worst case over nature's traffic processes against the
primitives', the assignment), then the composition's figure (as thesis Figures 4.12-4.22),
then the tables: the final games, the worst cases, the assignment, the state-level gate (long
tables folded).
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ..errors import UserError
from ..pipeline.results import RoadComposition
from ..pipeline.roles import Role, is_primitive, role_of
from .sections import Report, Section

__all__ = ["composition_report", "is_composition_run", "load_composition_report"]


def is_composition_run(run_dir: Path) -> bool:
    """Whether ``run_dir`` is a ``lanegame compose`` run directory."""
    man = Path(run_dir) / "manifest.json"
    try:
        return json.loads(man.read_text()).get("command") == "compose"
    except (OSError, ValueError, AttributeError):
        return False


def _dominant(rc: RoadComposition) -> str:
    """``region 1 R3 (1.00), region 2 R4 (0.93), ...``: each region's largest final weight."""
    fw = rc.final_weights
    return ", ".join(f"region {r + 1} {rc.names[int(fw[r].argmax())]} ({fw[r].max():.2f})"
                     for r in range(fw.shape[0]))


def _worst_lines(worst: pd.DataFrame, processes: int | None) -> list[str]:
    """The composites' worst-case reward per step against the best primitive's worst case,
    over nature's ``processes`` traffic processes."""
    w = worst.set_index("policy").reward_per_step
    prim = w[[is_primitive(p) for p in w.index]]
    if prim.empty:
        return []
    best, best_v = str(prim.idxmax()), float(prim.max())
    comps = w[[role_of(p) is Role.COMPOSITE for p in w.index]]
    above = [str(p) for p, v in comps.items() if v >= best_v - 1e-9]
    top = str(comps.idxmax()) if len(comps) else None
    if top is None:
        return []
    line = (f"Against nature's {processes or ''} traffic processes the best primitive's worst "
            f"case is {best_v:.4f} reward per step ({best}); ")
    line += (f"{len(above)} of {len(comps)} composites are at least as good, the best "
             f"{top} at {float(comps.max()):.4f}.")
    return [line]


def verdict_lines(rc: RoadComposition) -> list[str]:
    """At most five computed lines on the composition ``rc``."""
    cfg = rc.config
    lines = [f"{rc.road.name} composed from the basis {', '.join(rc.names)}: "
             f"{cfg.iterations} Hedge iterations, {cfg.values} values, {cfg.nature} nature, "
             f"{cfg.solver} solver.",
             f"Dominant primitive per region: {_dominant(rc)}."]
    g = rc.games
    if len(g) and {"lp_value", "mw_value"} <= set(g.columns):
        gap = float((g.lp_value - g.mw_value).abs().max())
        lines.append(f"The multiplicative-weights game value is within {gap:.2e} of the "
                     f"linear programme's on every one of the {len(g)} regions' final games.")
    if rc.worst_case is not None and len(rc.worst_case):
        n = (int(rc.nature.process.nunique())
             if rc.nature is not None and "process" in rc.nature else None)
        lines += _worst_lines(rc.worst_case, n)
    a = rc.assignment
    if len(a) and "primitive" in a:
        first = a[a.composite == a.composite.iloc[0]]
        lines.append(f"The assigned composite drives {' | '.join(first.primitive.astype(str))} "
                     f"over its {len(first)} segments.")
    return lines[:5]


def composition_report(rc: RoadComposition, figure: bytes = b"") -> Report:
    """The report of one composition: the verdict, the figure (PNG, when there is one), the
    final games, the worst cases over nature, the assignment and the state-level gate."""
    cfg = rc.config
    sections = [Section("Verdict", [], verdict=verdict_lines(rc))]
    if figure:
        sections.append(Section("The composition", [], figures=[(
            "composition", figure, f"{rc.road.name}, as thesis Figures 4.12-4.22: (a) the "
            f"terrain and its regions, (b) each region's game value over the iterations, (c) "
            f"the lanes driven and the collisions, (d) the final weights, (e) which member "
            f"drives where.")]))
    games = rc.games.drop(columns=[c for c in ("lp_weights",) if c in rc.games])
    sections.append(Section("The final games", [
        "Per region: the value of the last iteration's game by multiplicative weights "
        "(mw_value) and by a linear programme (lp_value), and the mixture's check against "
        "nature's best reply (mw_check, within mw_check_bound of the value)."],
        [("games per region", games)]))
    if rc.worst_case is not None and len(rc.worst_case):
        tables = [("worst case per policy", rc.worst_case)]
        details = [("every policy under every process", rc.nature)] if rc.nature is not None \
            else []
        sections.append(Section("Worst case over nature's traffic processes", [
            "Exact long-run rates of each policy under its worst process."], tables,
            details=details))
    if len(rc.assignment):
        sections.append(Section("The assignment", [
            "The exact search's primitive per segment (one primitive per region; per row "
            "with assign_rows)."], [("assignment", rc.assignment)]))
    if len(rc.gate):
        sections.append(Section("State-level composites", [
            "Per region the share of states (state_share) and of the long-run occupancy "
            "(occupancy_share) each member drives (docs/model.md section 4.9)."],
            [("gate", rc.gate)]))
    sections.append(Section("Settings", [
        f"Basis: {rc.basis_dir} (SHA-256 {rc.basis_hash[:12]}), primitives "
        f"{', '.join(rc.names)}; values from {rc.values_from}.",
        f"Composition: T = {cfg.iterations}, {cfg.step_size} step, {cfg.values} values, "
        f"{cfg.nature} nature, {cfg.solver} solver, region values refreshed every "
        f"{cfg.refresh_every} iterations, seed {cfg.seed}.",
        f"Composed in {rc.seconds:.1f} s."], bullets=True))
    return Report(f"lanegame composition of {rc.road.name}", sections)


def load_composition_report(run_dir: Path) -> Report:
    """:func:`composition_report` of the compose run in ``run_dir`` (its figure.png shown)."""
    from .runs import load_composition

    run_dir = Path(run_dir)
    for name in ("manifest.json", "games.csv", "weights.csv", "gate.npz"):
        if not (run_dir / name).is_file():
            raise UserError(f"{run_dir}: DIR: no {name} (is this a lanegame compose run?)")
    png = run_dir / "figure.png"
    return composition_report(load_composition(run_dir),
                              png.read_bytes() if png.is_file() else b"")
