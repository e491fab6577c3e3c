"""Inference with the realization as the unit, on synthetic studies whose truth is known.

Each synthetic study has G realizations of F frames at log-spaced densities. A
realization's log l_c is a power law whose slope varies from wad to wad (a between-
realization spread, as seeds give) plus AR(1) residuals along the frames (successive
states of one wad are correlated, as the committed runs' residuals are, lag-1 up to
+0.73). The tests check what a referee would: that intervals cover the truth as often
as they claim, that the pooled interval which treats frames as independent does not,
and that curvature and breakpoints are found where they are and not where they are not.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from wadsim.analysis.realizations import (breakpoint_test, clustered_fit,
                                          lag1_autocorrelation, paired_difference,
                                          realization_fits, realization_local_slopes,
                                          single_realization_difference, t_interval)
from wadsim.analysis.scaling import fit_power_law

RHO = np.geomspace(0.028, 0.197, 12)
SLOPE = -0.6
SLOPE_SPREAD = 0.03         # between-realization standard deviation of the slope
PHI = 0.7                   # lag-1 autocorrelation of a realization's residuals
SIGMA = 0.02                # their standard deviation (log units)
TRIALS = 400
#: Coverage of a 95 % interval over TRIALS studies: binomial standard error
#: sqrt(0.95·0.05/400) = 1.1 %, so [0.915, 0.985] is the truth within ±3 standard errors.
COVERAGE_BAND = (0.915, 0.985)


def _ar1(rng, n: int, phi: float, sigma: float) -> np.ndarray:
    e = np.empty(n)
    e[0] = rng.normal(0, sigma)
    for k in range(1, n):
        e[k] = phi * e[k - 1] + rng.normal(0, sigma * np.sqrt(1 - phi**2))
    return e


def _study(rng, g: int = 3, slope: float = SLOPE, curvature: float = 0.0,
           spread: float = SLOPE_SPREAD, phi: float = PHI, rho=RHO) -> pd.DataFrame:
    u = np.log(rho) - np.log(rho).mean()
    rows = []
    for r in range(g):
        m = slope + rng.normal(0, spread)
        y = np.log(5.0) + m * u + curvature * u**2 + _ar1(rng, len(rho), phi, SIGMA)
        rows.append(pd.DataFrame({"realization": r, "rho_d2": rho, "value": np.exp(y)}))
    return pd.concat(rows, ignore_index=True)


def test_lag1_autocorrelation_of_an_ar1_sequence_is_its_coefficient():
    rng = np.random.default_rng(0)
    # 20,000 values: the estimate's standard error is sqrt((1 − φ²)/n) = 0.005.
    assert lag1_autocorrelation(_ar1(rng, 20000, PHI, 1.0)) == pytest.approx(PHI, abs=0.02)
    assert lag1_autocorrelation(rng.normal(size=20000)) == pytest.approx(0.0, abs=0.03)


def test_the_realization_t_interval_covers_the_slope_as_often_as_it_says():
    """Over TRIALS studies of three realizations, the t interval over realizations covers
    the true slope about 95 % of the time; the pooled fit that treats the 36 frames as
    independent covers it far less often (its interval ignores both the wads' spread and
    the frames' correlation)."""
    rng = np.random.default_rng(1)
    covered_t = covered_naive = 0
    for _ in range(TRIALS):
        points = _study(rng)
        ci = t_interval(realization_fits(points)["slope"])
        covered_t += ci["lo"] <= SLOPE <= ci["hi"]
        naive = fit_power_law(points["rho_d2"], points["value"])
        covered_naive += naive["slope_lo"] <= SLOPE <= naive["slope_hi"]
    assert COVERAGE_BAND[0] <= covered_t / TRIALS <= COVERAGE_BAND[1]
    assert covered_naive / TRIALS < 0.8


def test_the_clustered_pooled_fit_agrees_with_the_realizations_and_covers():
    """Equal frames in every realization: the pooled slope is the mean of the realizations'
    slopes (OLS is linear in y), and its interval, clustered by realization with G − 1
    degrees of freedom, covers about as often as the t interval does (the cluster-robust
    variance is slightly conservative-to-liberal with G = 3; the band allows 90-99 %)."""
    rng = np.random.default_rng(2)
    covered = 0
    for k in range(TRIALS):
        points = _study(rng)
        pooled = clustered_fit(points)
        if k == 0:
            mean = realization_fits(points)["slope"].mean()
            assert pooled["slope"] == pytest.approx(mean, abs=1e-12)
            assert pooled["n_clusters"] == 3 and pooled["n_points"] == 36
        covered += pooled["slope_lo"] <= SLOPE <= pooled["slope_hi"]
    assert 0.90 <= covered / TRIALS <= 0.99


def test_curvature_is_found_where_it_is_and_its_test_holds_its_size():
    rng = np.random.default_rng(3)
    # A bend of c = 0.15 (the local slope changes by 2c·Δu = 0.58 over the range): found,
    # and its interval covers the truth.
    bent = [clustered_fit(_study(rng, curvature=0.15, phi=0.0)) for _ in range(50)]
    assert np.mean([b["curvature_p"] < 0.05 for b in bent]) > 0.9
    assert np.mean([b["curvature_lo"] <= 0.15 <= b["curvature_hi"] for b in bent]) > 0.85
    # No bend: the test rejects about 5 % of the time (binomial, 200 trials: ±3 standard
    # errors of 1.5 % around 5 %), even with correlated frames, since the realizations
    # are the unit.
    straight = [clustered_fit(_study(rng, curvature=0.0))["curvature_p"] for _ in range(200)]
    assert np.mean(np.array(straight) < 0.05) <= 0.10


def test_a_breakpoint_is_supported_where_the_slope_breaks_and_not_where_it_bends():
    rng = np.random.default_rng(4)
    rho = np.geomspace(0.028, 0.197, 16)
    x, xb = np.log(rho), np.log(0.06)
    rows = []
    for r in range(3):
        # Slope −1 up to ρ·d² = 0.06, then −1/2 (the paper's relaxed claim), 1 % noise.
        y = np.where(x < xb, -1.0 * (x - xb), -0.5 * (x - xb)) + rng.normal(0, 0.01, len(x))
        rows.append(pd.DataFrame({"realization": r, "rho_d2": rho, "value": np.exp(y)}))
    broken = breakpoint_test(pd.concat(rows))
    assert broken["supported"] and broken["davies_p"] < 1e-6
    # Located within 10 % of the true break; slopes within the noise (a few per cent).
    assert broken["breakpoint_rho_d2"] == pytest.approx(0.06, rel=0.1)
    assert broken["slope_before"] == pytest.approx(-1.0, abs=0.05)
    assert broken["slope_after"] == pytest.approx(-0.5, abs=0.03)
    # A smooth bend of the same overall change: Davies rejects one line, but the bend
    # beats the broken line, so no breakpoint is claimed.
    u = x - x.mean()
    c = 0.5 / (2 * np.ptp(u))           # slope from about −1 to −1/2 across the range
    smooth = pd.concat([pd.DataFrame({"realization": r, "rho_d2": rho, "value": np.exp(
        -0.75 * u + c * u**2 + rng.normal(0, 0.005, len(u)))}) for r in range(3)])
    bend = breakpoint_test(smooth)
    assert bend["davies_p"] < 0.05 and not bend["supported"]
    assert bend["bic_quadratic"] < bend["bic_broken"]
    # One straight line: nothing to find.
    line = breakpoint_test(_study(rng, spread=0.0, phi=0.0))
    assert not line["supported"]


def test_a_breakpoint_needs_frames_on_both_sides():
    """A change of slope between the first two frames is a line through two points, not
    a regime: not supported, however small Davies' p."""
    rho = np.geomspace(0.028, 0.197, 12)
    x = np.log(rho)
    y = np.where(x < np.log(rho[1]) + 1e-9, -3.0 * (x - x[1]), -0.6 * (x - x[1]))
    points = pd.concat([pd.DataFrame({"realization": r, "rho_d2": rho,
                                      "value": np.exp(y + 1e-3 * r)}) for r in range(3)])
    assert not breakpoint_test(points)["supported"]


def test_pairing_removes_what_the_wads_share():
    """Two cases on the same three wads: each wad's slope carries its own offset (spread
    0.05) and the cases differ by a true 0.04 plus 0.005 of noise. The paired interval
    covers 0.04 and is far narrower than an unpaired one would be."""
    rng = np.random.default_rng(5)
    wad = rng.normal(0, 0.05, 3)
    a = pd.Series(-0.65 + wad, index=[1, 2, 3])
    b = pd.Series(-0.65 + 0.04 + wad + rng.normal(0, 0.005, 3), index=[1, 2, 3])
    d = paired_difference(a, b)
    assert d["n_pairs"] == 3 and d["lo"] <= 0.04 <= d["hi"]
    assert d["hi"] - d["lo"] < 0.1 and d["p"] < 0.05
    # Only the seeds both have are paired.
    assert paired_difference(a, b.drop(3))["n_pairs"] == 2


def test_one_realization_against_three_covers_the_difference_as_often_as_it_claims():
    """A case with one realization on its own wad against another's three on theirs,
    every wad's slope drawn with the same spread: the single-case t interval covers the
    true difference (0.03) in 95 % of trials, and so would not with the normal quantile
    (1.96 in place of t on 2 degrees of freedom, 4.30: it covers ~81 %). 4000 trials: a
    binomial standard error of 0.0034, so ±0.015 is 4.4 of them."""
    rng = np.random.default_rng(11)
    trials, covered, normal_covered = 4000, 0, 0
    for _ in range(trials):
        sample = SLOPE + rng.normal(0, SLOPE_SPREAD, 3)
        value = SLOPE + 0.03 + rng.normal(0, SLOPE_SPREAD)
        d = single_realization_difference(sample, value)
        covered += d["lo"] <= 0.03 <= d["hi"]
        se = np.std(sample, ddof=1) * np.sqrt(1 + 1 / 3)
        normal_covered += abs(d["difference"] - 0.03) <= 1.96 * se
    assert covered / trials == pytest.approx(0.95, abs=0.015)
    assert normal_covered / trials < 0.85
    # The interval's centre is the value minus the sample mean, and p is two-sided.
    d = single_realization_difference([-0.65, -0.68, -0.69], -0.70)
    assert d["difference"] == pytest.approx(-0.70 + 2.02 / 3)
    assert (d["lo"] + d["hi"]) / 2 == pytest.approx(d["difference"])
    assert 0 < d["p"] < 1 and d["n"] == 3
    # Fewer than two, or no spread: no interval to claim.
    assert np.isnan(single_realization_difference([-0.65], -0.7)["lo"])
    assert np.isnan(single_realization_difference([-0.65] * 3, -0.7)["lo"])


def test_exact_power_laws_have_exact_local_slopes_with_zero_spread():
    points = pd.concat([pd.DataFrame({"realization": r, "rho_d2": RHO,
                                      "value": (1 + r) * RHO ** SLOPE}) for r in range(3)])
    local = realization_local_slopes(points, window=3)
    assert len(local) == len(RHO) - 2
    assert np.allclose(local["slope"], SLOPE) and np.allclose(local["slope_sd"], 0, atol=1e-12)
    assert (local["n_realizations"] == 3).all()


def test_t_interval_of_one_value_has_no_width_to_claim():
    one = t_interval([-0.7])
    assert one["mean"] == -0.7 and np.isnan(one["lo"]) and one["n"] == 1
    # Student t with 2 degrees of freedom: half-width t(0.975, 2)·sd/√3 = 4.303·1/√3.
    three = t_interval([-1.0, 0.0, 1.0])
    assert three["hi"] == pytest.approx(4.302653 / np.sqrt(3), rel=1e-5)
