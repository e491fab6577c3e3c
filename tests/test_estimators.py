"""The two estimators of l_c on synthetic contact points whose spacing is known.

Contact points fall on fibres as crossings do: each crossing puts one point on each of
two fibres, anywhere along the wad's contour (a fibre is hit in proportion to its length),
so the points are a Poisson process of rate 1/l along every fibre, l the true spacing.
Fibre lengths are drawn from an exponential law of mean ℓ̄ (wall-to-wall walks are
broadly spread, many short). The paper's estimator, the mean interior segment with the
dangling ends dropped, cannot see a gap longer than its fibre: its expectation is
:func:`poisson_interior_mean` (theory), below l by more as ℓ̄/l falls. The Poisson
maximum-likelihood spacing L/(2N) counts the whole length as exposure and recovers l.
"""

from __future__ import annotations

import numpy as np
import pytest

from wadsim.analysis.segments import (mean_length, poisson_interior_mean, poisson_spacing,
                                      segments)

SPACING = 15.5                  # l_c(ρ0) of the committed L_p = 25 d study [d]
TOTAL_LENGTH = 200_000.0        # [d]: ~13,000 crossings, ~2 % statistical error


def _synthetic(rng, mean_fibre_length: float):
    lengths = rng.exponential(mean_fibre_length, size=int(TOTAL_LENGTH / mean_fibre_length))
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    total = float(lengths.sum())
    n_crossings = rng.poisson(total / (2 * SPACING))
    # Two points per crossing, each uniform along the wad's whole contour.
    where = rng.uniform(0, total, size=2 * n_crossings)
    fibre = np.searchsorted(starts, where, side="right") - 1
    s = where - starts[fibre]
    seg, dangling = segments(fibre, s, np.zeros(len(lengths)), lengths)
    return lengths, total, n_crossings, seg, dangling


@pytest.mark.parametrize("ratio", [1.0, 2.0, 4.0, 16.0])
def test_the_paper_estimator_is_censored_as_theory_says_and_poisson_ml_is_not(ratio):
    rng = np.random.default_rng(int(ratio * 10))
    lengths, total, n, seg, _ = _synthetic(rng, ratio * SPACING)
    paper = mean_length(seg["length_over_d"])
    expected = poisson_interior_mean(1 / SPACING, lengths)
    # The paper's mean of ~N interior gaps (each exponential-like, CV ≈ 1): its relative
    # standard error is ~1/√N; 4 of them (≤ 4 % here) is the tolerance.
    tol = 4 / np.sqrt(len(seg))
    assert paper == pytest.approx(expected, rel=tol)
    spacing, lo, hi = poisson_spacing(total, n)
    assert lo <= SPACING <= hi
    assert spacing == pytest.approx(SPACING, rel=0.05)
    # The censoring bias: theory's expectation below l, the more so the shorter the fibres.
    assert expected < SPACING
    if ratio <= 2.0:
        assert paper < 0.8 * SPACING < lo


def test_the_bias_grows_as_fibres_shorten():
    lengths = np.random.default_rng(0).exponential(1.0, 5000)
    biases = [poisson_interior_mean(1 / SPACING, lengths * r * SPACING) / SPACING
              for r in (1, 2, 4, 8, 32)]
    assert np.all(np.diff(biases) > 0) and biases[-1] > 0.95 and biases[0] < 0.6


def test_poisson_spacing_interval_covers_as_often_as_it_says():
    """The exact (Garwood) interval on the crossing count is conservative: it covers the
    true spacing at least 95 % of the time (400 trials: the binomial standard error is
    1.1 %, so ≥ 0.93 allows 2 of them below)."""
    rng = np.random.default_rng(7)
    length = 3000.0                       # ~100 crossings a trial: a small wad's frame
    covered = 0
    for _ in range(400):
        n = rng.poisson(length / (2 * SPACING))
        _, lo, hi = poisson_spacing(length, n)
        covered += lo <= SPACING <= hi
    assert covered / 400 >= 0.93
    # No crossing: no spacing, and an interval open above.
    spacing, lo, hi = poisson_spacing(length, 0)
    assert np.isnan(spacing) and hi == np.inf and lo > 0
