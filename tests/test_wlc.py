"""Worm-like chain sampling against theory (no LAMMPS)."""

import math

import numpy as np
import pytest

from wadsim.fibres import wlc


@pytest.mark.parametrize("step, lp", [(0.5, 2.0), (0.5, 50.0), (1.0, 5.0), (0.5, 1000.0)])
def test_concentration_gives_the_target_mean_cosine(step, lp):
    kappa = wlc.concentration_for_step(step, lp)
    # brentq is run to 1e-14; the large-κ branch uses L(κ) = 1 − 1/κ + O(e^{−2κ}), exact
    # to double precision for κ > 20.
    assert wlc.langevin(kappa) == pytest.approx(math.exp(-step / lp), rel=1e-10)


@pytest.mark.parametrize("step, lp", [(0.5, 2.0), (0.5, 20.0)])
def test_sampled_mean_cosine(step, lp):
    kappa = wlc.concentration_for_step(step, lp)
    u = 1.0 - np.random.default_rng(7).random(400_000)
    c = wlc.sample_cos_theta(kappa, u)
    # 5 standard errors of the sample mean: fails by chance with probability ~6e-7.
    assert abs(c.mean() - math.exp(-step / lp)) < 5 * c.std() / math.sqrt(len(c))


def test_bender_tangent_correlation_is_exponential():
    lp, step = 10.0, 0.5
    chains = wlc.free_chains(400, 200, step, lp, seed=11)
    corr = wlc.tangent_correlation(list(chains), max_lag=40)
    # ⟨t_i·t_{i+k}⟩ = exp(−k l_s/L_p) exactly for the discrete chain; 400 chains of 200
    # bonds give a standard error below 0.005 at these lags (checked over seeds), so 0.02
    # is a 4σ bound.
    expected = np.exp(-np.arange(41) * step / lp)
    np.testing.assert_allclose(corr, expected, atol=0.02)


@pytest.mark.slow
def test_free_chain_mean_square_end_to_end_follows_wlc_theory():
    lp, step = 20.0, 0.5
    ells = np.array([0.5, 1.0, 2.0, 5.0, 10.0]) * lp
    chains = wlc.free_chains(3000, int(10 * lp / step), step, lp, seed=5)
    measured = wlc.windowed_mean_square_distance(list(chains), list((ells / step).astype(int)))
    theory = wlc.mean_square_end_to_end(ells, lp)
    # The 5 % bound. Sampling error (3000 chains, relative sd of R² ≈ 0.8 at 10 L_p)
    # is ~1.5 % at the longest window, and the discrete chain (l_s = L_p/40) differs from
    # the continuous formula by < 0.2 %, so a real error in the bending law of 5 % shows.
    np.testing.assert_allclose(measured / theory, 1.0, atol=0.05)


def test_mean_square_end_to_end_limits():
    lp = 7.0
    # Rod limit ℓ ≪ L_p: R² → ℓ²; coil limit ℓ ≫ L_p: R² → 2 L_p ℓ.
    assert wlc.mean_square_end_to_end(1e-3, lp) == pytest.approx(1e-6, rel=1e-3)
    assert wlc.mean_square_end_to_end(1e6, lp) == pytest.approx(2 * lp * 1e6, rel=1e-4)
