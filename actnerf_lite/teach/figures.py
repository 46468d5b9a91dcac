"""Figures that a student can read: heat maps scaled at a high percentile, with a colour bar.

Uncertainty maps are heavy-tailed (a few pixels at an object's silhouette disagree far more than
the rest), so scaling the colours at the maximum leaves the picture nearly black. Scaling at the
99th percentile shows the structure; the few brighter pixels saturate, and the colour bar's label
says so.
"""
from __future__ import annotations

import numpy as np

#: Heat maps are scaled at this percentile of their values.
PERCENTILE = 99.0


def robust_max(values, percentile: float = PERCENTILE) -> float:
    """The ``percentile``-th percentile of the finite values (a tiny positive number when all are 0)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    top = float(np.percentile(v, percentile)) if v.size else 0.0
    return top if top > 0 else max(float(v.max()) if v.size else 0.0, 1e-12)


def heatmap(ax, image, vmax: float | None = None, label: str | None = None, cmap: str = "inferno",
            colorbar: bool = True, percentile: float = PERCENTILE):
    """Show ``image`` (H, W) on ``ax`` from 0 to ``vmax`` (default: its ``percentile``-th
    percentile), axes hidden; with a colour bar labelled ``label`` unless ``colorbar`` is False.
    Returns the image artist (pass it to ``fig.colorbar`` for one bar shared by a row)."""
    img = np.asarray(image.detach().cpu() if hasattr(image, "detach") else image, float)
    vmax = robust_max(img, percentile) if vmax is None else vmax
    art = ax.imshow(img, cmap=cmap, vmin=0.0, vmax=vmax)
    ax.set_xticks([])
    ax.set_yticks([])
    if colorbar:
        ax.figure.colorbar(art, ax=ax, fraction=0.046, pad=0.04, label=label)
    return art
