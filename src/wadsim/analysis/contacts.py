"""Bead contacts and fibre crossings of one frame: pure functions on numpy arrays.

Bead contacts and near pairs are found by :func:`wadsim.model.beadpairs.near_pairs`
(the model's contact exclusions); their force is the model's Hertz law
(:class:`wadsim.model.hertz.ContactLaw`), which LAMMPS applies to the same pairs.

Fibre crossings (:func:`merge_crossings`)
    One physical contact between two fibres shows up as several bead pairs, and a bead
    chain is bumpy: two nearly parallel fibres in line contact touch only where beads
    meet, at intervals that can be many d long. The rule used here: two bead contacts of
    the same pair of fibres belong to one crossing when they are joined by a chain of
    *near* bead pairs (centre distance below ``link_distance`` = d + b/√2), each one bead
    step (±1 on each fibre) from the next; i.e. when the two fibres do not part by more
    than b/√2 between them. Why d + b/√2: for straight fibres crossing at any angle, the
    bead pairs in contact lie in an ellipse of the (s_a, s_b) plane of bead positions,
    and the digital path between any two of them stays within b/2 of that ellipse in
    each coordinate, which moves the bead distance by at most b/√2 (the largest stretch
    of the map (s_a, s_b) → x_a(s_a) − x_b(s_b) is √2). So every contact of one straight
    crossing is linked, whatever the angle, and two contacts are split only where the
    fibres open a gap wider than b/√2 between them. Along one fibre, near pairs closer
    than ``link_distance`` + d along the contour are ignored: every fibre is "near"
    itself there; a self-contact needs the fibre to fold back on itself.
    A crossing's force is the vector sum of its bead-pair forces on fibre a (the lower
    fibre index; for a self-contact, the smaller contour position); its position on each
    fibre is the force-weighted mean contour position of its beads.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..model.beadpairs import BeadPairs
from ..model.calibration import FIBRE_DIAMETER


def crossing_labels(pairs: BeadPairs, fibre_id: np.ndarray) -> np.ndarray:
    """Connected components of the near pairs under one-bead steps on both fibres: the
    label of each pair (see the module docstring)."""
    m = len(pairs)
    if m == 0:
        return np.zeros(0, np.int64)
    n = len(fibre_id)
    key = pairs.i * n + pairs.j
    order = np.argsort(key)
    sorted_key = key[order]
    rows, cols = [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        ni, nj = pairs.i + di, pairs.j + dj
        ok = (ni >= 0) & (ni < n) & (nj >= 0) & (nj < n) & (ni < nj)
        ok[ok] &= (fibre_id[ni[ok]] == fibre_id[pairs.i[ok]]) & \
            (fibre_id[nj[ok]] == fibre_id[pairs.j[ok]])
        src = np.flatnonzero(ok)
        where = np.searchsorted(sorted_key, ni[src] * n + nj[src])
        where = np.minimum(where, m - 1)
        hit = sorted_key[where] == ni[src] * n + nj[src]
        rows.append(src[hit])
        cols.append(order[where[hit]])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(m, m))
    _, labels = connected_components(graph, directed=False)
    return labels.astype(np.int64)


#: Columns of the crossings table (one row per fibre crossing).
CROSSING_COLUMNS = ("fibre_a", "fibre_b", "s_a_over_d", "s_b_over_d", "x_over_d", "y_over_d",
                    "z_over_d", "fx_over_Efd2", "fy_over_Efd2", "fz_over_Efd2",
                    "force_over_Efd2", "n_pairs", "max_overlap_over_d")


def merge_crossings(pairs: BeadPairs, is_contact: np.ndarray, forces: np.ndarray,
                    labels: np.ndarray, fibre_id: np.ndarray, contour: np.ndarray,
                    positions: np.ndarray, diameter: float = FIBRE_DIAMETER) -> pd.DataFrame:
    """Fibre crossings from the bead contacts among ``pairs`` (``is_contact``), grouped by
    ``labels`` (:func:`crossing_labels`); ``forces`` (one row per contact, on bead i).

    Columns :data:`CROSSING_COLUMNS`: fibres a ≤ b, force-weighted contour positions
    ``s_a_over_d``, ``s_b_over_d`` and point ``x_over_d``... (midpoint of the bead
    centres), the vector sum of the pair forces on fibre a ``fx_over_Efd2``... and its
    magnitude ``force_over_Efd2``, the number of bead pairs and the deepest overlap
    ``max_overlap_over_d``. Rows are sorted by (fibre_a, fibre_b, s_a).
    """
    ci, cj = pairs.i[is_contact], pairs.j[is_contact]
    if len(ci) == 0:
        return pd.DataFrame({c: np.zeros(0, np.int64 if c in ("fibre_a", "fibre_b",
                                                               "n_pairs") else float)
                             for c in CROSSING_COLUMNS})
    _, group = np.unique(labels[is_contact], return_inverse=True)
    k = group.max() + 1
    mag = np.linalg.norm(forces, axis=1)
    weight = np.bincount(group, mag, k)
    count = np.bincount(group, minlength=k)
    # Force-weighted means; a crossing whose pairs all carry zero force (centre distance
    # exactly d) falls back to the plain mean.
    w = np.where(weight[group] > 0, mag, 1.0)
    wsum = np.bincount(group, w, k)
    mid = 0.5 * (positions[ci] + positions[cj])
    # Every pair of a group joins the same two fibres (crossing_labels links only those).
    fibre_a, fibre_b = np.empty(k, np.int64), np.empty(k, np.int64)
    fibre_a[group], fibre_b[group] = fibre_id[ci], fibre_id[cj]
    out = {
        "fibre_a": fibre_a,
        "fibre_b": fibre_b,
        "s_a_over_d": np.bincount(group, w * contour[ci], k) / wsum,
        "s_b_over_d": np.bincount(group, w * contour[cj], k) / wsum,
    }
    for axis, name in enumerate(("x_over_d", "y_over_d", "z_over_d")):
        out[name] = np.bincount(group, w * mid[:, axis], k) / wsum
    for axis, name in enumerate(("fx_over_Efd2", "fy_over_Efd2", "fz_over_Efd2")):
        out[name] = np.bincount(group, forces[:, axis], k)
    out["force_over_Efd2"] = np.sqrt(out["fx_over_Efd2"]**2 + out["fy_over_Efd2"]**2
                                     + out["fz_over_Efd2"]**2)
    out["n_pairs"] = count
    overlap = np.zeros(k)
    np.maximum.at(overlap, group, diameter - pairs.distance[is_contact])
    out["max_overlap_over_d"] = overlap
    table = pd.DataFrame(out)
    return table.sort_values(["fibre_a", "fibre_b", "s_a_over_d"], kind="stable",
                             ignore_index=True)


def load_bearing(crossing_force: np.ndarray, threshold: float,
                 floor: float = 0.0) -> np.ndarray:
    """Mask of crossings whose force exceeds both ``threshold`` × the frame's mean
    crossing force and the absolute ``floor`` [E_f·d²] (threshold and floor 0: every
    crossing with a non-zero force)."""
    force = np.asarray(crossing_force, dtype=float)
    if len(force) == 0:
        return np.zeros(0, bool)
    return force > max(threshold * force.mean(), floor)
