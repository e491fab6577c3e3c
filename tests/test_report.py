"""``wadsim report`` on synthetic run folders whose scaling laws are known."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from wadsim.builder import build
from wadsim.errors import InputError
from wadsim.rundir import DIGESTED, file_digest
from wadsim.study.report import FIT_COLUMNS, report
from wadsim.scene import Scene

RHO0 = 2.93e-3
RHO = RHO0 * np.geomspace(1.0, 10.0, 16)
BREAK = 3 * RHO0
NOISE = 0.03        # relative scatter of each realization (standard error 1.7 % per frame)
#: Crossings per frame, and the sensitivity table's thresholds and their effect on l_c.
N_CROSSINGS = 1000
THRESHOLDS = (0.0, 0.5, 1.0)
THRESHOLD_STEEPENING = 0.2
#: The mechanism's columns, constant: the report combines and draws them as they are.
MECHANISM = {"nonaffinity": 0.2, "nonaffinity_load": 0.1, "orientation_zz": 0.3,
             "orientation_max": 0.4, "formation_rate_d2": 100.0,
             "random_contact_rate_d2": 50.0, "lc_regime_rate_d2": 80.0}


@pytest.fixture(scope="module")
def build_record(tmp_path_factory):
    """A real build (of the small smoke wad): the synthetic folders' provenance, data
    file and deck."""
    out = tmp_path_factory.mktemp("record")
    build(Scene.preset("smoke"), out)
    return out


def _write_run(out, reference: str, seed: int, record, settings=()):
    """A run folder with scene.toml, a build record and a results.csv following the
    paper's claims: unrelaxed l_c ∝ ρ^{-1/2}, S = K(ρ² − ρ0²); relaxed l_c ∝ ρ^{-1} up
    to 3ρ0, then ρ^{-1/2}. Both punches carry S, and every frame settled."""
    rng = np.random.default_rng(seed)
    out.mkdir(parents=True)
    scene = Scene.preset("paper").with_settings([f'reference="{reference}"', f"seed={seed}",
                                                 *settings])
    (out / "scene.toml").write_text(scene.to_toml())
    for name in ("wad.data", "in.wad", "wad.npz"):
        shutil.copy(record / name, out / name)
    info = json.loads((record / "build.json").read_text())
    info["inputs_digest"] = {name: file_digest(out / name) for name in DIGESTED}
    info.pop("record_digest", None)     # a hand-made record: read as an older one is
    (out / "build.json").write_text(json.dumps(info))
    if reference == "unrelaxed":
        lc = 200 * (RHO / RHO0) ** -0.5
        stages = ["reference"] + ["compression"] * (len(RHO) - 1)
        rho = RHO
    else:
        lc = np.where(RHO < BREAK, (RHO / BREAK) ** -1.0, (RHO / BREAK) ** -0.5) * 60
        lc[0] = np.nan                                # relaxed: nothing carries load
        stages = ["reference", "relaxed"] + ["compression"] * (len(RHO) - 1)
        rho = np.r_[RHO0, RHO]
        lc = np.r_[150.0, lc]
    s = 50 * (rho**2 - RHO0**2) + (1e-9 if reference == "unrelaxed" else 0)
    noise = lambda: 1 + NOISE * rng.normal(size=len(rho))  # noqa: E731
    lc, lc_geom, s = lc * noise(), lc * noise(), s * noise()
    pd.DataFrame({"frame": np.arange(len(rho)), "stage": stages, "rho_d2": rho,
                  "lc_over_d": lc, "lc_geom_over_d": lc_geom,
                  # The Poisson ML spacing: the same law, 20 % longer (no censoring here).
                  "lc_count_over_d": 1.2 * lc,
                  "S_over_Ef": s, "S_top_over_Ef": s, "S_bottom_over_Ef": s,
                  "settled": True, "n_geom_contacts": N_CROSSINGS,
                  **MECHANISM}).to_csv(out / "results.csv", index=False)
    # The sensitivity table: a higher threshold counts fewer crossings and, here, makes
    # l_c steeper by THRESHOLD_STEEPENING per unit of threshold.
    pd.concat([pd.DataFrame({
        "frame": np.arange(len(rho)), "threshold": t,
        "n_load_contacts": round(N_CROSSINGS * (1 - t / 2)),
        "lc_over_d": lc * (rho / RHO0) ** (-THRESHOLD_STEEPENING * t),
        "lc_count_over_d": lc}) for t in THRESHOLDS]).to_csv(out / "thresholds.csv",
                                                              index=False)


@pytest.fixture
def study(tmp_path, build_record):
    outs = []
    for reference in ("unrelaxed", "relaxed"):
        for seed in (1, 2, 3):
            out = tmp_path / f"{reference}{seed}"
            _write_run(out, reference, seed, build_record)
            outs.append(out)
    return tmp_path, outs


def test_report_fits_recover_the_laws_with_their_uncertainties(study):
    tmp, outs = study
    fits = report(outs, tmp / "figs")
    assert tuple(pd.read_csv(tmp / "figs" / "fits.csv").columns) == FIT_COLUMNS
    # Every run used is listed once, with its case and the provenance of its build.
    runs = pd.read_csv(tmp / "figs" / "runs.csv")
    assert sorted(runs["run"]) == sorted(map(str, outs))
    assert runs["case"].str.startswith("unrelaxed").sum() == 3
    assert runs["wadsim_version"].notna().all() and runs["lammps_version"].notna().all()
    for name in ("fig2_lc", "fig4_stress", "figm_mechanism"):
        for ext in ("png", "pdf"):
            assert (tmp / "figs" / f"{name}.{ext}").stat().st_size > 1000
    # The mechanism is combined over realizations: constant columns, mean = value, SE = 0.
    curves_ = pd.read_csv(tmp / "figs" / "curves.csv")
    for column, value in MECHANISM.items():
        np.testing.assert_allclose(curves_[column], value)
        np.testing.assert_allclose(curves_[f"{column}_err"], 0.0, atol=1e-12)
    un = fits[fits["case"].str.startswith("unrelaxed")]
    lc = un[(un["quantity"] == "lc") & (un["regime"] == "all")].iloc[0]
    assert lc["slope_lo"] < -0.5 < lc["slope_hi"]
    # Three realizations with 3 % scatter: the interval must still be tight.
    assert lc["slope_hi"] - lc["slope_lo"] < 0.1
    s = un[(un["quantity"] == "S") & (un["regime"] == "all") & (un["model"] == "n free")]
    assert s["n_lo"].iloc[0] < 2.0 < s["n_hi"].iloc[0]
    n2 = un[(un["regime"] == "all") & (un["model"] == "n = 2")].iloc[0]
    n3 = un[(un["regime"] == "all") & (un["model"].str.startswith("n = 3"))].iloc[0]
    assert n2["chi2_red"] < n3["chi2_red"]
    rel = fits[fits["case"].str.startswith("relaxed") & (fits["quantity"] == "lc")]
    regimes = rel[rel["regime"] != "all"].sort_values("rho_lo")
    assert len(regimes) == 2
    # Each regime's slope within 3 standard errors of the truth (slope_err is not in
    # fits.csv: recovered from the 95 % interval's half-width over Student's t).
    from scipy import stats
    for row, truth in zip(regimes.itertuples(), (-1.0, -0.5)):
        half = (row.slope_hi - row.slope_lo) / 2
        err = half / stats.t.ppf(0.975, row.n_points - 2)
        assert abs(row.slope - truth) < 3 * err, (row.slope, truth, err)
    assert regimes.iloc[0]["rho_hi"] < BREAK < regimes.iloc[1]["rho_lo"]


def test_the_slope_is_fitted_for_every_load_threshold(study):
    """threshold_fits.csv: the unrelaxed l_c slope at threshold t is −1/2 − 0.2·t in the
    synthetic runs, and all crossings follow −1/2; each within its 95 % interval (three
    realizations, 3 % scatter), with the share of the crossings each threshold counts."""
    from wadsim.study.report import THRESHOLD_FIT_COLUMNS, THRESHOLD_FITS_CSV

    tmp, outs = study
    fits = report(outs, tmp / "figs")
    table = pd.read_csv(tmp / "figs" / THRESHOLD_FITS_CSV)
    assert tuple(table.columns) == THRESHOLD_FIT_COLUMNS
    un = table[table["case"].str.startswith("unrelaxed")]
    load = un[un["network"] == "load"].sort_values("threshold")
    assert load["threshold"].tolist() == list(THRESHOLDS)
    for row in load.itertuples():
        truth = -0.5 - THRESHOLD_STEEPENING * row.threshold
        assert row.slope_lo < truth < row.slope_hi, (row.threshold, row.slope)
        assert row.load_fraction_lo == row.load_fraction_hi == \
            pytest.approx(round(N_CROSSINGS * (1 - row.threshold / 2)) / N_CROSSINGS)
        assert row.n_points == len(RHO)
    (geometric,) = un[un["network"] == "geometric"].itertuples()
    assert geometric.slope_lo < -0.5 < geometric.slope_hi and np.isnan(geometric.threshold)
    # The relaxed case's fits start at its first loaded frame, as its fits.csv rows do.
    rel = table[table["case"].str.startswith("relaxed")]
    rel_fits = fits[fits["case"].str.startswith("relaxed") & (fits["quantity"] == "lc") &
                    (fits["regime"] == "all")]
    assert (rel["n_points"] == rel_fits["n_points"].iloc[0]).all()
    assert rel["rho_lo"].min() == rel_fits["rho_lo"].iloc[0] > RHO0
    summary = (tmp / "figs" / "summary.txt").read_text()
    assert "by load threshold" in summary and "all crossings (geometric)" in summary


def test_summary_says_which_stress_law_fits_and_how_it_can_tell(study):
    """Synthetic ΔS = K(ρ² − ρ0²) with 3 % noise: with three realizations the summary
    tests the laws by χ²_red; with one it can only rank them by their misfit."""
    import re

    tmp, outs = study
    report(outs, tmp / "three")
    line = next(ln for ln in (tmp / "three" / "summary.txt").read_text().splitlines()
                if ln.startswith("  regime all") and "chi2_red" in ln)
    n2, n3 = map(float, re.search(r"n = 2: ([\d.e+-]+), n = 3: ([\d.e+-]+)", line).groups())
    # The right law fits within its noise (χ²_red of order 1), the wrong one does not.
    assert n2 < 3 < n3
    report(outs[:1], tmp / "one")
    line = next(ln for ln in (tmp / "one" / "summary.txt").read_text().splitlines()
                if ln.startswith("  regime all"))
    assert "chi2_red" not in line and "no errors to test by" in line
    n2, n3 = map(float, re.search(r"n = 2: ([\d.]+)%, n = 3: ([\d.]+)%", line).groups())
    assert n2 < n3


def test_experiment_overlay_fits_its_exponent(study, tmp_path):
    tmp, outs = study
    x = np.geomspace(1, 8, 12)
    pd.DataFrame({"rho_over_rho0": x, "S": 3.0 * (x**3 - 1) + 1e-3}).to_csv(
        tmp_path / "exp.csv", index=False)
    fits = report(outs[:3], tmp / "figs2", experiment=tmp_path / "exp.csv",
                  experiment_ranges=[(1.0, 8.0)])
    row = fits[fits["case"].str.startswith("experiment")].iloc[0]
    assert row["n"] == pytest.approx(3.0, abs=0.01)
    assert (tmp / "figs2" / "fig5_experiment.png").is_file()


def test_report_cli_errors_are_one_line(study, tmp_path):
    tmp, outs = study
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\n")
    proc = subprocess.run([sys.executable, "-m", "wadsim", "report", *map(str, outs[:3]),
                           "-o", str(tmp_path / "f"), "--experiment", str(bad)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "lacks columns" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "wadsim", "report", str(tmp_path / "none"),
                           "-o", str(tmp_path / "f")], capture_output=True, text=True)
    assert proc.returncode == 2 and "build.json is missing" in proc.stderr


def test_a_report_replaces_its_own_files_and_never_a_users(study, tmp_path):
    """A report's folder may hold the user's files: the report replaces only what its
    manifest lists unchanged, and refuses, writing nothing, where a name is taken."""
    tmp, outs = study
    folder = tmp_path / "figs"
    folder.mkdir()
    mine = folder / "fits.csv"
    mine.write_text("my own fits\n")
    proc = subprocess.run([sys.executable, "-m", "wadsim", "report", *map(str, outs),
                           "-o", str(folder)], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "already holds fits.csv" in proc.stderr and len(proc.stderr.splitlines()) == 1
    assert mine.read_text() == "my own fits\n"
    assert sorted(p.name for p in folder.iterdir()) == ["fits.csv"]    # nothing written
    mine.unlink()
    report(outs, folder)
    notes = folder / "cycles.csv"       # a name only a report with cycles writes
    notes.write_text("mine\n")
    report(outs, folder)                # its own set, unchanged: replaced
    assert notes.read_text() == "mine\n"
    summary = folder / "summary.txt"
    summary.write_text(summary.read_text() + "my annotation\n")
    with pytest.raises(InputError, match="already holds summary.txt"):
        report(outs, folder)
    assert summary.read_text().endswith("my annotation\n")


def test_unsettled_frames_are_left_out_unless_included_and_rho0_stays(study):
    from wadsim.errors import FileFormatError

    tmp, outs = study
    unrelaxed = [o for o in outs if o.name.startswith("unrelaxed")]
    first = pd.read_csv(unrelaxed[0] / "results.csv")
    first.drop(columns="settled").to_csv(unrelaxed[0] / "results.csv", index=False)
    with pytest.raises(FileFormatError, match=r"lacks columns \['settled'\]"):
        report(unrelaxed, tmp / "none")   # results of another wadsim
    for k, out in enumerate(unrelaxed):
        table = pd.read_csv(out / "results.csv")
        settled = np.ones(len(table), bool)
        settled[[0, 1 + k]] = False        # ρ0 never settles; one other frame per seed
        table.assign(settled=settled).to_csv(out / "results.csv", index=False)
    kept = report(unrelaxed, tmp / "settled")
    every = report(unrelaxed, tmp / "all", include_unsettled=True)

    def points(fits):
        return fits[(fits["quantity"] == "lc") & (fits["regime"] == "all")]["n_points"].iloc[0]

    # Frames 1, 2 and 3 each failed in one realization: 3 of 16 frames go, ρ0 stays.
    assert points(every) == len(RHO) and points(kept) == len(RHO) - 3
    assert len(pd.read_csv(tmp / "settled" / "curves.csv")) == len(RHO) - 3
    assert "12 of 15 frames after rho0 settled" in (tmp / "settled" / "summary.txt").read_text()
    assert "3 unsettled frame(s) are left out" in (tmp / "settled" / "summary.txt").read_text()
    assert "are included in the fits" in (tmp / "all" / "summary.txt").read_text()
    # The count is of the loading's frames, whatever else a report leaves out (here the
    # frames before the load-bearing onset, frame 5).
    _with_punch_stresses(unrelaxed)
    report(unrelaxed, tmp / "lb", load_bearing_only=True)
    assert len(pd.read_csv(tmp / "lb" / "curves.csv")) == 1 + len(RHO) - 5
    assert "12 of 15 frames after rho0 settled" in (tmp / "lb" / "summary.txt").read_text()
    proc = subprocess.run([sys.executable, "-m", "wadsim", "report", *map(str, unrelaxed),
                           "-o", str(tmp / "cli"), "--include-unsettled"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert len(pd.read_csv(tmp / "cli" / "curves.csv")) == len(RHO)


#: Bottom punch force / top punch force of the unrelaxed runs: rising through 1/2 between
#: frames 4 and 5 (and dipping back at frame 2, so the onset is where it stays).
RISE = np.array([0.1, 0.6, 0.2, 0.3, 0.45] + [0.55] + [0.9] * (len(RHO) - 6))


def _with_punch_stresses(outs):
    """Add punch stresses to the synthetic results: the unrelaxed runs' transmission is
    RISE; the relaxed runs' relaxed frame has no load and a noise ratio of 0.9 (their
    unrelaxed reference frame, 0.5, is not part of the case) and the next one 0.1."""
    for out in outs:
        table = pd.read_csv(out / "results.csv")
        ratio = np.r_[0.5, 0.9, 0.1, np.ones(len(RHO) - 2)] if out.name.startswith("relaxed") \
            else RISE
        top = np.maximum(table["S_over_Ef"], 1e-12)
        table.assign(S_top_over_Ef=top, S_bottom_over_Ef=ratio * top).to_csv(
            out / "results.csv", index=False)


def test_load_transmission_marks_where_the_wad_starts_bearing_load(study):
    from wadsim.study.report import CURVES_CSV, load_bearing_from, load_cases

    tmp, outs = study
    _with_punch_stresses(outs)
    cases = {c.reference: c for c in load_cases(outs)}
    np.testing.assert_allclose(cases["unrelaxed"].table["transmission"], RISE)
    assert load_bearing_from(cases["unrelaxed"].table) == pytest.approx(RHO[5])
    # Relaxed: the relaxed frame (0.9, noise) is skipped; its first compression frame
    # (0.1) is not load-bearing, the second one is.
    assert load_bearing_from(cases["relaxed"].table) == pytest.approx(RHO[2])
    assert load_bearing_from(cases["unrelaxed"].table, threshold=0.95) is None
    report(outs, tmp / "figs")
    assert f"from rho·d² {RHO[5]:.3g} on" in (tmp / "figs" / "summary.txt").read_text()
    written = pd.read_csv(tmp / "figs" / CURVES_CSV)
    assert set(written["case"]) == {c.label for c in cases.values()}
    assert (written["realizations"] == 3).all()
    assert {"rho_d2", "lc_over_d", "lc_over_d_err", "S_over_Ef", "transmission"} <= \
        set(written.columns)


def test_load_bearing_only_fits_from_the_onset_with_rho0_as_the_stress_zero(study):
    from wadsim.study.report import load_cases

    tmp, outs = study
    _with_punch_stresses(outs)
    case = next(c for c in load_cases(outs, load_bearing_only=True)
                if c.reference == "unrelaxed")
    # ρ0 (frame 0) and frames 5.. stay; ρ0 keeps S but not its l_c (a pile's).
    np.testing.assert_allclose(case.table["rho_d2"], np.r_[RHO[0], RHO[5:]])
    assert np.isnan(case.table["lc_over_d"].iloc[0]) and case.table["S_over_Ef"].iloc[0] > 0
    fits = report(outs, tmp / "lb", load_bearing_only=True)
    un = fits[fits["case"].str.startswith("unrelaxed") & (fits["regime"] == "all")]
    lc = un[un["quantity"] == "lc"].iloc[0]
    assert lc["rho_lo"] == pytest.approx(RHO[5]) and lc["n_points"] == len(RHO) - 5
    s = un[(un["quantity"] == "S") & (un["model"] == "n free")].iloc[0]
    assert s["n_lo"] < 2.0 < s["n_hi"]          # the synthetic law, still found
    unrelaxed = [o for o in outs if o.name.startswith("unrelaxed")]
    for out in unrelaxed:                     # a wad that never carries the load through
        table = pd.read_csv(out / "results.csv")
        table.assign(S_bottom_over_Ef=0.1 * table["S_top_over_Ef"]).to_csv(
            out / "results.csv", index=False)
    with pytest.raises(InputError, match="no frames from which on it is load-bearing"):
        load_cases(unrelaxed, load_bearing_only=True)


def test_cycles_are_reported_apart_from_the_loading_that_is_fitted(tmp_path):
    # The committed frictional cycle study (docs/friction_smoke, kept as tables): the fits
    # and curves hold the monotonic loading only, cycles.csv every cycle of every run, and
    # its numbers are those of the runs' own results (cycles_table on each).
    from pathlib import Path

    from wadsim.analysis.cycles import cycles_table
    from wadsim.rundir import RunDir

    runs = sorted((Path(__file__).parent.parent / "docs" / "friction_smoke").glob("mu*/seed*"))
    assert len(runs) == 6
    report(runs, tmp_path)
    curves = pd.read_csv(tmp_path / "curves.csv")
    assert not curves["stage"].isin(["unload", "reload"]).any()
    assert (tmp_path / "figc_cycles.png").is_file()
    cycles = pd.read_csv(tmp_path / "cycles.csv")
    assert len(cycles) == 6 * 2
    run = runs[0]
    own = cycles_table(pd.read_csv(run / "results.csv"), RunDir(run).record().side ** 2)
    mine = cycles[cycles["run"] == str(run)].reset_index(drop=True)
    np.testing.assert_allclose(mine["dissipated_energy_over_Efd3"],
                               own["dissipated_energy_over_Efd3"], rtol=1e-12)
    summary = (tmp_path / "summary.txt").read_text()
    # The summary says how many loops settled in every frame (the μ = 0 and 0.1 cases
    # each have one seed with unsettled frames in its loops).
    assert "cycle 2 (2 of 2 loops with every frame settled): dissipated" in summary
    assert "cycle 1 (1 of 2 loops with every frame settled): dissipated" in summary
    # A report of runs without cycles into the same folder leaves no cycles of the last.
    plain = sorted((Path(__file__).parent.parent / "docs" / "study_onset_smoke")
                   .glob("relaxed_rho0/seed*"))
    report(plain, tmp_path)
    assert not (tmp_path / "cycles.csv").exists()
    assert not (tmp_path / "figc_cycles.png").exists()


@pytest.mark.parametrize("cases", ["one", "every"])
def test_a_case_with_no_settled_frame_is_reported_not_fitted(study, cases):
    """Nothing after ρ0 settled: the report still writes its tables and figures, with the
    case's fits empty (NaN) and the summary saying why, instead of failing on a figure
    (also when no case has a frame to draw)."""
    tmp, outs = study
    unrelaxed = [o for o in outs if o.name.startswith("unrelaxed")]
    for out in unrelaxed if cases == "one" else outs:
        table = pd.read_csv(out / "results.csv")
        table.assign(settled=False).to_csv(out / "results.csv", index=False)
    fits = report(outs, tmp / "figs")
    un = fits[fits["case"].str.startswith("unrelaxed")]
    assert len(un) and un["slope"].isna().all() and un["n"].isna().all()
    rel = fits[fits["case"].str.startswith("relaxed") & (fits["quantity"] == "lc")]
    if cases == "one":
        assert rel["slope"].notna().all()              # the other case is fitted as before
    text = (tmp / "figs" / "summary.txt").read_text()
    assert "0 of 15 frames after rho0 settled" in text
    for name in ("fig2_lc", "fig4_stress", "fig4_delta_stress"):
        assert (tmp / "figs" / f"{name}.png").stat().st_size > 1000


def test_an_unrelaxed_label_leaves_out_the_keys_only_relaxation_uses():
    from wadsim.study.report import _case_labels

    base = {"seed": 1, "reference_density": 0.03, "persistence_length": 25.0,
            "bead_spacing": 1.0}
    unrelaxed = {**base, "reference": "unrelaxed", "relax_iterations": 5}
    relaxed = {**base, "reference": "relaxed", "relax_iterations": 2}
    assert _case_labels([unrelaxed, relaxed]) == [
        "unrelaxed, rho0·d² = 0.03", "relaxed, rho0·d² = 0.03, relax_iterations = 2"]
    # Two unrelaxed cases that differ only there keep it: labels stay unique.
    other = {**unrelaxed, "relax_iterations": 2}
    labels = _case_labels([unrelaxed, other])
    assert len(set(labels)) == 2 and all("relax_iterations" in x for x in labels)


def test_unrelaxed_runs_that_differ_only_in_relaxation_keys_are_one_case(tmp_path,
                                                                         build_record):
    from wadsim.study.report import load_cases

    outs = [tmp_path / "u1", tmp_path / "u2", tmp_path / "r1", tmp_path / "r2"]
    _write_run(outs[0], "unrelaxed", 1, build_record)
    _write_run(outs[1], "unrelaxed", 2, build_record, ["relax_iterations=2"])
    _write_run(outs[2], "relaxed", 1, build_record)
    _write_run(outs[3], "relaxed", 2, build_record, ["relax_iterations=2"])
    cases = load_cases(outs)
    # The relaxed runs differ in how they were relaxed: two cases of one run each.
    assert sorted(len(c.runs) for c in cases) == [1, 1, 2]
    (unrelaxed,) = [c for c in cases if c.reference == "unrelaxed"]
    assert sorted(unrelaxed.runs) == outs[:2] and "relax_iterations" not in unrelaxed.label
