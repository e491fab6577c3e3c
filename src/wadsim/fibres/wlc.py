"""Worm-like chain statistics: the per-step bending distribution, theory, and measurements.

Pure numpy/scipy; no LAMMPS. Lengths are in units of the fibre diameter d.

A discrete worm-like chain of step ``l_s`` whose successive unit tangents make angles θ
drawn independently, with azimuths uniform about the previous tangent, has tangent
correlation ⟨t_i · t_{i+k}⟩ = ⟨cos θ⟩^k (each step multiplies the component along the
original tangent by cos θ on average; the perpendicular part averages to zero over the
azimuth). Requiring ⟨cos θ(s)⟩ = exp(−s/L_p) at s = k·l_s therefore fixes one number,

    ⟨cos θ⟩ = exp(−l_s / L_p),

and any rotationally symmetric distribution with that mean gives the exact exponential.
wadsim draws θ from the von Mises–Fisher distribution p(cos θ) ∝ exp(κ cos θ) (the
Boltzmann distribution of a discrete chain with bending energy κ(1 − cos θ), the model of
Schellman 1974 cited by the paper), whose mean is the Langevin function
L(κ) = coth κ − 1/κ. κ solves L(κ) = exp(−l_s/L_p), and cos θ is sampled exactly by
inverting its CDF: cos θ = 1 + ln(u + (1 − u) e^{−2κ}) / κ with u uniform on (0, 1].
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.optimize import brentq

from ..errors import InputError


def langevin(kappa: float) -> float:
    """L(κ) = coth κ − 1/κ, the mean cosine of the von Mises–Fisher distribution."""
    if kappa < 1e-4:
        return kappa / 3.0 - kappa**3 / 45.0
    return 1.0 / math.tanh(kappa) - 1.0 / kappa


def concentration_for_step(step_length: float, persistence_length: float) -> float:
    """κ such that ⟨cos θ⟩ = exp(−step_length / persistence_length) per step."""
    if step_length <= 0 or persistence_length <= 0:
        raise InputError("step_length and persistence_length must be > 0, got "
                         f"{step_length} and {persistence_length}")
    target = math.exp(-step_length / persistence_length)
    if target > 1 - 1e-9:
        # L(κ) → 1 − 1/κ for large κ; brentq would need an enormous bracket.
        return 1.0 / (1.0 - target)
    upper = max(10.0, 2.0 / (1.0 - target))
    return brentq(lambda k: langevin(k) - target, 1e-12, upper, xtol=1e-14, rtol=1e-14)


def sample_cos_theta(kappa: float, u: np.ndarray | float) -> np.ndarray | float:
    """cos θ from the von Mises–Fisher distribution, by inverting its CDF at ``u`` ∈ (0, 1].

    The generator calls it once per step with a float (math, no array overhead); arrays
    are sampled element-wise by the same formula."""
    scalar = isinstance(u, float)
    log = math.log if scalar else np.log
    c = 1.0 + log(u + (1.0 - u) * math.exp(-2.0 * kappa)) / kappa
    return min(1.0, max(-1.0, c)) if scalar else np.clip(c, -1.0, 1.0)


class UniformStream:
    """Uniform variates on (0, 1], served one at a time from blocks; reproducible by seed."""

    def __init__(self, seed: int):
        self._rng = np.random.default_rng(seed)
        self._buf: list[float] = []
        self._i = 0

    def __call__(self) -> float:
        if self._i == len(self._buf):
            self._buf = (1.0 - self._rng.random(8192)).tolist()
            self._i = 0
        self._i += 1
        return self._buf[self._i - 1]


def _perpendicular_basis(tx: float, ty: float, tz: float):
    """Two unit vectors u, v with (t, u, v) orthonormal."""
    if abs(tx) < 0.9:
        ux, uy, uz = 0.0, -tz, ty        # t × x̂
    else:
        ux, uy, uz = tz, 0.0, -tx        # t × ŷ
    n = math.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux / n, uy / n, uz / n
    return (ux, uy, uz), (ty * uz - tz * uy, tz * ux - tx * uz, tx * uy - ty * ux)


class Bender:
    """Draws the next unit tangent of a discrete worm-like chain from the current one.

    The polar angle follows the von Mises–Fisher law with κ from
    :func:`concentration_for_step`, the azimuth is uniform. ``tail`` > 0 leaves out the
    bends whose probability per step is below it (the generator leaves out 1e-3 over the
    whole wad: bends the chain's own law all but never makes, which would be hairpins
    where a confined walk selects them). Scalar Python arithmetic: one call per step is
    cheaper this way than through numpy.
    """

    def __init__(self, step_length: float, persistence_length: float,
                 uniforms: UniformStream, tail: float = 0.0):
        self.kappa = concentration_for_step(step_length, persistence_length)
        self.tail = float(tail)
        self._u = uniforms

    @property
    def max_bend(self) -> float:
        """The largest bend [rad] drawn: π, or the angle whose tail holds ``tail``."""
        return math.acos(sample_cos_theta(self.kappa, self.tail)) if self.tail else math.pi

    def __call__(self, t: tuple[float, float, float]) -> tuple[float, float, float]:
        # With ``tail`` the law is truncated where its tail probability is ``tail``: u on
        # (tail, 1] instead of (0, 1] is the inverse CDF of the truncated law, exactly.
        c = sample_cos_theta(self.kappa, self.tail + (1.0 - self.tail) * self._u())
        sn = math.sqrt(max(0.0, 1.0 - c * c))
        phi = 2.0 * math.pi * self._u()
        (ux, uy, uz), (vx, vy, vz) = _perpendicular_basis(*t)
        cp, sp = math.cos(phi), math.sin(phi)
        nx = c * t[0] + sn * (cp * ux + sp * vx)
        ny = c * t[1] + sn * (cp * uy + sp * vy)
        nz = c * t[2] + sn * (cp * uz + sp * vz)
        n = math.sqrt(nx * nx + ny * ny + nz * nz)
        return nx / n, ny / n, nz / n


def free_chains(n_chains: int, n_steps: int, step_length: float, persistence_length: float,
                seed: int = 0) -> np.ndarray:
    """Vertices (n_chains, n_steps + 1, 3) of unconfined chains grown with :class:`Bender`,
    the same bending the wad generator uses, starting at the origin along x."""
    bend = Bender(step_length, persistence_length, UniformStream(seed))
    out = np.zeros((n_chains, n_steps + 1, 3))
    for i in range(n_chains):
        x = y = z = 0.0
        t = (1.0, 0.0, 0.0)
        row = out[i]
        for k in range(1, n_steps + 1):
            t = bend(t)
            x, y, z = x + step_length * t[0], y + step_length * t[1], z + step_length * t[2]
            row[k] = (x, y, z)
    return out


def mean_square_end_to_end(contour_length: np.ndarray | float,
                           persistence_length: float) -> np.ndarray | float:
    """⟨R²⟩ = 2 L_p ℓ [1 − (L_p/ℓ)(1 − e^{−ℓ/L_p})] of a continuous worm-like chain."""
    ell = np.asarray(contour_length, dtype=float)
    lp = persistence_length
    return 2.0 * lp * ell * (1.0 - (lp / ell) * (1.0 - np.exp(-ell / lp)))


def _unit_tangents(positions: np.ndarray) -> np.ndarray:
    bonds = np.diff(positions, axis=0)
    return bonds / np.linalg.norm(bonds, axis=1, keepdims=True)


def tangent_correlation(chains: Sequence[np.ndarray], max_lag: int) -> np.ndarray:
    """⟨t(s)·t(s + k·b)⟩ for k = 0..max_lag, averaged over every bond pair of every chain.

    ``chains`` are (n_i, 3) bead positions of chains with uniform bond length b.
    """
    sums = np.zeros(max_lag + 1)
    counts = np.zeros(max_lag + 1)
    for chain in chains:
        t = _unit_tangents(np.asarray(chain, dtype=float))
        for k in range(min(max_lag, len(t) - 1) + 1):
            dots = np.einsum("ij,ij->i", t[: len(t) - k], t[k:])
            sums[k] += dots.sum()
            counts[k] += len(dots)
    with np.errstate(invalid="ignore"):
        return sums / counts


def fit_persistence_length(correlation: np.ndarray, spacing: float,
                           max_lag: int | None = None) -> float:
    """L_p from a least-squares fit of ln C(k·b) = −k·b / L_p through the origin; inf for
    chains whose tangents do not decorrelate (straight fibres)."""
    c = np.asarray(correlation)[: None if max_lag is None else max_lag + 1]
    lags = np.arange(len(c)) * spacing
    ok = np.isfinite(c) & (c > 0)
    s, y = lags[ok], np.log(c[ok])
    slope = float(np.dot(s, y) / np.dot(s, s))
    return -1.0 / slope if slope < 0 else math.inf


def windowed_mean_square_distance(chains: Sequence[np.ndarray],
                                  lags: Sequence[int]) -> np.ndarray:
    """⟨|r_{i+k} − r_i|²⟩ over all windows of k bonds in all chains, for each k in ``lags``."""
    out = np.empty(len(lags))
    for j, k in enumerate(lags):
        total, count = 0.0, 0
        for chain in chains:
            chain = np.asarray(chain, dtype=float)
            if len(chain) > k:
                d = chain[k:] - chain[:-k]
                total += float(np.einsum("ij,ij->", d, d))
                count += len(d)
        out[j] = total / count if count else np.nan
    return out
