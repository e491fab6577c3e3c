"""The report's and the attribution's realization-level tables on synthetic studies.

The synthetic runs (tests/test_report.py) follow known laws: unrelaxed l_c ∝ ρ^{-1/2};
relaxed l_c ∝ ρ^{-1} up to 3ρ0 and ρ^{-1/2} after; S = K(ρ² − ρ0²); 3 % independent
scatter per frame and realization; the Poisson ML spacing is the paper's l_c × 1.2.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from test_report import BREAK, RHO0, _write_run, build_record, study  # noqa: F401 (fixtures)
from wadsim.study.attribution import (ATTRIBUTION_CSV, ATTRIBUTION_EFFECTS_CSV,
                                      ESTIMATORS_CSV, EXTRAPOLATION_CSV,
                                      FRAME_EFFECTS_CSV, FRAMES_CSV, UNPAIRED_FRAMES_CSV,
                                      attribution, extrapolate)
from wadsim.study.inference import GROUP_COLUMNS, INFERENCE_COLUMNS
from wadsim.study.report import INFERENCE_CSV, PAIRED_CSV, REALIZATIONS_CSV, report


def test_report_fits_each_realization_and_pairs_the_cases(study):
    tmp, outs = study
    report(outs, tmp / "figs")
    inference = pd.read_csv(tmp / "figs" / INFERENCE_CSV)
    assert set(INFERENCE_COLUMNS) <= set(inference.columns)
    un = inference[inference["case"].str.startswith("unrelaxed")].set_index("estimator")
    # 16 frames of 3 % scatter: each realization's slope has a standard error of
    # ~0.03/(σ_u·√16) ≈ 0.011; the 95 % t interval over 3 realizations contains −1/2.
    for estimator in ("paper", "poisson ML"):
        row = un.loc[estimator]
        assert row["n_realizations"] == 3
        assert row["exponent_lo"] <= -0.5 <= row["exponent_hi"]
        assert row["exponent_mean"] == pytest.approx(-0.5, abs=0.03)
        # One power law: the curvature test does not reject at 1 % (independent noise).
        assert row["curvature_p"] > 0.01 and not row["breakpoint_supported"]
    # n = 2 by construction: the realizations' mean interval holds it.
    assert un.loc["n free", "exponent_lo"] <= 2.0 <= un.loc["n free", "exponent_hi"]
    assert un.loc["n free", "n2_fits_better"] == 3
    # The relaxed case breaks at 3ρ0 from −1 to −1/2: a supported breakpoint, near it.
    rel = inference[inference["case"].str.startswith("relaxed")].set_index("estimator")
    assert rel.loc["paper", "breakpoint_supported"]
    assert rel.loc["paper", "breakpoint_rho_d2"] == pytest.approx(BREAK, rel=0.2)
    assert rel.loc["paper", "slope_before"] == pytest.approx(-1.0, abs=0.1)
    assert rel.loc["paper", "slope_after"] == pytest.approx(-0.5, abs=0.05)
    # Per realization: one row per run, estimator and quantity; groups beside every fit.
    per_run = pd.read_csv(tmp / "figs" / REALIZATIONS_CSV)
    assert len(per_run) == 2 * 3 * 3
    fits = pd.read_csv(tmp / "figs" / "fits.csv")
    assert set(GROUP_COLUMNS) <= set(fits.columns)
    assert (fits["persistence_length_over_d"] > 0).all()
    # The two cases differ only in the reference: the same wads, paired by seed.
    paired = pd.read_csv(tmp / "figs" / PAIRED_CSV)
    assert paired["paired"].all() and (paired["n_a"] == 3).all()
    text = (tmp / "figs" / "summary.txt").read_text()
    assert "each of the 3 realizations fitted alone" in text
    # The report is one set, its manifest written last: every file it lists is there.
    from wadsim.fileio import check_manifest
    from wadsim.study.report import REPORT_MANIFEST

    listed = check_manifest(tmp / "figs" / REPORT_MANIFEST)
    assert {"fits.csv", INFERENCE_CSV, "summary.txt", "fig2_lc.png"} <= set(listed)
    assert "groups: l_c(rho0)" in text


def test_attribution_tables_conditions_effects_and_censoring(study, tmp_path):
    _, outs = study
    unrelaxed = [o for o in outs if o.name.startswith("unrelaxed")]
    relaxed = [o for o in outs if o.name.startswith("relaxed")]
    out = tmp_path / "attr"
    table = attribution({"A": unrelaxed, "B": relaxed}, out, baseline="A", scale=["A", "B"])
    assert (out / ATTRIBUTION_CSV).is_file() and (out / "fig_attribution.png").is_file()
    assert set(table["condition"]) == {"A", "B"}
    # Censoring theory is a third l_c estimator wherever the wads' fibres can be had.
    assert "censoring theory" in set(table["estimator"])
    # The synthetic Poisson ML spacing is the paper's × 1.2 frame by frame: the same
    # slope, so the paired difference is 0 to rounding in every realization.
    contrasts = pd.read_csv(out / ESTIMATORS_CSV).set_index(["condition", "estimator",
                                                             "minus"])
    assert contrasts.loc[("A", "paper", "poisson ML"), "difference"] == \
        pytest.approx(0.0, abs=1e-9)
    effects = pd.read_csv(out / ATTRIBUTION_EFFECTS_CSV)
    assert len(effects) and effects["paired"].all()
    # The synthetic relaxed runs have no l_c at ρ0 at all (not even all crossings'), so
    # only one scale condition is usable: no line, and the table says so with NaN.
    extrapolation = pd.read_csv(out / EXTRAPOLATION_CSV)
    assert (extrapolation["n_conditions"] == 1).all()
    assert extrapolation["slope_at_infinite_lc0"].isna().all()


def test_a_common_range_fits_each_condition_below_the_same_ratio(study, tmp_path):
    """The synthetic relaxed runs follow ρ^{-1} up to 3ρ0 and ρ^{-1/2} after: fitted over
    ρ/ρ0 ≤ 2.95 (their first 8 frames of 16, the 8th at 10^(7/15) = 2.93) the slope is
    the first law's −1, over the whole range a blend of both. 7 compressed frames of 3 %
    scatter over ln 2.93 give a slope standard error of ~0.03/(0.33·√7) ≈ 0.034 per
    realization, 0.02 for the mean of 3: ±0.1 is five of them. The unrelaxed law is one
    power law, so its slope stays −1/2 over the shorter range."""
    _, outs = study
    conditions = {"unrelaxed": [o for o in outs if o.name.startswith("unrelaxed")],
                  "relaxed": [o for o in outs if o.name.startswith("relaxed")]}
    whole = attribution(conditions, tmp_path / "whole").set_index(["condition", "estimator"])
    short = attribution(conditions, tmp_path / "short", rho_over_rho0_range=(1.0, 2.95)) \
        .set_index(["condition", "estimator"])
    assert short.loc[("relaxed", "paper"), "exponent_mean"] == pytest.approx(-1.0, abs=0.1)
    assert whole.loc[("relaxed", "paper"), "exponent_mean"] > -0.9
    assert short.loc[("unrelaxed", "paper"), "exponent_mean"] == pytest.approx(-0.5, abs=0.1)
    lc = short[short["quantity"] == "lc"]
    assert (lc["rho_hi"] <= 2.95 * RHO0).all()
    assert (short.loc[("unrelaxed", "paper"), "n_frames"]) == 8


def test_a_common_range_can_start_above_rho0(study, tmp_path):
    """From the third frame (ρ/ρ0 = 10^(2/15) = 1.36) to the tenth (10^(9/15) = 3.98):
    8 frames; the unrelaxed law is one power law, so its slope is −1/2 still (±0.1 as
    above), and the groups' l_c(ρ0) is the first kept frame's, 200·1.36^(-1/2) = 171 d
    within the 3 % scatter of a mean of three (±5 %)."""
    _, outs = study
    unrelaxed = [o for o in outs if o.name.startswith("unrelaxed")]
    table = attribution({"A": unrelaxed}, tmp_path / "attr",
                        rho_over_rho0_range=(1.3, 4.0)).set_index("estimator")
    assert table.loc["paper", "n_frames"] == 8
    assert table.loc["paper", "rho_lo"] == pytest.approx(RHO0 * 10 ** (2 / 15))
    assert table.loc["paper", "exponent_mean"] == pytest.approx(-0.5, abs=0.1)
    assert table.loc["paper", "lc0_over_d"] == pytest.approx(200 * 10 ** (-1 / 15), rel=0.05)
    # The figure says at which density its l_c is, not ρ0.
    from wadsim.study.plotting import plot_attribution

    ax = plot_attribution(table.reset_index(), lc_at=r"1.3\,\rho_0")
    assert ax.get_xlabel() == r"$l_c(1.3\,\rho_0)/d$"
    assert ax.figure.axes[1].get_xlabel() == r"mean fibre length / $l_c(1.3\,\rho_0)$"
    import matplotlib.pyplot as plt

    plt.close(ax.figure)


@pytest.mark.parametrize("rho_range, message", [((1.0, 1.0), "1 <= lo < hi"),
                                                ((0.5, 3.0), "1 <= lo < hi"),
                                                ((1.0, 1.1), "must keep at least 3")])
def test_a_common_range_that_keeps_too_little_is_refused(study, tmp_path, rho_range,
                                                          message):
    from wadsim.errors import InputError

    _, outs = study
    with pytest.raises(InputError, match=message) as caught:
        attribution({"A": outs[:3]}, tmp_path / "attr", rho_over_rho0_range=rho_range)
    assert "rho_over_rho0_range" in str(caught.value)
    assert not (tmp_path / "attr").exists()


def test_two_scale_conditions_give_an_exact_line_without_interval():
    table = pd.DataFrame({"case": ["a", "b"], "quantity": "lc", "estimator": "paper",
                          "lc0_over_d": [10.0, 20.0], "exponent_mean": [-0.8, -0.65],
                          "exponent_lo": [-0.85, -0.7], "exponent_hi": [-0.75, -0.6]})
    row = extrapolate(table, ["a", "b"]).iloc[0]
    # Through (0.1, −0.8) and (0.05, −0.65): a = −3, s∞ = −0.5.
    assert row["slope_at_infinite_lc0"] == pytest.approx(-0.5)
    assert row["coefficient_d_over_lc0"] == pytest.approx(-3.0)
    assert np.isnan(row["lo"]) and np.isnan(row["hi"])


def test_extrapolation_recovers_a_stated_model():
    """Three conditions on slope = −0.5 − 3·d/l_c(ρ0) exactly, with intervals: s∞ = −0.5
    within rounding; WLS reports an interval containing it."""
    lc0 = np.array([12.5, 15.5, 30.0])
    slope = -0.5 - 3.0 / lc0
    table = pd.DataFrame({"case": ["a", "b", "c"], "quantity": "lc", "estimator": "paper",
                          "lc0_over_d": lc0, "exponent_mean": slope,
                          "exponent_lo": slope - 0.02, "exponent_hi": slope + 0.02})
    row = extrapolate(table, ["a", "b", "c"]).iloc[0]
    assert row["slope_at_infinite_lc0"] == pytest.approx(-0.5, abs=1e-9)
    assert row["coefficient_d_over_lc0"] == pytest.approx(-3.0, abs=1e-8)
    assert row["lo"] <= -0.5 <= row["hi"]


def test_frame_contrasts_pair_each_wad_at_each_density(study, build_record, tmp_path):
    """A condition that holds the same wads longer (settle_wave_periods, a protocol key:
    same_wads holds) and whose results are the baseline's with S × 1.1 (seed 1) and
    × 1.21 (seed 2), l_c × 0.9, from the second frame on: the frames table gives those
    ratios exactly, frame by frame and seed by seed, and 1 at ρ0 (the same rng draws:
    identical files there); the frame effects are their geometric means with the t
    interval of two log ratios."""
    _, outs = study
    unrelaxed = [o for o in outs if o.name.startswith("unrelaxed")]
    longer = []
    s_factor = {1: 1.1, 2: 1.21}
    for seed in (1, 2):             # two of the baseline's three seeds: only they pair
        out = tmp_path / f"longer{seed}"
        _write_run(out, "unrelaxed", seed, build_record, ["settle_wave_periods=2"])
        results = pd.read_csv(out / "results.csv")
        later = results["frame"] >= 1
        for column, factor in (("S_over_Ef", s_factor[seed]),
                               ("S_top_over_Ef", s_factor[seed]),
                               ("S_bottom_over_Ef", s_factor[seed]), ("lc_over_d", 0.9)):
            results.loc[later, column] *= factor
        results.to_csv(out / "results.csv", index=False)
        longer.append(out)
    out = tmp_path / "attr"
    attribution({"base": unrelaxed, "longer": longer}, out, baseline="base")
    frames = pd.read_csv(out / FRAMES_CSV)
    assert set(frames["seed"]) == {1, 2} and (frames["condition"] == "longer").all()
    n_frames = len(pd.read_csv(unrelaxed[0] / "results.csv"))
    assert len(frames) == 2 * n_frames
    first = frames["frame"] == 0
    np.testing.assert_allclose(frames.loc[first, ["S_ratio", "lc_ratio"]], 1.0, rtol=1e-12)
    for seed, factor in s_factor.items():
        mine = ~first & (frames["seed"] == seed)
        np.testing.assert_allclose(frames.loc[mine, "S_ratio"], factor, rtol=1e-12)
    np.testing.assert_allclose(frames.loc[~first, "lc_ratio"], 0.9, rtol=1e-12)
    # The Poisson ML spacing was left alone: ratio 1 everywhere.
    np.testing.assert_allclose(frames["lc_count_ratio"], 1.0, rtol=1e-12)
    np.testing.assert_allclose(frames["rho_over_rho0"].iloc[0], 1.0)

    effects = pd.read_csv(out / FRAME_EFFECTS_CSV)
    assert len(effects) == 3 * n_frames and (effects["n_pairs"] == 2).all()
    later_s = effects[(effects["frame"] >= 1) & (effects["quantity"] == "S")]
    assert len(later_s) == n_frames - 1
    # Two log ratios u1 = ln 1.1, u2 = ln 1.21 = 2 u1: mean 1.5 u1, standard error
    # |u2 − u1|/2 = u1/2, and the 95 % t quantile with one degree of freedom, 12.706
    # (tables), so the interval is exp(1.5 u1 ± 12.706 u1/2).
    u1 = np.log(1.1)
    np.testing.assert_allclose(later_s["ratio"], 1.1 ** 1.5, rtol=1e-12)
    np.testing.assert_allclose(later_s["lo"], np.exp(1.5 * u1 - 12.7062 * u1 / 2), rtol=1e-4)
    np.testing.assert_allclose(later_s["hi"], np.exp(1.5 * u1 + 12.7062 * u1 / 2), rtol=1e-4)
    # Equal ratios in both seeds: a zero-width interval at the ratio; 1 at ρ0.
    later_lc = effects[(effects["frame"] >= 1) & (effects["quantity"] == "lc")]
    np.testing.assert_allclose(later_lc[["ratio", "lo", "hi"]], 0.9, rtol=1e-12)
    np.testing.assert_allclose(
        effects.loc[effects["frame"] == 0, ["ratio", "lo", "hi"]], 1.0, rtol=1e-12)


def test_unpaired_frames_compare_the_seeds_means_at_each_density(study, build_record,
                                                                  tmp_path):
    """A condition on other wads (another bead spacing, a wad key) of two seeds whose S
    is the baseline's seed-1 and seed-2 values × 0.25 and × 0.30, and whose l_c is × 1.5
    in both: at each ρ/ρ0, its mean over its two seeds against the baseline's mean over
    three, computed here from the files; each seed's ratio to the baseline mean bounds
    the range; the Poisson ML spacing is the baseline's seeds' own, so its ratio is those
    seeds' mean over the three seeds' mean. A condition on the baseline's wads (held
    longer) gets no rows: it pairs, in attribution_frames.csv."""
    _, outs = study
    unrelaxed = sorted(o for o in outs if o.name.startswith("unrelaxed"))
    s_factor = {1: 0.25, 2: 0.30}
    other = []
    for seed, factor in s_factor.items():
        out = tmp_path / f"other{seed}"
        _write_run(out, "unrelaxed", seed, build_record, ["bead_spacing=1.0"])
        results = pd.read_csv(out / "results.csv")
        for column in ("S_over_Ef", "S_top_over_Ef", "S_bottom_over_Ef"):
            results[column] *= factor
        results["lc_over_d"] *= 1.5
        # A compaction ratio declared to a few digits moves the frames off the baseline's
        # grid by rounding (4.9141 for 7^(9/11): 1e-5 at the last frame); the frames
        # still stand at the same ρ/ρ0, so every one must find its baseline frame.
        results.loc[results["frame"] >= 1, "rho_d2"] *= 1 + 3e-6
        results.to_csv(out / "results.csv", index=False)
        other.append(out)
    out = tmp_path / "attr"
    longer = tmp_path / "longer"
    _write_run(longer, "unrelaxed", 1, build_record, ["settle_wave_periods=2"])
    attribution({"base": unrelaxed, "other": other, "longer": [longer]}, out,
                baseline="base")
    frames = pd.read_csv(out / UNPAIRED_FRAMES_CSV)
    assert set(frames["condition"]) == {"other"}
    base = [pd.read_csv(o / "results.csv") for o in unrelaxed]
    mine = [pd.read_csv(o / "results.csv") for o in other]
    n_frames = len(base[0])
    assert len(frames) == 5 * n_frames
    assert (frames["n_condition"] == 2).all() and (frames["n_baseline"] == 3).all()
    s = frames[frames["quantity"] == "S"].sort_values("frame")
    base_s = np.mean([t["S_over_Ef"] for t in base], axis=0)
    mine_s = np.array([t["S_over_Ef"] for t in mine])
    np.testing.assert_allclose(s["ratio"], mine_s.mean(axis=0) / base_s, rtol=1e-12)
    np.testing.assert_allclose(s["ratio_seed_min"], mine_s.min(axis=0) / base_s, rtol=1e-12)
    np.testing.assert_allclose(s["ratio_seed_max"], mine_s.max(axis=0) / base_s, rtol=1e-12)
    np.testing.assert_allclose(s["rho_over_rho0"],
                               base[0]["rho_d2"] / base[0]["rho_d2"].iloc[0], rtol=1e-5)
    for quantity, column, factor in (("lc", "lc_over_d", 1.5),
                                     ("lc_count", "lc_count_over_d", 1.0)):
        rows = frames[frames["quantity"] == quantity].sort_values("frame")
        expected = factor * np.mean([t[column] for t in base[:2]], axis=0) \
            / np.mean([t[column] for t in base], axis=0)
        np.testing.assert_allclose(rows["ratio"], expected, rtol=1e-12)


def test_one_realization_on_other_wads_gets_the_single_case_interval(study, build_record,
                                                                     tmp_path):
    """A condition of one run on another wad (another bead spacing) against the
    baseline's three: no Welch interval is possible, so the effects give the single-case
    t (the baseline's spread, n − 1 = 2 degrees of freedom), recomputed here from the
    realizations table; one run on the baseline's wad pairs with one pair and so has no
    interval, and says so with an empty test."""
    from wadsim.analysis.realizations import single_realization_difference

    _, outs = study
    unrelaxed = sorted(o for o in outs if o.name.startswith("unrelaxed"))
    one, longer = tmp_path / "one", tmp_path / "longer"
    _write_run(one, "unrelaxed", 1, build_record, ["bead_spacing=1.0"])
    _write_run(longer, "unrelaxed", 1, build_record, ["settle_wave_periods=2"])
    out = tmp_path / "attr"
    attribution({"base": unrelaxed, "one": [one], "longer": [longer]}, out,
                baseline="base")
    effects = pd.read_csv(out / ATTRIBUTION_EFFECTS_CSV, keep_default_na=False,
                          na_values=[""])
    realizations = pd.read_csv(out / "attribution_realizations.csv")
    single = effects[effects["condition_b"] == "one"]
    assert len(single) and (single["test"] == "single realization").all()
    assert not single["paired"].any()
    for _, row in single.iterrows():
        r = realizations[(realizations["quantity"] == row["quantity"])
                         & (realizations["estimator"] == row["estimator"])]
        expected = single_realization_difference(
            r.loc[r["condition"] == "base", "exponent"],
            float(r.loc[r["condition"] == "one", "exponent"].iloc[0]))
        for key in ("difference", "lo", "hi", "p"):
            assert row[key] == pytest.approx(expected[key], rel=1e-9), (row["estimator"], key)
    paired = effects[effects["condition_b"] == "longer"]
    assert paired["paired"].all() and paired["lo"].isna().all()
    assert paired["test"].isna().all()
