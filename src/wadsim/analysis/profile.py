"""How a frame's fibre is spread between the punches: pure functions on bead heights.

A wad compressed homogeneously keeps its density uniform from punch to punch and its
centre of mass at half the gap. A frictionless wad that is not yet a network cannot pass
the top punch's push on, so the punch sweeps the fibres it meets into a dense layer over
a loose rest (a compaction front, docs/onset.md): the slab densities and the centre's
height show it frame by frame.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

#: Columns of :func:`profile_table`.
PROFILE_COLUMNS = ("frame", "rho_d2", "h_over_d", "zcm_over_h", "slab", "z_over_h",
                   "rho_slab_d2", "rho_slab_over_mean")


def slab_densities(z, gap: float, side: float, length_per_bead: float,
                   n_slabs: int = 10) -> np.ndarray:
    """ρ·d² of ``n_slabs`` equal slabs of the punch gap [0, ``gap``]: the fibre length of
    the beads whose centres lie in a slab (each bead stands for ``length_per_bead`` of
    fibre) over the slab's volume L²·h/n. Their mean is the frame's ρ."""
    z = np.asarray(z, dtype=float)
    if n_slabs < 1:
        raise ValueError(f"n_slabs must be >= 1, got {n_slabs}")
    counts, _ = np.histogram(np.clip(z, 0.0, gap), bins=n_slabs, range=(0.0, gap))
    return counts * length_per_bead / (side * side * gap / n_slabs)


def centre_height(z, gap: float) -> float:
    """Height of the beads' centre of mass over the gap (0.5 for a homogeneous wad)."""
    return float(np.mean(np.asarray(z, dtype=float)) / gap)


def profile_table(frames: pd.DataFrame, heights, side: float, length_per_bead: float,
                  n_slabs: int = 10) -> pd.DataFrame:
    """One row per frame and slab (:data:`PROFILE_COLUMNS`) from the frames table and, per
    frame, its beads' heights (``heights[k]`` for the table's k-th row)."""
    rows = []
    for (_, frame), z in zip(frames.iterrows(), heights):
        gap = float(frame["h_over_d"])
        rho = slab_densities(z, gap, side, length_per_bead, n_slabs)
        zcm = centre_height(z, gap)
        for k, value in enumerate(rho):
            rows.append((int(frame["frame"]), float(frame["rho_d2"]), gap, zcm, k,
                         (k + 0.5) / n_slabs, float(value),
                         float(value / frame["rho_d2"])))
    return pd.DataFrame(rows, columns=list(PROFILE_COLUMNS))
