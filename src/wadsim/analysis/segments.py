"""Segments between contacts along each fibre, and their statistics: pure functions.

A crossing of fibres a and b puts one contact point on each (a self-contact puts two on
the same fibre). Along a fibre, a *segment* is the contour length between successive
contact points; the pieces from a fibre's ends to its first and last contact points are
*dangling ends*, excluded from l_c and counted separately. l_c is the mean segment length.

For reference (paper, section 1 and its ref. [2]): segment lengths of a random network are
exponentially distributed, l_c being the only parameter; for isotropic straight fibres of
diameter d whose crossings are placed at random, the contact points along a fibre are a
Poisson process of rate λ = (π/2)·ρ·d, so ρ·d·l_c = 2/π on infinitely long fibres.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

SEGMENT_COLUMNS = ("fibre", "s_start_over_d", "s_end_over_d", "length_over_d")
#: The networks segments are measured on, in the order the analysis writes them per frame:
#: between load-bearing crossings, and between all of them.
NETWORKS = ("load", "geometric")


def contact_points(crossings: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(fibre, s) of the two contact points of every crossing."""
    fibre = np.concatenate([crossings["fibre_a"].to_numpy(np.int64),
                            crossings["fibre_b"].to_numpy(np.int64)])
    s = np.concatenate([crossings["s_a_over_d"].to_numpy(float), crossings["s_b_over_d"].to_numpy(float)])
    return fibre, s


