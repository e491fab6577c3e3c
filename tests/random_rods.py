"""Random straight rods in a periodic box, and their crossings counted exactly: an
independent computation of the random-contact law that wadsim's formulas state.

Two rods of contour length ℓ whose centre lines come closer than d touch. For rods with
centres placed uniformly, the expected number of touching partners of one rod is the
number density of the others times the excluded volume of two spherocylinders
(Onsager 1949), V_ex = 2·ℓ²·d·|sin γ| + 2π·d²·ℓ + (4π/3)·d³, γ the angle between them.
The first term is the law for long fibres; the other two are the rods' ends, subtracted
here so that a test compares the long-fibre law with the count.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def end_contacts(number_density: float, length: float, diameter: float = 1.0) -> float:
    """Expected partners of one rod that the long-fibre law leaves out: the ends' part of
    the excluded volume, (2π·d²·ℓ + (4π/3)·d³), times the others' number density."""
    return number_density * (2 * np.pi * diameter**2 * length
                             + 4 * np.pi / 3 * diameter**3)


def random_directions(n: int, rng: np.random.Generator, squeeze: float = 1.0) -> np.ndarray:
    """Isotropic unit vectors, their z scaled by ``squeeze`` and normalised again (the
    affine flattening of an isotropic wad)."""
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:, 2] *= squeeze
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _segment_distance(offset, u, v, half):
    """Closest distance between segments s·u and offset + t·v, s, t in [−half, half]:
    the convex quadratic's stationary point where it lies inside, else the least of its
    four edges' minima (each a clamped 1-D minimum)."""
    b = np.einsum("ij,ij->i", u, v)
    cu = np.einsum("ij,ij->i", u, offset)
    cv = np.einsum("ij,ij->i", v, offset)

    def dist(s, t):
        return np.linalg.norm(offset + t[:, None] * v - s[:, None] * u, axis=1)

    with np.errstate(divide="ignore", invalid="ignore"):
        s = (cu - b * cv) / (1 - b**2)
    t = s * b - cv
    inside = np.isfinite(s) & (np.abs(s) <= half) & (np.abs(t) <= half)
    best = np.where(inside, dist(np.nan_to_num(s), np.nan_to_num(t)), np.inf)
    for edge in (-half, half):
        fixed = np.full_like(b, edge)
        best = np.minimum(best, dist(fixed, np.clip(edge * b - cv, -half, half)))
        best = np.minimum(best, dist(np.clip(cu + edge * b, -half, half), fixed))
    return best


def count_crossings(n_rods: int, length: float, box: float, rng: np.random.Generator, *,
                    squeeze: float = 1.0, diameter: float = 1.0) -> tuple[int, float]:
    """Touching pairs among ``n_rods`` random rods in a periodic cube of side ``box``
    (at least 2·(ℓ + d), so that a pair meets through one image at most), and the rods'
    mean ⟨t_z²⟩."""
    if box < 2 * (length + diameter):
        raise ValueError("box must be at least 2 (length + diameter)")
    centres = rng.uniform(0.0, box, size=(n_rods, 3))
    u = random_directions(n_rods, rng, squeeze)
    pairs = cKDTree(centres, boxsize=box).query_pairs(length + diameter, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    offset = centres[j] - centres[i]
    offset -= box * np.round(offset / box)
    touching = _segment_distance(offset, u[i], u[j], length / 2) < diameter
    return int(touching.sum()), float(np.mean(u[:, 2] ** 2))
