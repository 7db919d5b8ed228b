"""The cross-evaluation matrix as a heat map (matplotlib Agg, no display needed).

Terrains differ in scale (a ramp is climbed at a fraction of the flat efficiency), so the colour of
a cell is its design's value over the nominal's on that terrain (log scale, 1x is neutral), and the
text in it is the value itself with that ratio. Each terrain's best design gets a solid black box
(gid ``best:DESIGN:TERRAIN``), each terrain's own design a dashed box (gid ``own:DESIGN:TERRAIN``):
where the two coincide, the design optimised for the terrain is the best on it (the paper's
specialisation result). A design whose mean progress was not forward (slid back down the ramp)
has no ratio: it gets the worst colour and says so.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from .crosseval import CrossMatrix
from .tables import design_label, fmt, fmt_ratio

TICK_RATIOS = (0.125, 0.25, 0.5, 0.67, 0.8, 1.0, 1.25, 1.5, 2.0, 4.0, 8.0)
METRIC_LABELS = {"efficiency_m_per_j": "efficiency (m/J)", "speed_mps": "speed (m/s)"}


def heatmap_figure(matrix: CrossMatrix, averaged: str = "mean over seeds") -> Any:
    """The figure (not saved); its rectangles carry gids naming the cells they mark."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.patches import Rectangle

    rows, cols = len(matrix.designs), len(matrix.terrains)
    logs = np.full((rows, cols), np.nan)
    for i, design in enumerate(matrix.designs):
        for j, terrain in enumerate(matrix.terrains):
            ratio = matrix.ratio(design, terrain)
            if ratio is not None:
                logs[i, j] = math.log2(ratio)
    finite = np.abs(logs[np.isfinite(logs)])
    span = max(0.25, float(finite.max()) if finite.size else 0.25)
    for i, design in enumerate(matrix.designs):
        for j, terrain in enumerate(matrix.terrains):
            if matrix.went_back(design, terrain):
                logs[i, j] = -span  # no forward progress: the worst colour
    fig, ax = plt.subplots(figsize=(1.9 * cols + 2.2, 0.62 * rows + 1.9), dpi=110)
    cmap = plt.get_cmap("RdYlGn").with_extremes(bad="0.85")
    image = ax.imshow(np.ma.masked_invalid(logs), cmap=cmap, norm=TwoSlopeNorm(0.0, -span, span), aspect="auto")
    for i, design in enumerate(matrix.designs):
        for j, terrain in enumerate(matrix.terrains):
            value = matrix.value(design, terrain)
            stats = matrix.cells[(design, terrain)]
            text = fmt(value, 3)
            if matrix.went_back(design, terrain):
                text += "\nslid back"
            elif value is not None:
                text += f"\n{fmt_ratio(matrix.ratio(design, terrain))}"
            if stats.fell:
                text += f" fell {stats.fell}/{stats.ok}"
            if stats.failed:
                text += f" ({stats.failed} failed)"
            ax.text(j, i, text, ha="center", va="center", fontsize=8)
        for j, terrain in enumerate(matrix.terrains):
            if design in matrix.best(terrain):
                box = Rectangle((j - 0.47, i - 0.45), 0.94, 0.9, fill=False, lw=2.4, ec="black")
                box.set_gid(f"best:{design}:{terrain}")
                ax.add_patch(box)
            if matrix.own.get(terrain) == design:
                box = Rectangle((j - 0.41, i - 0.37), 0.82, 0.74, fill=False, lw=1.3, ec="0.15", ls="--")
                box.set_gid(f"own:{design}:{terrain}")
                ax.add_patch(box)
    ax.set_xticks(range(cols), matrix.terrains)
    ax.set_yticks(range(rows), [design_label(d) for d in matrix.designs])
    ax.set_xlabel("evaluated on")
    label = METRIC_LABELS.get(matrix.metric, matrix.metric)
    won = len(matrix.specialised())
    owned = sum(1 for t in matrix.terrains if matrix.own_is_best(t) is not None)
    ax.set_title(f"Cross-evaluation: {label}, {averaged}\nown design best on {won} of {owned} terrain(s) "
                 "(solid box: best on the terrain; dashed: its own design)", fontsize=9)
    bar = fig.colorbar(image, ax=ax, fraction=0.05, pad=0.03)
    # Fine ticks for a narrow range, powers of two for a wide one.
    ratios = [r for r in TICK_RATIOS if abs(math.log2(r)) <= span and (span <= 1.5 or math.log2(r).is_integer())]
    bar.set_ticks([math.log2(r) for r in ratios], labels=[f"{r:g}x" for r in ratios])
    bar.set_label("ratio to nominal on the terrain", fontsize=8)
    fig.tight_layout()
    return fig


def plot_heatmap(path: Path, matrix: CrossMatrix, averaged: str = "mean over seeds") -> Path:
    import matplotlib.pyplot as plt

    fig = heatmap_figure(matrix, averaged)
    fig.savefig(path)
    plt.close(fig)
    return path


def marked_cells(fig: Any) -> set[str]:
    """The gids of the marking boxes drawn on a heat map (what a test or a tool reads back)."""
    return {p.get_gid() for ax in fig.axes for p in ax.patches if p.get_gid()}
