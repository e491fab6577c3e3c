"""The reduced paper study: scripts/reproduce_paper.py end to end (9 small runs, ~1 min)."""

from __future__ import annotations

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
        "compaction_ratio=2.0"]


def _study(out, *extra):
    args = [sys.executable, str(SCRIPT), "-o", str(out), "--preset", "smoke", "--quiet"]
    for setting in TINY:
        args += ["--set", setting]
    return subprocess.run(args + list(extra), capture_output=True, text=True, timeout=900)


def test_reduced_study_gives_fits_with_uncertainties(tmp_path):
    proc = _study(tmp_path)
    assert proc.returncode == 0, proc.stderr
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
    # Resumable: run 4 (relaxed at ρ0, seed 2) is complete, so running it again does not
    # start LAMMPS.
    log = tmp_path / "relaxed_rho0" / "seed2" / "log.lammps"
    stamp = log.stat().st_mtime
    again = _study(tmp_path, "--task", "4")
    assert again.returncode == 0, again.stderr
    assert log.stat().st_mtime == stamp
