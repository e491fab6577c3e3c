"""scripts/analyze_partial.py: a stopped run's recorded frames analysed as the finished
run's are (the same frames give the same numbers)."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import pandas as pd
import pytest

from wadsim import run
from wadsim.builder import build
from wadsim.errors import PhysicsWarning
from wadsim.scene import Scene

pytestmark = [pytest.mark.lammps, pytest.mark.slow]

SCRIPT = Path(__file__).parent.parent / "scripts" / "analyze_partial.py"
TINY = Scene.preset("smoke").with_settings([
    "box_side=12.0", "total_length=300.0", "onset_density=0.1308", "punch_speed=0.02",
    "relax_steps=3000", "compaction_relax_steps=3000", "n_frames=4", "n_compaction_frames=1",
    "compaction_ratio=2.0", "protocol_check=false"])


def test_a_stopped_run_is_analysed_as_far_as_it_got(tmp_path):
    from conftest import stop_after_checkpoint

    whole = tmp_path / "whole"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicsWarning)     # a tiny wad: frames unsettled
        run(whole, TINY, quiet=True)
    stopped = tmp_path / "stopped"
    build(TINY, stopped)
    stop_after_checkpoint(stopped, 2)
    out = tmp_path / "partial.csv"
    proc = subprocess.run([sys.executable, str(SCRIPT), str(stopped), "-o", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    partial = pd.read_csv(out)
    full = pd.read_csv(whole / "results.csv").set_index("frame").loc[partial["frame"]]
    assert len(partial) >= 3                                  # up to frame 2 at least
    for column in ("rho_d2", "S_top_over_Ef", "lc_over_d", "n_load_contacts"):
        pd.testing.assert_series_equal(partial[column].reset_index(drop=True),
                                       full[column].reset_index(drop=True),
                                       check_names=False, rtol=1e-12)
    assert partial["lammps_checked"].all()
    assert not (stopped / "results.csv").exists()             # nothing written there
