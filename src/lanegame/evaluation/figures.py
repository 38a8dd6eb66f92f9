"""Figures (PNG, matplotlib Agg backend, headless).

Figures are drawn on explicit :class:`matplotlib.figure.Figure` objects (no pyplot state), so
they are safe in tests and worker processes. Each drawing function takes an ``Axes`` so that it
can serve as a panel of a larger figure.
"""

from __future__ import annotations

import io
import os
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from ..pipeline.roles import COMPOSITE, Role, is_primitive, policy_order, role_of
from ..pipeline.verdicts import METRICS, backend_order
from ..road import natural_key
from ..runio import atomic_write_bytes
from ..scenarios import Road
from .compare import display

# Terrain colours: a grey map over the full value range [-1, 1], so paved (+0.5) is light,
# unpaved (-1) is black and intermediate terrain values show as intermediate greys.
TERRAIN_CMAP = "gray"
TERRAIN_RANGE = (-1.0, 1.0)
REGION_LINE: dict[str, Any] = {"color": "tab:orange", "linestyle": "--", "linewidth": 1.5}


def terrain_legend_handles() -> list:
    """Legend entries of a terrain picture: paved (+0.5) and unpaved (-1) cells in the colours
    :func:`draw_terrain` gives them (docs/model.md section 1), and the region boundary line."""
    from matplotlib import colormaps

    cmap = colormaps[TERRAIN_CMAP]
    lo, hi = TERRAIN_RANGE

    def colour(v):
        return cmap((v - lo) / (hi - lo))

    return [Patch(facecolor=colour(0.5), edgecolor="tab:gray", label="paved (+0.5)"),
            Patch(facecolor=colour(-1.0), edgecolor="tab:gray", label="unpaved (-1)"),
            Line2D([], [], label="region boundary", **REGION_LINE)]


def draw_terrain(ax, road: Road, title: str | None = None, legend: bool = True,
                 region_labels: bool = True) -> None:
    """Draw ``road.terrain`` on ``ax``: rows top to bottom in driving order (row 1 at the top),
    lanes 1..L left to right, dashed lines at region boundaries, region labels on the right
    and (``legend``) a paved/unpaved legend under the picture. ``title`` defaults to the
    road's name."""
    n, lanes = road.terrain.shape
    d = road.region_length
    ax.imshow(road.terrain, cmap=TERRAIN_CMAP, vmin=TERRAIN_RANGE[0], vmax=TERRAIN_RANGE[1],
              interpolation="nearest", aspect="equal",
              extent=(-0.5, lanes - 0.5, n - 0.5, -0.5))
    # thin cell borders, so single cells can be counted
    ax.set_xticks(np.arange(-0.5, lanes, 1.0), minor=True)
    ax.set_yticks(np.arange(-0.5, n, 1.0), minor=True)
    ax.grid(which="minor", color="tab:gray", linewidth=0.4)
    ax.tick_params(which="minor", length=0)
    ax.set_xticks(range(lanes), [str(k + 1) for k in range(lanes)])
    ax.set_xlabel("lane")
    step = 1 if n <= 15 else d
    yt = list(range(0, n, step))
    ax.set_yticks(yt, [str(i + 1) for i in yt])
    ax.set_ylabel("row (driving order)")
    for r in range(1, road.n_regions):
        ax.axhline(r * d - 0.5, **REGION_LINE)
    if region_labels:
        for r in range(road.n_regions):
            ax.text(lanes - 0.5 + 0.15, r * d + (d - 1) / 2, f"region {r + 1}", va="center",
                    ha="left", fontsize=8, clip_on=False)
    ax.set_xlim(-0.5, lanes - 0.5)
    ax.set_ylim(n - 0.5, -0.5)
    ax.set_title(road.name if title is None else title)
    if legend:
        # below the lane axis, so that no cell is hidden
        # below the lane axis (the pad, in font sizes, clears its ticks and label), so that
        # no cell is hidden
        ax.legend(handles=terrain_legend_handles(), loc="upper center",
                  bbox_to_anchor=(0.5, 0.0), borderaxespad=4.0, fontsize=8, frameon=False,
                  handlelength=1.5)


