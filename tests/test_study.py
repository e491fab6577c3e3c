"""The reduced paper study: scripts/reproduce_paper.py end to end (6 small runs)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from wadsim.study.report import FIT_COLUMNS

pytestmark = [pytest.mark.lammps, pytest.mark.slow]

SCRIPT = Path(__file__).parent.parent / "scripts" / "reproduce_paper.py"
#: The smoke preset made small enough for nine runs in about a minute.
TINY = ["box_side=12.0", "total_length=300.0", "punch_speed=0.02", "relax_steps=3000",
        "compaction_relax_steps=3000", "n_frames=4", "n_compaction_frames=1",
        "compaction_ratio=2.0", "reference_density=0.1"]
#: The paper_loaded preset (ρ0 = 1.5 x an onset it does not give) made as small.
TINY_LOADED = ["persistence_length=5.0", "box_side=12.0", "total_length=300.0",
               "bead_spacing=1.0", "generation_density=0.05", "punch_speed=0.02",
               "relax_steps=3000", "timestep_fraction=0.1", "n_frames=3",
               "n_compaction_frames=0", "compaction_ratio=1.5", "protocol_check=false"]


def _study(out, *extra, preset="smoke", settings=TINY):
    args = [sys.executable, str(SCRIPT), "-o", str(out), "--preset", preset, "--quiet"]
    for setting in settings:
        args += ["--set", setting]
    return subprocess.run(args + list(extra), capture_output=True, text=True, timeout=900)


def test_reduced_study_gives_fits_with_uncertainties(tmp_path):
    # 3,000-step holds settle none of these frames (the report leaves unsettled frames
    # out by default): the pipeline, not the physics, is under test here.
    # Two realizations: intervals over realizations need two; the third seed the paper's
    # study has would only cost CI time here.
    proc = _study(tmp_path / "study", "--include-unsettled", "--archive", tmp_path / "kept",
                  "--share-reference", "--realizations", "2")
    assert proc.returncode == 0, proc.stderr
    kept, tmp_path = tmp_path / "kept", tmp_path / "study"
    # The relaxed runs at ρ0 began from their seed's unrelaxed reference (frames 0-1: one
    # compaction frame, then ρ0), and the archive says so; the 2ρ0 runs made their own.
    for k in (1, 2):
        shared = tmp_path / "relaxed_rho0" / f"seed{k}"
        source = json.loads((shared / "reference_from.json").read_text())
        assert source["source"] == os.path.join("..", "..", "unrelaxed_rho0", f"seed{k}")
        # The deck's own rows, bit for bit (frames.csv derives a relaxed run's energies
        # differently).
        rows = [[ln for ln in (run / "frames.dat").read_text().splitlines()
                 if not ln.startswith("#") and int(ln.split()[0]) <= 1]
                for run in (shared, tmp_path / "unrelaxed_rho0" / f"seed{k}")]
        assert len(rows[0]) == 2 and rows[0] == rows[1]
        assert (kept / "relaxed_rho0" / f"seed{k}" / "reference_from.json").is_file()
        assert not (tmp_path / "relaxed_2rho0" / f"seed{k}" / "reference_from.json").exists()
    fits = pd.read_csv(tmp_path / "report" / "fits.csv")
    assert tuple(fits.columns) == FIT_COLUMNS
    assert fits["case"].nunique() == 3                      # the paper's three cases
    assert set(fits["quantity"]) == {"lc", "S"}
    for (case, quantity, model), row in fits.groupby(["case", "quantity", "model"]):
        row = row[row["regime"] == "all"].iloc[0]
        value, lo, hi = (("slope", "slope_lo", "slope_hi") if quantity == "lc"
                         else ("n", "n_lo", "n_hi"))
        assert np.isfinite(row[value]), (case, quantity, model)
        assert row[lo] <= row[value] <= row[hi]
        if model == "n free" or quantity == "lc":
            assert row[hi] > row[lo]                         # a real interval
    # The l_c fit again, from the runs' own results tables: each frame's l_c is the mean
    # over the realizations, and the case's errors are one relative error for every
    # frame, so the weighted fit in log–log is the ordinary least-squares line.
    curves = pd.read_csv(tmp_path / "report" / "curves.csv")
    used = pd.read_csv(tmp_path / "report" / "runs.csv")
    for case, curve in curves.groupby("case"):
        folders = used[used["case"] == case]["run"]
        assert len(folders) == 2
        runs = [pd.read_csv(Path(f) / "results.csv").set_index("frame") for f in folders]
        # (a realization with no segment at a frame has no l_c there and is left out)
        mean = np.nanmean([r.loc[curve["frame"], "lc_over_d"].to_numpy() for r in runs], axis=0)
        np.testing.assert_allclose(curve["lc_over_d"], mean, rtol=1e-12)
        ok = np.isfinite(curve["lc_over_d"]) & (curve["lc_over_d"] > 0)
        slope = np.polyfit(np.log(curve["rho_d2"][ok]), np.log(curve["lc_over_d"][ok]), 1)[0]
        fit = fits[(fits["case"] == case) & (fits["quantity"] == "lc")
                   & (fits["regime"] == "all")]
        assert fit["slope"].to_numpy() == pytest.approx(slope, rel=1e-9), case
    # Resumable: run 3 (relaxed at ρ0, seed 2) is complete, so running it again does not
    # start LAMMPS.
    log = tmp_path / "relaxed_rho0" / "seed2" / "log.lammps"
    stamp = log.stat().st_mtime
    again = _study(tmp_path, "--task", "3", "--share-reference", "--realizations", "2")
    assert again.returncode == 0, again.stderr
    assert log.stat().st_mtime == stamp
    # The folder is that study's: another declaration (no shared reference) is refused
    # before anything runs, rather than relabelling its runs.
    other = _study(tmp_path, "--task", "3", "--realizations", "2")
    assert other.returncode == 2 and "holds another study" in other.stderr
    assert log.stat().st_mtime == stamp
    # Every run's tables were kept, and the report of the kept tables is the study's.
    runs = sorted(p.parent for p in kept.glob("*/seed*/results.csv"))
    assert sorted(str(p.relative_to(kept)) for p in runs) == \
        sorted(f"{case}/seed{k}" for case in ("unrelaxed_rho0", "relaxed_rho0",
                                              "relaxed_2rho0") for k in (1, 2))
    again = subprocess.run([sys.executable, "-m", "wadsim", "report", *map(str, runs),
                            "-o", str(kept / "report"), "--include-unsettled"],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert (kept / "report" / "fits.csv").read_text() == \
        (tmp_path / "report" / "fits.csv").read_text()


def test_a_shared_reference_needs_its_unrelaxed_run(tmp_path):
    """A relaxed run at ρ0 told to share the reference neither waits for an unrelaxed run
    that is not running nor makes its own: it says which task to run first."""
    proc = _study(tmp_path, "--task", "3", "--share-reference")
    assert proc.returncode == 2
    assert "unrelaxed_rho0/seed1 has not recorded its reference and is not running" in \
        proc.stderr, proc.stderr
    assert not (tmp_path / "relaxed_rho0" / "seed1" / "frames.dat").exists()
    # Tasks run in the order given; an index out of range is refused before any runs.
    proc = _study(tmp_path, "--task", "0", "9", "--share-reference")
    assert proc.returncode == 2 and "--task must be in [0, 8], got 9" in proc.stderr
    assert not (tmp_path / "unrelaxed_rho0").exists()


def test_a_study_from_the_onset_shares_the_largest_onset(tmp_path):
    """The onset the scene does not give is measured on every realization first; every
    run then starts at the same multiple of the largest, and says so in build.json."""
    onset = _study(tmp_path, "--onset-only", "--realizations", "2", "--cases",
                   "unrelaxed_rho0", preset="paper_loaded", settings=TINY_LOADED)
    assert onset.returncode == 0, onset.stderr
    table = pd.read_csv(tmp_path / "onset" / "onset.csv")
    assert table["seed"].tolist() == [1, 2] and table["onset_density"].notna().all()
    # Run 1 is unrelaxed, seed 2: it reads the scans rather than repeating them.
    stamp = (tmp_path / "onset" / "seed_2" / "log.lammps").stat().st_mtime
    run = _study(tmp_path, "--task", "1", "--realizations", "2", "--cases", "unrelaxed_rho0",
                 preset="paper_loaded", settings=TINY_LOADED)
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "onset" / "seed_2" / "log.lammps").stat().st_mtime == stamp
    record = json.loads((tmp_path / "unrelaxed_rho0" / "seed2" / "build.json").read_text())
    top = float(table["onset_density"].max())
    assert record["onset"] == {"density": top, "source": "given"}
    assert record["reference_density"] == pytest.approx(1.5 * top, rel=1e-12)
