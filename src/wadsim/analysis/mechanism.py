"""The paper's mechanism, measured frame by frame: nonaffinity, orientation, contact kinetics.

Pure numpy/pandas functions (paper, section 3.1: contacts form at a rate set by d while the
deformation is nearly affine, at a rate set by l_c once the load-sharing structure makes it
nonaffine; Toll's n = 5 regime needs preferential alignment).

Nonaffinity (:func:`nonaffinity`)
    Between two frames the punches impose uniaxial compression: z scaled about the bottom
    punch (z = 0) by the gap ratio h₁/h₀, x and y held by the lateral walls. With u the
    measured bead displacement and u_aff = (0, 0, z₀·(h₁/h₀ − 1)) the affine one, the
    normalised nonaffine measure is ⟨|u − u_aff|²⟩ / ⟨|u_aff|²⟩: 0 for an affine step, 1
    when the nonaffine part is as large as the imposed one.
Orientation (:func:`orientation_tensor`)
    The length-weighted mean ⟨t⊗t⟩ of unit bond tangents (every bond of a chain has the
    same length b, so each bond counts once): trace 1, 1/3·I for isotropic fibres; its zz
    component (alignment with the compression axis) and its largest eigenvalue (Toll's
    alignment, whatever its direction).
Contact kinetics (:func:`match_crossings`)
    Load-bearing crossings of consecutive frames are the same contact when they join the
    same two fibres at contour positions within ``tolerance`` on each; the rest were formed
    or lost. The references for the formation rate per unit density increase
    (:func:`reference_rates`): random contacts (Philipse, the paper's ref. [6]: ρ·d·l_c =
    2/π, i.e. N = (π/4)·d·L·ρ crossings for fibre length L, dN/dρ = (π/4)·d·L) and the
    paper's l_c-controlled regime (ρ·l_c² = const, N = L/(2 l_c) ∝ ρ^{1/2}, dN/dρ = N/(2ρ)).
Contact baselines (:func:`random_contact_spacing`, :func:`affine_crossings`)
    What a measured crossing count departs from: random contacts of long straight fibres
    of the measured orientation, and the wad as generated (crimped, no overlaps) squashed
    affinely to the frame's density, with no rearrangement at all.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..fibres.wad import Wad
from ..model.beadpairs import near_pairs
from .contacts import crossing_labels


def affine_displacement(z_before: np.ndarray, gap_before: float, gap_after: float) \
        -> np.ndarray:
    """(N, 3) displacement of uniaxial compression between punches at z = 0 and the gap."""
    z = np.asarray(z_before, dtype=float)
    out = np.zeros((len(z), 3))
    out[:, 2] = z * (gap_after / gap_before - 1.0)
    return out


def nonaffine_displacements(before: np.ndarray, after: np.ndarray, gap_before: float,
                            gap_after: float) -> np.ndarray:
    """Per bead, |u − u_aff|² / ⟨|u_aff|²⟩ between two frames' positions (N, 3) [d]: the
    distribution whose mean is :func:`nonaffinity`; NaN throughout where the punches did
    not move."""
    before, after = np.asarray(before, dtype=float), np.asarray(after, dtype=float)
    if len(before) == 0 or gap_after == gap_before:
        return np.full(len(before), np.nan)
    aff = affine_displacement(before[:, 2], gap_before, gap_after)
    imposed = float(np.mean(np.sum(aff**2, axis=1)))
    if imposed == 0.0:
        return np.full(len(before), np.nan)
    return np.sum((after - before - aff) ** 2, axis=1) / imposed


def nonaffinity(before: np.ndarray, after: np.ndarray, gap_before: float, gap_after: float,
                mask: np.ndarray | None = None) -> float:
    """⟨|u − u_aff|²⟩ / ⟨|u_aff|²⟩ over the beads of ``mask`` (all by default) between two
    frames' positions (N, 3) [d]; NaN where the punches did not move or no bead is given."""
    before, after = np.asarray(before, dtype=float), np.asarray(after, dtype=float)
    if mask is not None:
        before, after = before[mask], after[mask]
    if len(before) == 0:
        return float("nan")
    return float(np.mean(nonaffine_displacements(before, after, gap_before, gap_after)))