def draw_gate(ax, road: Road, drive: np.ndarray, names: list[str],
              title: str | None = None, aspect: str = "equal", legend_ax=None,
              fontsize: float = 7) -> None:
    """Which primitive drives where along the road, as a picture of the road like
    :func:`draw_terrain` (rows top to bottom in driving order, lanes left to right):
    each cell in the colour of the primitive that drives most of the composite's long-run
    occupancy there, faded where the car seldom is (opacity: the cell's share of its row's
    occupancy), empty where it never is. ``drive`` (N, L, n) the long-run occupancy of each
    cell split by the driving primitive (:func:`lanegame.pipeline.compose.state_level`);
    ``names`` (n,) the primitives, in the legend when they drive somewhere."""
    from matplotlib import colormaps

    n_rows, lanes, n = drive.shape
    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    cell = drive.sum(axis=-1)  # (N, L)
    row = cell.sum(axis=1, keepdims=True)
    alpha = np.divide(cell, row, out=np.zeros_like(cell), where=row > 0)
    alpha = np.clip(alpha / max(float(alpha.max()), 1e-12), 0.0, 1.0)
    who = drive.argmax(axis=-1)
    rgba = np.ones((n_rows, lanes, 4))
    rgba[..., :3] = np.asarray([cmap(i % cmap.N)[:3] for i in range(n)])[who]
    rgba[..., 3] = np.where(cell > 1e-9, 0.15 + 0.85 * alpha, 0.0)
    ax.imshow(rgba, interpolation="nearest", aspect=aspect,
              extent=(-0.5, lanes - 0.5, n_rows - 0.5, -0.5))
    ax.set_xticks(range(lanes), [str(k + 1) for k in range(lanes)])
    ax.set_xlabel("lane")
    d = road.region_length
    step = 1 if n_rows <= 15 else d
    yt = list(range(0, n_rows, step))
    ax.set_yticks(yt, [str(i + 1) for i in yt])
    for r in range(1, road.n_regions):
        ax.axhline(r * d - 0.5, **REGION_LINE)
    # the unpaved cells outlined, so the picture reads against the terrain
    for n_, l_ in zip(*np.nonzero(road.terrain <= 0), strict=True):
        ax.add_patch(Rectangle((l_ - 0.5, n_ - 0.5), 1, 1, fill=False,
                           edgecolor="0.4", linewidth=0.4, hatch="////"))
    used = sorted(set(who[cell > 1e-9].ravel().tolist()))
    handles = [Patch(facecolor=cmap(i % cmap.N), label=names[i]) for i in used]
    if legend_ax is None:
        ax.legend(handles=handles, fontsize=fontsize, loc="upper left",
                  bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    else:
        handles += [Patch(facecolor="white", edgecolor="0.4", hatch="////",
                          label="unpaved cell"),
                    Patch(facecolor="0.5", alpha=0.25, label="faded: seldom driven")]
        legend_ax.set_axis_off()
        legend_ax.legend(handles=handles, fontsize=fontsize, loc="upper left",
                         title="drives the cell", title_fontsize=fontsize, frameon=False,
                         ncol=1 if len(handles) <= 8 else 2)
    ax.set_title("who drives where" if title is None else title)


def png_bytes(fig: Figure, dpi: int = 90) -> bytes:
    """The figure rendered as PNG bytes (for atomic writes and base64 embedding)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def outside_legend(ax, **kw):
    """A legend to the right of ``ax``, outside the axes, so that it never covers data (with
    a constrained layout the figure makes room for it)."""
    return ax.legend(**{"fontsize": 7, "loc": "upper left", "bbox_to_anchor": (1.01, 1.0),
                        "borderaxespad": 0.0, "frameon": False, **kw})


def save_terrain_png(road: Road, path: str | os.PathLike, dpi: int = 100) -> None:
    """Write the terrain of ``road`` to the PNG file ``path`` (atomically)."""
    n, lanes = road.terrain.shape
    fig = Figure(figsize=(0.45 * lanes + 2.4, max(3.1, 0.3 * n + 1.8)), layout="constrained")
    FigureCanvasAgg(fig)
    draw_terrain(fig.add_subplot(), road)
    atomic_write_bytes(path, png_bytes(fig, dpi))


def roads_figure(roads: list[Road], max_per_row: int = 11) -> Figure:
    """The terrain of several roads side by side (one panel each, the same scale of cells),
    with region boundaries and one shared paved/unpaved legend."""
    cols = min(len(roads), max_per_row)
    n_rows = -(-len(roads) // cols)
    tallest = max(r.rows for r in roads)
    # at least the width of the shared legend (three entries in a row) below the panels
    fig = Figure(figsize=(max(1.25 * cols + 0.6, 4.6), n_rows * (0.13 * tallest + 1.1) + 0.4),
                 layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, cols, squeeze=False)
    for ax, road in zip(axes.ravel(), roads, strict=False):
        draw_terrain(ax, road, legend=False, region_labels=False)
        ax.set_ylabel("")
        ax.set_xlabel("lane", fontsize=8)
        ax.tick_params(labelsize=8)
        ax.set_title(f"{road.name} ({road.n_regions} region{'s' if road.n_regions > 1 else ''})",
                     fontsize=8)
        ax.set_anchor("N")  # align the tops of roads of different lengths
    for ax in axes.ravel()[len(roads):]:
        ax.set_axis_off()
    fig.legend(handles=terrain_legend_handles(), loc="outside lower center", ncol=3,
               fontsize=8, frameon=False)
    return fig


# ----------------------------------------------------------------------------------------------
# The report's figures

_ROLE_STYLE = {  # marker, colour, label of each policy role in the scatter figures
    (Role.COMPOSITE,): ("D", "tab:red", "composites"),
    (Role.PRIMITIVE,): ("o", "tab:blue", "primitives"),
    (Role.DEMONSTRATOR, Role.BASELINE): ("s", "tab:gray", "baselines"),
    (Role.ORACLE,): ("*", "goldenrod", "oracle (optimal)"),
}


def road_figure(g: pd.DataFrame, road: str) -> bytes:
    """Small multiples of one road: a panel per rate (off-paved, collisions, reward), the
    policies as rows (composites on top, the oracle at the bottom), one marker per backend with
    its 95% half-width as a horizontal bar."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    policies = policy_order(g["policy"])
    labels = backend_order(g["label"])
    P = len(policies)
    fig = Figure(figsize=(11.0, 0.3 * P * max(1.0, len(labels) / 4) + 1.6),
                 layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3, sharey=True)
    y = np.arange(P)
    offsets = (np.arange(len(labels)) - (len(labels) - 1) / 2) * (0.7 / max(1, len(labels)))
    markers = "osD^vP*X"
    for ax, (metric, ci, name, low) in zip(axes, METRICS, strict=True):
        for k, label in enumerate(labels):
            m = g[g.label == label].groupby("policy")[[metric, ci]].mean().reindex(policies)
            ax.errorbar(m[metric], y + offsets[k], xerr=m[ci].fillna(0), fmt=markers[k % 8],
                        markersize=4, capsize=2, linewidth=1, label=label)
        for i, p in enumerate(policies):  # shade the composites' rows
            if role_of(p) is Role.COMPOSITE:
                ax.axhspan(i - 0.45, i + 0.45, color="tab:red", alpha=0.07, linewidth=0)
        ax.set_title(f"{name} ({'lower' if low else 'higher'} is better)", fontsize=9)
        ax.grid(axis="x", alpha=0.3)
        ax.tick_params(labelsize=8)
    axes[0].set_yticks(y, [display(p) for p in policies])
    for tick, p in zip(axes[0].get_yticklabels(), policies, strict=False):
        if role_of(p) is Role.COMPOSITE:
            tick.set_fontweight("bold")
    axes[0].set_ylim(P - 0.5, -0.5)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center",
               ncol=len(labels), fontsize=8, frameon=False)
    fig.suptitle(road, fontsize=10)
    return png_bytes(fig)


