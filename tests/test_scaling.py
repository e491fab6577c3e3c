"""Scaling fits on synthetic curves whose exponents are known."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from wadsim.errors import InputError
from wadsim.analysis.scaling import (combine_realizations, detect_regimes, fit_power_law, fit_stress,
                            local_slopes)

RHO0 = 2.93e-3
RHO = RHO0 * np.geomspace(1.0, 10.0, 21)


def test_power_law_slope_and_interval_contain_the_truth():
    rng = np.random.default_rng(1)
    # l_c = 3 ρ^{-1/2} with 2 % scatter: the 95 % interval must contain −1/2 and be narrow.
    err = 0.02
    y = 3 * RHO**-0.5 * (1 + err * rng.normal(size=len(RHO)))
    fit = fit_power_law(RHO, y, err * y)
    assert fit["slope_lo"] < -0.5 < fit["slope_hi"]
    assert fit["slope_hi"] - fit["slope_lo"] < 0.05
    assert fit["prefactor"] == pytest.approx(3, rel=0.1)
    assert fit["n_points"] == len(RHO)


def test_exact_power_law_has_exact_local_slopes():
    s = local_slopes(RHO, RHO**-1.0)
    np.testing.assert_allclose(s["slope"], -1.0, atol=1e-12)
    assert len(s) == len(RHO) - 2


def test_two_regimes_are_found_at_their_break():
    # Slope −1 up to ρ = 3ρ0, then −1/2 (continuous), 1 % scatter.
    rng = np.random.default_rng(2)
    brk = 3 * RHO0
    y = np.where(RHO < brk, (RHO / brk) ** -1.0, (RHO / brk) ** -0.5)
    y = y * (1 + 0.01 * rng.normal(size=len(RHO)))
    slopes = local_slopes(RHO, y, 0.01 * y)
    regimes = detect_regimes(slopes)
    assert len(regimes) == 2
    (a0, a1), (b0, b1) = regimes
    low = fit_power_law(RHO[a0:a1 + 1], y[a0:a1 + 1], 0.01 * y[a0:a1 + 1])
    high = fit_power_law(RHO[b0 + 2:b1 + 3], y[b0 + 2:b1 + 3], 0.01 * y[b0 + 2:b1 + 3])
    assert low["slope_lo"] < -1.0 < low["slope_hi"]
    assert high["slope_lo"] < -0.5 < high["slope_hi"]
    # The break lies between the two regimes' ranges of local-slope centres.
    assert slopes["rho_d2"].iloc[a1] < brk * 1.5 and slopes["rho_d2"].iloc[b0] > brk / 1.5


@pytest.mark.parametrize("n_true", [2.0, 3.0])
def test_stress_exponent_is_recovered_with_its_interval(n_true):
    rng = np.random.default_rng(3)
    k_true = 50.0
    s = k_true * (RHO**n_true - RHO0**n_true)
    err = 0.02 * s + 1e-12
    noisy = s + err * rng.normal(size=len(RHO))
    free = fit_stress(RHO, noisy, err, rho0=RHO0)
    assert free["n_lo"] < n_true < free["n_hi"]
    assert free["K"] == pytest.approx(k_true, rel=0.5)
    right = fit_stress(RHO, noisy, err, rho0=RHO0, n=n_true)
    wrong = fit_stress(RHO, noisy, err, rho0=RHO0, n=5 - n_true)
    assert right["K"] == pytest.approx(k_true, rel=0.05)
    assert right["chi2_red"] < 3 < wrong["chi2_red"]
    # One realization has no errors: its residuals are no χ², and the fit must not say 0.
    unweighted = fit_stress(RHO, noisy, rho0=RHO0, n=n_true)
    assert np.isnan(unweighted["chi2_red"]) and np.isfinite(unweighted["K"])
    # ... but its misfit still tells the right law from the wrong one: 2 % noise on ΔS
    # gives an RMS of a few % of the largest ΔS; the wrong n misses by far more.
    assert unweighted["rms_residual"] < 0.05
    assert fit_stress(RHO, noisy, rho0=RHO0, n=5 - n_true)["rms_residual"] > \
        3 * unweighted["rms_residual"]


def test_realizations_combine_to_mean_and_standard_error():
    base = pd.DataFrame({"frame": [0, 1], "stage": ["reference", "compression"],
                         "rho_d2": [1.0, 2.0]})
    runs = [base.assign(lc_over_d=v) for v in ([1.0, np.nan], [2.0, 4.0], [3.0, 6.0])]
    out = combine_realizations(runs, ["lc_over_d"])
    assert out["lc_over_d"].tolist() == [2.0, 5.0]
    assert out["lc_over_d_err"].iloc[0] == pytest.approx(1.0 / np.sqrt(3))
    assert out["lc_over_d_err"].iloc[1] == pytest.approx(np.std([4.0, 6.0], ddof=1) / np.sqrt(2))
    assert out["n_lc_over_d"].tolist() == [3, 2]
    with pytest.raises(InputError, match="realization 1"):
        combine_realizations([base.assign(lc_over_d=1.0),
                              base.assign(rho_d2=[1.0, 3.0], lc_over_d=1.0)], ["lc_over_d"])
