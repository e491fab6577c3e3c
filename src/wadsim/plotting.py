"""Plots. Each function takes ``ax=None`` (a new figure is made) and returns the axes."""

from __future__ import annotations

import numpy as np

from .wad import Wad

_AXES = {"x": 0, "y": 1, "z": 2}


def plot_wad(wad: Wad, ax=None, projection: str = "xz", max_fibres: int | None = None,
             linewidth: float = 0.6):
    """Draw the fibres' bead chains projected on a plane (``"xz"``, ``"yz"`` or ``"xy"``).

    Each fibre is one line in its own colour; the box outline is drawn in black.
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    if len(projection) != 2 or any(c not in _AXES for c in projection):
        raise ValueError(f"projection must be two of x, y, z (e.g. 'xz'), got {projection!r}")
    i, j = _AXES[projection[0]], _AXES[projection[1]]
    if ax is None:
        aspect = wad.box[j] / max(wad.box[i], 1e-9)
        _, ax = plt.subplots(figsize=(5, float(np.clip(5 * aspect, 2, 12))))
    fibres = wad.fibres()[:max_fibres]
    segments = [f[:, [i, j]] for f in fibres]
    colours = plt.get_cmap("viridis")(np.linspace(0, 1, max(len(segments), 1)))
    ax.add_collection(LineCollection(segments, colors=colours, linewidths=linewidth))
    w, h = wad.box[i], wad.box[j]
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="black", linewidth=1.0)
    ax.set_xlim(-0.02 * w, 1.02 * w)
    ax.set_ylim(-0.02 * h, 1.02 * h)
    ax.set_aspect("equal")
    ax.set_xlabel(f"{projection[0]} / d")
    ax.set_ylabel(f"{projection[1]} / d")
    ax.set_title(f"{wad.n_fibres} fibres, {wad.n_beads} beads, ρ·d² = {wad.density:.3g}")
    return ax
