"""Which bead pairs the model lets touch, and which are near: pure functions on arrays.

Beads are indexed 0..N−1 in wad order: each fibre's beads are contiguous and in contour
order, so the neighbours of bead i along its fibre are i ± 1. A *bead contact* is a pair of
beads closer than d, minus the pairs the model excludes from contacts (the 1-2, 1-3 and
1-4 neighbours along a fibre, the deck's ``special_bonds lj/coul 0 0 0``). *Near* pairs
(closer than :func:`link_distance`) are what the analysis merges contacts into fibre
crossings with (:mod:`wadsim.analysis.contacts`, which explains the distance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .calibration import FIBRE_DIAMETER

#: Bead pairs along one fibre that never count as contacts (1-2, 1-3 and 1-4 neighbours),
#: as in the model's ``special_bonds lj/coul 0 0 0``.
EXCLUDED_NEIGHBOURS = 3


@dataclass(frozen=True)
class BeadPairs:
    """Bead pairs of one frame, i < j (0-based)."""

    i: np.ndarray
    j: np.ndarray
    distance: np.ndarray

    def __len__(self) -> int:
        return len(self.i)

    def select(self, mask: np.ndarray) -> "BeadPairs":
        return BeadPairs(self.i[mask], self.j[mask], self.distance[mask])


def link_distance(bead_spacing: float, diameter: float = FIBRE_DIAMETER) -> float:
    """Centre distance under which two beads count as near for merging (d + b/√2)."""
    return diameter + bead_spacing / math.sqrt(2)


def near_pairs(positions: np.ndarray, fibre_id: np.ndarray, contour: np.ndarray,
               bead_spacing: float, *, diameter: float = FIBRE_DIAMETER,
               excluded_neighbours: int = EXCLUDED_NEIGHBOURS) -> tuple[BeadPairs, np.ndarray]:
    """Every bead pair that matters for contacts and merging, and which are contacts.

    Returns the near pairs (distance < :func:`link_distance`, sorted by (i, j)) and a
    mask of those that are bead contacts (distance < d and not excluded neighbours).
    Same-fibre pairs are kept only if they are contacts or lie more than
    link_distance + d apart along the contour (see the module docstring).
    """
    cutoff = link_distance(bead_spacing, diameter)
    tree = cKDTree(positions)
    ij = tree.query_pairs(cutoff, output_type="ndarray")
    if len(ij) == 0:
        empty = BeadPairs(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
        return empty, np.zeros(0, bool)
    i, j = ij[:, 0].astype(np.int64), ij[:, 1].astype(np.int64)
    swap = i > j
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    r = np.linalg.norm(positions[i] - positions[j], axis=1)
    same = fibre_id[i] == fibre_id[j]
    contact = (r < diameter) & ~(same & (j - i <= excluded_neighbours))
    far_along = np.abs(contour[j] - contour[i]) > cutoff + diameter
    keep = ~same | contact | far_along
    order = np.lexsort((j[keep], i[keep]))
    pairs = BeadPairs(i[keep][order], j[keep][order], r[keep][order])
    return pairs, contact[keep][order]