def scatter_figure(pairs: pd.DataFrame, metric: str, stats: pd.DataFrame) -> bytes:
    """Grid (x) against each other backend (y) for one rate: a panel per backend, one point
    per (road, policy) with 95% half-widths on both axes, the line y = x, and the panel's
    agreement statistics (:func:`agreement`) in its corner."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    name = next(n for m, _c, n, _l in METRICS if m == metric)
    p = pairs[pairs.metric == metric]
    labels = list(backend_order(p["backend"]))
    ncols = min(2, len(labels))
    nrows = -(-len(labels) // ncols)
    fig = Figure(figsize=(3.3 * ncols + 0.3, 3.2 * nrows + 0.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    lo = float(np.nanmin(np.r_[p["x"] - p["x_ci95"].fillna(0), p["y"] - p["y_ci95"].fillna(0)]))
    hi = float(np.nanmax(np.r_[p["x"] + p["x_ci95"].fillna(0), p["y"] + p["y_ci95"].fillna(0)]))
    pad = 0.05 * max(hi - lo, 1e-3)
    lim = (lo - pad, hi + pad)
    seen = set()
    for ax, label in zip(axes.ravel(), labels, strict=False):
        q = p[p.backend == label]
        ax.plot(lim, lim, color="grey", linewidth=0.8, linestyle="--", zorder=0)
        for r, (marker, colour, text) in _ROLE_STYLE.items():
            sel = q[q.policy.map(role_of).isin(r)]
            if sel.empty:
                continue
            ax.errorbar(sel["x"], sel["y"], xerr=sel["x_ci95"].fillna(0),
                        yerr=sel["y_ci95"].fillna(0), fmt=marker, color=colour,
                        markersize=6 if Role.ORACLE in r else 4, elinewidth=0.6, capsize=1.5,
                        alpha=0.85, label=None if r in seen else text)
            seen.add(r)
        st = stats[(stats.metric == metric) & (stats.backend == label)]
        title = f"{label} against grid"
        if len(st):  # in the title, not in a corner of the axes: no point is covered
            s0 = st.iloc[0]
            title += (f"\nn = {s0['points']}, bias {s0['bias']:+.3f}\nr = {s0['r']:.2f}, "
                      f"rho = {s0['rho']:.2f}, within CI {s0['within CI']:.0%}")
        ax.set_xlim(lim)
        ax.set_ylim(lim)
        ax.set_aspect("equal")
        ax.set_xlabel(f"grid {name}", fontsize=8)
        ax.set_ylabel(f"{label}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(title, fontsize=8)
    for ax in axes.ravel()[len(labels):]:
        ax.set_axis_off()
    handles, texts = [], []
    for ax in axes.ravel():
        for h, t_ in zip(*ax.get_legend_handles_labels(), strict=True):
            if t_ not in texts:
                handles.append(h)
                texts.append(t_)
    fig.legend(handles, texts, loc="outside lower center", ncol=len(texts), fontsize=8,
               frameon=False)
    fig.suptitle(f"{name}: grid (x) against each backend (y)", fontsize=9)
    return png_bytes(fig)


# the composites and the oracle in Figures 4.24/4.25: marker, colour, size, legend label
_RATE_STYLE = (
    ("composite", "o", "k", 8, "composite (mixture)"),
    ("composite-purified", "^", "tab:red", 7, "composite, purified"),
    ("composite-assigned", "s", "tab:blue", 7, "composite, assigned"),
    ("composite-assigned-rows", "d", "tab:cyan", 7, "composite, assigned per row"),
    ("composite-gpi", "v", "tab:purple", 7, "composite, GPI per state"),
    ("composite-gated", "P", "tab:olive", 8, "composite, gated per state"),
    ("optimal", "*", "tab:green", 11, "optimal (oracle)"),
)
#: The type of the report's figures, in points: at 90 dpi shown at 100% (the report's page is
#: 1,168 px wide, a figure at most 12.9 in), 8 pt are 10 px on the screen.
FONT = 9

def coincident_groups(series: dict[str, np.ndarray], tol: float) -> list[list[str]]:
    """The names of ``series`` (each (R,), one value per road) grouped where the lines would
    lie on top of each other: every value within ``tol`` of the group's first line. Groups in
    the order of their first member."""
    groups: list[list[str]] = []
    for name, y in series.items():
        for g in groups:
            first = series[g[0]]
            if np.all(np.isnan(first) == np.isnan(y)) and np.nanmax(
                    np.abs(np.nan_to_num(first - y)), initial=0.0) <= tol:
                g.append(name)
                break
        else:
            groups.append([name])
    return groups


def _road_lengths(roads: list[str]) -> dict[str, int]:
    from ..errors import UserError
    from ..scenarios import load_road

    out = {}
    for r in roads:
        try:
            out[r] = load_road(r).rows
        except (UserError, OSError, KeyError, ValueError):
            out[r] = 0  # a road of the user's own: no length known, first
    return out


#: Thesis Figures 4.24 and 4.25 as an evaluation and the reproduction report draw them: (file
#: stem, metric, title, y label).
THESIS_RATE_FIGURES = (
    ("figure_4_24", "off_paved_rate", "Off-paved rate per road (thesis Figure 4.24)",
     "off-paved steps per step"),
    ("figure_4_25", "collision_rate", "Collisions per road (thesis Figure 4.25)",
     "collisions per step"))


def thesis_rate_pngs(metrics: pd.DataFrame) -> dict[str, bytes]:
    """:data:`THESIS_RATE_FIGURES` of ``metrics`` (:func:`thesis_rate_figure`), PNG bytes by
    file stem: drawn once and shared by the evaluation's files and the report."""
    return {name: thesis_rate_figure(metrics, metric, title, ylabel)
            for name, metric, title, ylabel in THESIS_RATE_FIGURES}