def material_points(positions: np.ndarray, first_bead: np.ndarray, bead_spacing: float,
                    fibre: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Positions (M, 3) of the points at contour positions ``s`` [d] of fibres ``fibre``,
    interpolated along each bead chain (``first_bead``: index of each fibre's first bead,
    plus the bead count at the end); the same material points in any frame."""
    positions = np.asarray(positions, dtype=float)
    fibre = np.asarray(fibre, dtype=np.int64)
    start, stop = first_bead[fibre], first_bead[fibre + 1] - 1
    at = np.clip(start + np.asarray(s, dtype=float) / bead_spacing, start, stop)
    lo = np.minimum(np.floor(at).astype(np.int64), np.maximum(stop - 1, start))
    w = (at - lo)[:, None]
    hi = np.minimum(lo + 1, stop)
    return (1 - w) * positions[lo] + w * positions[hi]


def bond_tangents(positions: np.ndarray, fibre_id: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents (M, 3) of every bond within a fibre and the index of its first bead."""
    positions = np.asarray(positions, dtype=float)
    first = np.flatnonzero(np.diff(fibre_id) == 0)
    bonds = positions[first + 1] - positions[first]
    return bonds / np.linalg.norm(bonds, axis=1, keepdims=True), first


def orientation_tensor(tangents: np.ndarray) -> np.ndarray:
    """⟨t⊗t⟩ (3, 3) of unit tangents (equal weights: bonds of one length); NaNs if none."""
    t = np.asarray(tangents, dtype=float)
    if len(t) == 0:
        return np.full((3, 3), np.nan)
    return t.T @ t / len(t)


def orientation_summary(tensor: np.ndarray) -> tuple[float, float]:
    """(zz component, largest eigenvalue) of an orientation tensor."""
    if not np.all(np.isfinite(tensor)):
        return float("nan"), float("nan")
    return float(tensor[2, 2]), float(np.linalg.eigvalsh(tensor)[-1])


def bonds_in_segments(first_bead: np.ndarray, fibre_id: np.ndarray, contour: np.ndarray,
                      seg: pd.DataFrame) -> np.ndarray:
    """Mask of the bonds (given by their first bead) whose midpoint lies in one of the
    segments ``seg`` (columns ``fibre``, ``s_start_over_d``, ``s_end_over_d``)."""
    mask = np.zeros(len(first_bead), bool)
    if len(seg) == 0 or len(first_bead) == 0:
        return mask
    fib = fibre_id[first_bead]
    mid = 0.5 * (contour[first_bead] + contour[first_bead + 1])
    for f, group in seg.groupby("fibre"):
        on = np.flatnonzero(fib == f)
        starts = group["s_start_over_d"].to_numpy()
        ends = group["s_end_over_d"].to_numpy()
        order = np.argsort(starts)
        starts, ends = starts[order], ends[order]
        k = np.searchsorted(starts, mid[on], side="right") - 1
        inside = (k >= 0) & (mid[on] <= ends[np.maximum(k, 0)])
        mask[on[inside]] = True
    return mask


def match_crossings(before: pd.DataFrame, after: pd.DataFrame,
                    tolerance: float) -> tuple[int, int, int]:
    """(kept, formed, lost) between two frames' crossings (columns ``fibre_a``,
    ``fibre_b``, ``s_a_over_d``, ``s_b_over_d``): one-to-one matches of the same fibre
    pair whose contour positions differ by at most ``tolerance`` [d] on each fibre,
    nearest first."""
    kept = 0
    groups_after = {key: g for key, g in after.groupby(["fibre_a", "fibre_b"])}
    for key, old in before.groupby(["fibre_a", "fibre_b"]):
        new = groups_after.get(key)
        if new is None:
            continue
        da = np.abs(old["s_a_over_d"].to_numpy()[:, None] - new["s_a_over_d"].to_numpy())
        db = np.abs(old["s_b_over_d"].to_numpy()[:, None] - new["s_b_over_d"].to_numpy())
        cost = np.where((da <= tolerance) & (db <= tolerance), da + db, np.inf)
        while np.isfinite(cost).any():
            i, j = np.unravel_index(np.argmin(cost), cost.shape)
            kept += 1
            cost[i, :] = np.inf
            cost[:, j] = np.inf
    return kept, len(after) - kept, len(before) - kept


def reference_rates(total_length: float, n_crossings: float, rho_d2: float,
                    diameter: float = 1.0) -> tuple[float, float]:
    """dN/dρ [d²] of random contacts, (π/4)·d·L, and of the paper's l_c-controlled regime,
    N/(2ρ), at ``n_crossings`` load-bearing crossings and density ``rho_d2``."""
    random_contacts = np.pi / 4 * diameter * total_length
    lc_regime = n_crossings / (2 * rho_d2) if rho_d2 > 0 else float("nan")
    return float(random_contacts), float(lc_regime)


def _flattened_cosines(u: np.ndarray, squeeze: float) -> np.ndarray:
    """cos θ of isotropic unit vectors with cos θ₀ = ``u`` after z is scaled by ``squeeze``
    and they are normalised again (the affine flattening of an isotropic wad)."""
    return squeeze * u / np.sqrt(1.0 - u**2 + (squeeze * u) ** 2)


def random_contact_spacing(orientation_zz: float, nodes: int = 64) -> float:
    """ρ·d·l of random contacts between long straight fibres whose orientations are an
    isotropic set flattened affinely along z to ⟨t_z²⟩ = ``orientation_zz``: the
    excluded-volume count (Onsager; Philipse, the paper's ref. [6]) gives each unit length
    of fibre 2·ρ·d·⟨|sin γ|⟩ crossings, γ the angle between two fibres, so the spacing is
    l = 1/(2·ρ·d·⟨|sin γ|⟩): 2/π for isotropic fibres (⟨t_z²⟩ = 1/3), π/4 for fibres
    lying in planes (0). It neglects the fibres' ends and thickness (segments much longer
    than d) and any correlation between fibres: the baseline a measured contact spacing
    departs from. ``nodes``: Gauss–Legendre nodes per polar integral (64: within 1e-5)."""
    if not 0.0 <= orientation_zz <= 1.0 / 3.0 + 1e-12:
        raise ValueError(f"orientation_zz must be in [0, 1/3] (flattened, not elongated "
                         f"along z), got {orientation_zz!r}")
    from scipy.optimize import brentq

    u, w = np.polynomial.legendre.leggauss(nodes)
    w = w / 2.0                                   # mean over cos θ₀ uniform on [−1, 1]

    def zz(squeeze):
        return float(np.sum(w * _flattened_cosines(u, squeeze) ** 2))

    if orientation_zz >= 1.0 / 3.0 - 1e-12:
        squeeze = 1.0
    elif orientation_zz <= 1e-12:
        squeeze = 0.0
    else:
        squeeze = brentq(lambda s: zz(s) - orientation_zz, 0.0, 1.0, xtol=1e-12)
    c = _flattened_cosines(u, squeeze)
    s = np.sqrt(1.0 - c**2)
    # The azimuth difference φ is uniform on [0, π): midpoints integrate its cosine well.
    phi = (np.arange(4 * nodes) + 0.5) * np.pi / (4 * nodes)
    dot = (s[:, None, None] * s[None, :, None] * np.cos(phi)
           + (c[:, None] * c[None, :])[..., None])
    sin_gamma = np.sqrt(np.clip(1.0 - dot**2, 0.0, None)).mean(axis=2)
    return float(1.0 / (2.0 * np.sum(w[:, None] * w[None, :] * sin_gamma)))


def affine_crossings(wad: Wad, rho_d2: float) -> tuple[int, int]:
    """Crossings, and distinct pairs of fibres among them, of ``wad`` squashed affinely
    along z (about its floor, z = 0) to the density ``rho_d2``: beads in contact (centres
    closer than d) merged into crossings as the analysis merges them
    (:func:`wadsim.analysis.contacts.crossing_labels`), self-contacts included. The
    baseline of a compaction that moves nothing sideways: a run's crossings over these
    are what its compaction added by rearranging the fibres."""
    if not rho_d2 >= wad.density:
        raise ValueError(f"rho_d2 must be at least the wad's density {wad.density:.4g} "
                         f"(a squash, not a stretch), got {rho_d2!r}")
    positions = np.array(wad.positions)
    positions[:, 2] *= wad.density / rho_d2
    pairs, contact = near_pairs(positions, wad.fibre_id, wad.contour, wad.bead_spacing)
    labels = crossing_labels(pairs, wad.fibre_id)[contact]
    crossings = pd.DataFrame({"label": labels, "a": wad.fibre_id[pairs.i[contact]],
                              "b": wad.fibre_id[pairs.j[contact]]}).drop_duplicates("label")
    return len(crossings), len(crossings[["a", "b"]].drop_duplicates())
