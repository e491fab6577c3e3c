"""The wad's slowest compression wave (wadsim.protocol.frames.wave_periods): the time a hold
needs for the wad as a whole to come to rest, against an independent computation."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy.linalg import eigh_tridiagonal

from wadsim.protocol import compression
from wadsim.protocol.frames import frames_table, tangent_modulus, wave_periods

MU = math.pi / 4          # mass per length of a fibre of diameter d = 1, density 1


def _chain_period(height: float, modulus: float, mass_density: float, n: int) -> float:
    """Slowest period of a column of unit section, fixed at both ends, discretized as n
    masses joined by n + 1 springs: the smallest eigenvalue of K x = ω² M x, found by
    scipy without any wave formula."""
    a = height / (n + 1)
    k, m = modulus / a, mass_density * a
    diagonal = np.full(n, 2 * k / m)
    off = np.full(n - 1, -k / m)
    omega_sq = eigh_tridiagonal(diagonal, off, select="i", select_range=(0, 0),
                                eigvals_only=True)[0]
    return 2 * math.pi / math.sqrt(omega_sq)


@pytest.mark.parametrize("height, modulus, rho", [(76.4, 2.3e-6, 0.039), (18.3, 3e-5, 0.164)])
def test_the_period_is_that_of_a_column_held_at_both_ends(height, modulus, rho):
    # The chain's discretization error in ω is (π/(2(n+1)))²/6 relative: 2e-7 at n = 2000,
    # so 1e-5 is far above it and far below any wrong factor (2, π, √2).
    expected = _chain_period(height, modulus, rho * MU, n=2000)
    period = wave_periods(np.array([rho]), np.array([height]), np.array([modulus]))[0]
    assert period == pytest.approx(expected, rel=1e-5)


def test_the_tangent_modulus_of_a_power_law_is_its_secant():
    """S = a·ρ³ on log-spaced frames: the secant from the frame before is
    a·(ρ_k³ − ρ_{k−1}³)/ln(ρ_k/ρ_{k−1}) exactly; the first frame takes the one after."""
    rho = 0.04 * 1.2 ** np.arange(5)
    stress = 2e-2 * rho**3
    stages = np.array(["reference"] + ["compression"] * 4)
    secants = np.diff(stress) / np.log(1.2)
    np.testing.assert_allclose(tangent_modulus(rho, stress, stages),
                               np.r_[secants[0], secants], rtol=1e-12)


def test_no_modulus_across_branches_or_where_the_wad_softens():
    """Unloading frames have no loading neighbour; the relaxed frame (ρ0 again, its
    stress removed) starts a branch; a falling stress has no restoring wave."""
    rho = np.array([0.04, 0.04, 0.05, 0.06, 0.05, 0.04])
    stress = np.array([1e-6, 0.0, 2e-7, 1.5e-7, 1e-7, 0.0])
    stages = np.array(["reference", "relaxed", "compression", "compression", "unload",
                       "unload"])
    modulus = tangent_modulus(rho, stress, stages)
    # The reference has no frame on its branch (the relaxed one is as dense): NaN. The
    # relaxed frame and the next share the secant between them; frame 3 softens.
    assert np.isnan(modulus[0])
    assert modulus[1] == pytest.approx(2e-7 / math.log(1.25), rel=1e-12)
    assert modulus[2] == modulus[1]
    assert np.isnan(modulus[3:]).all()


def test_the_frames_table_gives_each_hold_in_wave_periods():
    """Two frames whose stresses give M = 1e-5: the table's period is the formula's, and
    a hold of 5000 steps at dt 0.4 lasts 2000 τ of it."""
    rho = np.array([0.1, 0.1 * math.e ** 0.1])
    stress = np.array([1e-6, 2e-6])
    gap = 30000.0 / (100.0**2 * rho)
    raw = pd.DataFrame({"frame": [0, 1], "stage_code": [compression.STAGE_CODES["reference"],
                                                        compression.STAGE_CODES["compression"]],
                        "step": [1000, 9000], "t_over_tau": [400.0, 3600.0],
                        "h_over_d": gap, "rho_d2": rho, "S_top_over_Ef": stress,
                        "S_bottom_over_Ef": stress, "ke_over_Efd3": [0.0, 0.0],
                        "work_over_Efd3": [0.0, 0.0], "settled": [1, 1],
                        "force_residual": [0.01, 0.01], "hold_steps": [5000, 5000],
                        "hold_end": [0, 0]})
    table = frames_table(raw, side=100.0, timestep=0.4)
    period = 2 * gap * np.sqrt(rho * MU / 1e-5)
    np.testing.assert_allclose(table["wave_period_over_tau"], period, rtol=1e-9)
    np.testing.assert_allclose(table["hold_over_wave_period"], 2000.0 / period, rtol=1e-9)
    assert frames_table(raw, side=100.0)["hold_over_wave_period"].isna().all()


def test_the_unsettled_warning_says_when_holds_were_shorter_than_a_period():
    from wadsim.protocol.frames import unsettled_warning

    table = pd.DataFrame({"frame": [0, 1, 2], "stage": ["reference", "compression",
                                                          "compression"],
                          "settled": [False, False, True], "force_mismatch": [0.3, 0.1, 0.0],
                          "hold_over_wave_period": [0.2, 1.5, 0.5],
                          "wave_period_over_tau": [23000.0, 9000.0, 2000.0]})
    message = unsettled_warning(table)
    assert message.startswith("2 of 3 frames from rho0 on did not settle (frames 0, 1;")
    # Only frame 0 held less than a period; the settled frame 2 is not counted.
    assert "1 of them held less than the wad's slowest wave period (holds 0.2-0.2 " \
           "periods, the longest period 2.3e+04 tau)" in message
    table["hold_over_wave_period"] = [1.2, 1.5, 0.5]
    assert "wave period" not in unsettled_warning(table)


def test_the_relaxed_frame_is_settled_when_it_keeps_almost_none_of_the_reference_stress():
    """The deck's test is relative to the frame's own load, which the relaxed frame has
    removed; it is judged against the reference's stress instead. The fair run's relaxed
    frame kept 4e-12 of a 7.7e-7 reference (5e-6 of it): settled; one that kept 2 % of it
    is not, whatever the deck said; a relaxed frame without a reference before it cannot
    be judged."""
    from wadsim.protocol.frames import RELAXED_STRESS_FRACTION, relaxed_settled

    table = pd.DataFrame({"stage": ["reference", "relaxed", "compression"],
                          "settled": [True, False, True],
                          "S_top_over_Ef": [7.7e-7, 4.0e-12, 3e-7],
                          "S_bottom_over_Ef": [4.9e-7, 2.7e-13, 2e-7]})
    assert relaxed_settled(table).tolist() == [True, True, True]
    kept = 2 * RELAXED_STRESS_FRACTION * 0.5 * (7.7e-7 + 4.9e-7)
    table.loc[1, ["settled", "S_bottom_over_Ef"]] = [True, kept]
    assert relaxed_settled(table).tolist() == [True, False, True]
    assert relaxed_settled(table.iloc[1:]).tolist() == [False, True]


def test_the_resets_table_names_hold_ends_and_compares_with_the_reference_stress():
    from wadsim.protocol.compression import HOLD_ENDS, RESET_COLUMNS
    from wadsim.protocol.frames import resets_table

    raw = pd.DataFrame([[1, 1, 100, 40.0, 1e-7, 5e-8, 2e-9, -4e-9, 3.0, 90, HOLD_ENDS["stalled"]],
                        [1, 2, 200, 80.0, 1e-9, 4e-8, 0.0, 1e-12, 9.0, 100, HOLD_ENDS["cap"]]],
                       columns=RESET_COLUMNS)
    table = resets_table(raw, reference_stress=2e-7)
    assert table["hold_end"].tolist() == ["stalled", "cap"]
    # The larger punch, in magnitude: 4e-9 / 2e-7 and 1e-12 / 2e-7.
    np.testing.assert_allclose(table["stress_fraction"], [0.02, 5e-6])
    assert resets_table(raw)["stress_fraction"].isna().all()
    with pytest.raises(KeyError, match="fmax_over_Efd2"):
        resets_table(raw.drop(columns="fmax_over_Efd2"))
