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


def plot_stress(table, ax=None, label: str | None = None, settled_only: bool = False):
    """S/E_f from both punches against ρ·d² (log–log) from a frames table
    (:func:`wadsim.pipeline.frames_table`). Unsettled frames are drawn hollow."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 4))
    loaded = table[table["s_top"] > 0]
    if settled_only:
        loaded = loaded[loaded["settled"]]
    line, = ax.plot(loaded["rho_d2"], loaded["s_top"], "-", label=label or "top punch")
    colour = line.get_color()
    ax.plot(loaded["rho_d2"], loaded["s_bottom"].where(loaded["s_bottom"] > 0), "--",
            color=colour, label=None if label else "bottom punch")
    settled = loaded["settled"].to_numpy(dtype=bool)
    ax.plot(loaded["rho_d2"][settled], loaded["s_top"][settled], "o", color=colour)
    ax.plot(loaded["rho_d2"][~settled], loaded["s_top"][~settled], "o", mfc="none",
            color=colour)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("ρ·d²")
    ax.set_ylabel("S / E_f")
    ax.legend()
    return ax