def thesis_rate_figure(metrics: pd.DataFrame, metric: str, title: str, ylabel: str,
                       reference: pd.DataFrame | None = None) -> bytes:
    """Thesis Figures 4.24 (off-paved) / 4.25 (collisions): every policy per road, roads sorted
    by length. The roads are categories, so each policy is a marker, never a line from one
    road to the next; within a road the groups stand side by side: the primitives (one colour,
    one legend entry) with their average and the thesis's primitive average (Appendix C,
    ``reference``: policy x road, default the shipped table of ``metric``) on the left, the
    baselines in the middle, the composites, the thesis's composite and the oracle on the
    right. Composites that coincide (within 1% of the axis' span on every road) are one
    marker, labelled with every name it stands for; the legend is outside the axes (it never
    covers a point), at :data:`FONT` points."""
    from .tables import reference_tables

    roads = list(dict.fromkeys(metrics["road"]))
    lengths = _road_lengths(roads)
    roads.sort(key=lambda r: (lengths[r], natural_key(r)))
    t = metrics.pivot_table(index="policy", columns="road", values=metric)[roads]
    fig = Figure(figsize=(12.0, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x = np.arange(len(roads), dtype=float)
    prim = [p for p in t.index if is_primitive(p)]
    baselines = [p for p in t.index if role_of(p).is_baseline]  # expert, random, keep-lane
    if reference is None:
        reference = reference_tables().get(metric)
    have = [] if reference is None else [r for r in roads if r in reference.columns]
    left, mid = -0.27, -0.05
    if prim:
        vals = t.loc[prim].to_numpy(dtype=float)
        names = ", ".join(prim) if len(prim) <= 3 else f"{prim[0]}..{prim[-1]}"
        ax.scatter(np.repeat(x[None, :] + left, len(prim), axis=0).ravel(), vals.ravel(),
                   s=22, color="tab:blue", alpha=0.55, linewidths=0,
                   label=f"primitives ({names}; a dot each)")
        ax.scatter(x + left, t.loc[prim].mean(axis=0), marker="_", s=420, linewidths=2.2,
                   color="k", label="primitive average")
    if have:
        assert reference is not None  # have is empty without a reference
        xi = np.asarray([roads.index(r) for r in have], dtype=float)
        ax.scatter(xi + left, reference.drop(index="composite")[have].mean(axis=0), marker="_",
                   s=420, linewidths=2.2, color="0.6", label="thesis primitive average")
        ax.scatter(xi + 0.08, reference.loc["composite", have], marker="s", s=60, color="0.6",
                   label="thesis composite")
    for k, p in enumerate(baselines):
        ax.scatter(x + mid, t.loc[p], marker="x", s=40, linewidths=1.5,
                   color=("tab:brown", "tab:pink", "tab:gray")[k % 3], label=p)
    styles = {name: rest for name, *rest in _RATE_STYLE}
    shown = {n: t.loc[n].to_numpy(dtype=float) for n, *_ in _RATE_STYLE if n in t.index}
    shown |= {p: t.loc[p].to_numpy(dtype=float) for p in t.index
              if role_of(p) is Role.COMPOSITE and p not in shown}
    span = float(np.nanmax(t.to_numpy(dtype=float)) - np.nanmin(t.to_numpy(dtype=float)))
    groups = coincident_groups(shown, 0.01 * max(span, 1e-12))
    # side by side right of the thesis's composite, so that no marker hides another
    offsets = np.linspace(0.17, 0.36, len(groups)) if len(groups) > 1 else [0.2] * len(groups)
    for off, group in zip(offsets, groups, strict=True):
        marker, colour, size, name = styles.get(group[0], ("X", "tab:orange", 7, group[0]))
        label = name if len(group) == 1 else " = ".join(group) + " (one marker)"
        ax.plot(x + off, shown[group[0]], linestyle="none", marker=marker, color=colour,
                markersize=size, markeredgecolor="white", markeredgewidth=0.5, label=label)
    for b in x[:-1] + 0.5:  # the roads apart
        ax.axvline(b, color="0.85", linewidth=0.8, zorder=0)
    ax.set_xlim(-0.5, len(roads) - 0.5)
    ax.set_xticks(x, roads, fontsize=FONT)
    ax.tick_params(axis="y", labelsize=FONT)
    ax.set_ylabel(ylabel, fontsize=FONT + 1)
    ax.set_title(title, fontsize=FONT + 2)
    ax.grid(axis="y", alpha=0.3)
    outside_legend(ax, fontsize=FONT)
    return png_bytes(fig)


def thesis_figure(pairs: dict[str, pd.DataFrame]) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 3.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(pairs), squeeze=False)[0]
    for ax, (metric, p) in zip(axes, pairs.items(), strict=True):
        comp = p.policy == COMPOSITE
        ax.scatter(p.loc[~comp, "thesis"], p.loc[~comp, "ours"], s=12, label="primitives")
        ax.scatter(p.loc[comp, "thesis"], p.loc[comp, "ours"], s=24, marker="D",
                   label="composite")
        hi = max(float(p[["thesis", "ours"]].max().max()), 1e-3) * 1.05
        ax.plot([0, hi], [0, hi], color="grey", linewidth=0.8)
        ax.set_xlabel("thesis (Appendix C)")
        ax.set_ylabel("lanegame (grid)")
        ax.set_title(metric.replace("off_paved", "off-paved").replace("_", " "),
                     fontsize=FONT + 1)
        ax.tick_params(labelsize=FONT)
    # one legend under both panels, outside the axes
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=2,
               fontsize=FONT, frameon=False)
    return png_bytes(fig)


