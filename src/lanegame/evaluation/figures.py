"""Figures (PNG, matplotlib Agg backend, headless).

Figures are drawn on explicit :class:`matplotlib.figure.Figure` objects (no pyplot state), so
they are safe in tests and worker processes. Each drawing function takes an ``Axes`` so that it
can serve as a panel of a larger figure.
"""

from __future__ import annotations

import io
import os

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..runio import atomic_write_bytes
from ..scenarios import Road

# Terrain colours: a grey map over the full value range [-1, 1], so paved (+0.5) is light,
# unpaved (-1) is black and intermediate terrain values show as intermediate greys.
TERRAIN_CMAP = "gray"
TERRAIN_RANGE = (-1.0, 1.0)
REGION_LINE = {"color": "tab:orange", "linestyle": "--", "linewidth": 1.5}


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
                  bbox_to_anchor=(0.5, 0.0), borderaxespad=4.6, fontsize=7, frameon=False,
                  handlelength=1.5)


def png_bytes(fig: Figure, dpi: int = 90) -> bytes:
    """The figure rendered as PNG bytes (for atomic writes and base64 embedding)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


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
    fig = Figure(figsize=(1.25 * cols + 0.6, n_rows * (0.13 * tallest + 1.1) + 0.4),
                 layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, cols, squeeze=False)
    for ax, road in zip(axes.ravel(), roads, strict=False):
        draw_terrain(ax, road, legend=False, region_labels=False)
        ax.set_ylabel("")
        ax.set_xlabel("lane", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.set_title(f"{road.name} ({road.n_regions} region{'s' if road.n_regions > 1 else ''})",
                     fontsize=8)
        ax.set_anchor("N")  # align the tops of roads of different lengths
    for ax in axes.ravel()[len(roads):]:
        ax.set_axis_off()
    fig.legend(handles=terrain_legend_handles(), loc="outside lower center", ncol=3,
               fontsize=8, frameon=False)
    return fig