def _sorted_points(fibre: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    fibre = np.asarray(fibre, dtype=np.int64)
    s = np.asarray(s, dtype=float)
    order = np.lexsort((s, fibre))
    return fibre[order], s[order]


def interior_segments(fibre: np.ndarray, s: np.ndarray) -> pd.DataFrame:
    """The segments between successive contact points (``fibre``, ``s``) of each fibre,
    sorted by fibre and s, with columns :data:`SEGMENT_COLUMNS`: what :func:`segments`
    gives without the fibres' ends, which only the dangling ends need."""
    return _interior(*_sorted_points(fibre, s))


def _interior(fibre: np.ndarray, s: np.ndarray) -> pd.DataFrame:
    """:func:`interior_segments` of points already sorted by fibre and s."""
    inner = np.flatnonzero(fibre[1:] == fibre[:-1])
    seg = pd.DataFrame({"fibre": fibre[inner], "s_start_over_d": s[inner],
                        "s_end_over_d": s[inner + 1]})
    seg["length_over_d"] = seg["s_end_over_d"] - seg["s_start_over_d"]
    return seg


def segments(fibre: np.ndarray, s: np.ndarray, fibre_start: np.ndarray,
             fibre_end: np.ndarray) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Segments and dangling ends from contact points (``fibre``, ``s``).

    ``fibre_start``/``fibre_end`` give each fibre's contour range [d]. Returns two tables
    with columns :data:`SEGMENT_COLUMNS`: the segments, sorted by fibre and s, and the
    dangling ends (two per fibre with at least one contact point).
    """
    fibre, s = _sorted_points(fibre, s)
    seg = _interior(fibre, s)
    if len(fibre):
        first = np.concatenate([[True], fibre[1:] != fibre[:-1]])
        last = np.concatenate([fibre[1:] != fibre[:-1], [True]])
    else:
        first = last = np.zeros(0, bool)
    fs, fe = fibre[first], fibre[last]
    dangling = pd.DataFrame({
        "fibre": np.concatenate([fs, fe]),
        "s_start_over_d": np.concatenate([np.asarray(fibre_start, float)[fs], s[last]]),
        "s_end_over_d": np.concatenate([s[first], np.asarray(fibre_end, float)[fe]]),
    })
    dangling["length_over_d"] = dangling["s_end_over_d"] - dangling["s_start_over_d"]
    dangling = dangling.sort_values(["fibre", "s_start_over_d"], kind="stable",
                                    ignore_index=True)
    return seg, dangling


def mean_length(lengths: np.ndarray) -> float:
    """l_c: the mean segment length, NaN (never 0) when there is no segment."""
    lengths = np.asarray(lengths, dtype=float)
    return float(lengths.mean()) if len(lengths) else float("nan")


def count_length(total_length: float, n_crossings: int) -> float:
    """l_c from the contact count: total fibre length / number of contact points
    (2 per crossing), the mean segment length of infinitely long fibres. NaN if none."""
    return total_length / (2 * n_crossings) if n_crossings else float("nan")


def poisson_spacing(total_length: float, n_crossings: int,
                    confidence: float = 0.95) -> tuple[float, float, float]:
    """The Poisson maximum-likelihood spacing of contact points, L/(2N), with its exact
    (Garwood) interval: ``(l, lo, hi)`` in the unit of ``total_length``.

    If contact points fall along fibres as a Poisson process of rate λ, the likelihood of
    the whole wad depends on the data only through the number of points and the total
    length exposed to them, dangling ends and fibres without contacts included: so L/(2N)
    is not censored by fibre ends, as the mean interior segment is
    (:func:`poisson_interior_mean`). The interval is on the crossings, N: each puts two
    points down at once, so the points' count is twice a Poisson count, not one.
    NaN where there is no crossing (the upper end is then L / (2·χ²-bound), kept)."""
    n = int(n_crossings)
    alpha = 1.0 - confidence
    # Rate of crossings per unit length: N/L, with the exact Poisson interval on N.
    rate_lo = stats.chi2.ppf(alpha / 2, 2 * n) / 2 / total_length if n > 0 else 0.0
    rate_hi = stats.chi2.ppf(1 - alpha / 2, 2 * n + 2) / 2 / total_length
    spacing = total_length / (2 * n) if n > 0 else float("nan")
    lo = 1.0 / (2 * rate_hi)
    hi = 1.0 / (2 * rate_lo) if rate_lo > 0 else float("inf")
    return spacing, float(lo), float(hi)


#: Fewer segments than this give no exponential test (NaN): its p-value means little.
MIN_SEGMENTS_FOR_TEST = 20


def exponential_test(lengths: np.ndarray, *, n_samples: int = 199,
                     seed: int = 0) -> tuple[float, float]:
    """(coefficient of variation, p-value) of the segment lengths against an exponential
    law with the sample's mean (Kolmogorov–Smirnov, parametric bootstrap so that the
    fitted mean is accounted for, as Lilliefors does; ``scipy.stats.goodness_of_fit``).

    An exponential law has CV = 1. The p-value resolves 1/(n_samples + 1); a seeded
    generator makes it reproducible. NaNs below :data:`MIN_SEGMENTS_FOR_TEST` segments.
    """
    lengths = np.asarray(lengths, dtype=float)
    if len(lengths) < MIN_SEGMENTS_FOR_TEST or not np.all(lengths >= 0):
        return float("nan"), float("nan")
    cv = float(lengths.std(ddof=1) / lengths.mean()) if lengths.mean() > 0 else float("nan")
    if not lengths.mean() > 0:
        return cv, float("nan")
    result = stats.goodness_of_fit(stats.expon, lengths, known_params={"loc": 0.0},
                                   statistic="ks", n_mc_samples=n_samples,
                                   rng=np.random.default_rng(seed))
    return cv, float(result.pvalue)


def poisson_interior_mean(rate: float, fibre_lengths: np.ndarray) -> float:
    """Expected pooled mean of the interior gaps (dangling ends excluded) of a Poisson
    process of ``rate`` on fibres of the given lengths.

    On a fibre of length ℓ the expected number of gaps between successive points with
    length in [x, x + dx] is λ²(ℓ − x)·e^{−λx}·dx (a point at t, the next at t + x,
    none between, 0 ≤ t ≤ ℓ − x). Pooling gaps over fibres gives
    Σ∫x(ℓ−x)e^{−λx}dx / Σ∫(ℓ−x)e^{−λx}dx, which tends to 1/λ for λℓ ≫ 1 and is smaller
    for short fibres, which cannot hold long gaps.
    """
    lam = float(rate)
    ell = np.asarray(fibre_lengths, dtype=float)
    e = np.exp(-lam * ell)
    i0 = (1 - e) / lam
    i1 = (1 - e * (1 + lam * ell)) / lam**2
    i2 = (2 - e * (lam**2 * ell**2 + 2 * lam * ell + 2)) / lam**3
    return float(np.sum(ell * i1 - i2) / np.sum(ell * i0 - i1))