# ---------------------------------------------------------------------------------------------
# The figures of lanegame compose (thesis Figures 4.12-4.22) and lanegame evaluate (Figures
# 4.24 and 4.25), drawn by their writers (lanegame.evaluation.runs)


REGION_COLOURS = ("tab:blue", "tab:green", "tab:red", "tab:purple", "tab:orange", "tab:brown",
                  "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


def composition_figure(road: Road, result, usage, collisions,
                       title: str | None = None, drive: np.ndarray | None = None) -> bytes:
    """The four panels of thesis Figures 4.12-4.22 as PNG bytes (``result``: a
    :class:`lanegame.learning.composition.CompositionResult`); with ``drive`` (N, L, n)
    (the gated composite's long-run occupancy by cell and driving primitive,
    :func:`lanegame.pipeline.compose.state_level`) a fifth: which primitive drives where
    along the road (:func:`lanegame.evaluation.figures.draw_gate`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..evaluation.figures import draw_gate, draw_terrain, png_bytes

    R = road.n_regions
    height = 3.6 if road.rows <= 15 else 4.6
    if drive is None:
        fig = Figure(figsize=(12.8, height), layout="constrained")
        FigureCanvasAgg(fig)
        axs = fig.subplots(1, 4, width_ratios=[0.8, 1.4, 1.2, 1.4])
    else:
        # the gate on a row of its own, wide enough to read at 100% (at least 300 px of the
        # 1,152 the figure is wide, its legend at 10 points)
        fig = Figure(figsize=(12.8, 2 * height + 0.3), layout="constrained")
        FigureCanvasAgg(fig)
        rows = fig.subfigures(2, 1)
        assert isinstance(rows, np.ndarray)  # two rows: an array of subfigures
        top, bottom = rows
        axs = top.subplots(1, 4, width_ratios=[0.8, 1.4, 1.2, 1.4])
        gate, key = bottom.subplots(1, 2, width_ratios=[1.0, 1.6])
        draw_gate(gate, road, drive, result.names, "(e) gate: who drives where",
                  aspect="auto", legend_ax=key, fontsize=10)
    draw_terrain(axs[0], road, "(a) " + road.name)
    colours = [REGION_COLOURS[r % len(REGION_COLOURS)] for r in range(R)]
    it = np.arange(1, result.game_values.shape[0] + 1)
    for r in range(R):
        axs[1].plot(it, result.game_values[:, r], color=colours[r], label=f"region {r + 1}",
                    linewidth=1)
    axs[1].set_xlabel("iteration")
    axs[1].set_ylabel("game value (normalised)")
    axs[1].set_title("(b) game value per region")
    if R <= 5:  # below the axes: the region lines run along the top of the panel
        axs[1].legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.2),
                      ncol=min(R, 3), frameon=False)
    L = road.lanes
    x = np.arange(1, L + 2)
    for r in range(R):
        axs[2].plot(x, np.r_[usage[r], collisions[r]], marker="o", color=colours[r],
                    linewidth=1, markersize=3)
    axs[2].set_xticks(x, [str(k) for k in range(1, L + 1)] + ["coll."])
    axs[2].set_xlabel(f"lane (1-{L}) / collisions")
    axs[2].set_ylabel("share of steps")
    axs[2].set_title("(c) lane usage, collisions")
    n = len(result.names)
    width = 0.8 / R
    for r in range(R):
        axs[3].bar(np.arange(n) + (r - (R - 1) / 2) * width, result.final_weights[r], width,
                   color=colours[r])
    axs[3].set_xticks(np.arange(n), result.names, fontsize=8)
    axs[3].set_ylabel("weight")
    axs[3].set_title("(d) final weights")
    if title:
        fig.suptitle(title, fontsize=10)
    return png_bytes(fig)
