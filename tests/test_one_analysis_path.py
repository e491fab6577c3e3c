"""The API and the command line give the same numbers: one analysis path.

A user who opens a run with ``wadsim.open_run`` (the notebook's path) must see the
load-bearing crossings that ``wadsim analyze`` wrote to results.csv, on an unrelaxed run
and on a relaxed one, where the force floor from the reference frame decides which of the
relaxed frame's weak contacts count. The floor is raised to 10 % of the reference's mean
crossing force (default 1 %), a value at which it removes crossings in these small wads
(at 1 % it removes none here), so a path that dropped it could not pass.
"""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pandas as pd
import pytest

import wadsim
from wadsim.analysis import results_table, run_results
from wadsim.errors import PhysicsWarning

pytestmark = pytest.mark.lammps

#: The smoke preset made small (300 d of fibre, 12 d box): seconds a run.
TINY = wadsim.Scene.preset("smoke").with_settings([
    "box_side=12.0", "total_length=300.0", "onset_density=0.1308", "punch_speed=0.02",
    "relax_steps=3000",
    "compaction_relax_steps=3000", "n_frames=3", "n_compaction_frames=1",
    "compaction_ratio=2.0", "relax_iterations=1"])
FLOOR_FRACTION = 0.1


@pytest.fixture(scope="module", params=["unrelaxed", "relaxed"])
def analysed(request, tmp_path_factory):
    """A run analysed by the command line (results.csv, crossings.csv)."""
    out = tmp_path_factory.mktemp(request.param)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicsWarning)   # a tiny wad: frames unsettled
        wadsim.run(out, TINY.with_settings([f'reference="{request.param}"']), quiet=True,
                   analyse=False)
    proc = subprocess.run([sys.executable, "-m", "wadsim", "analyze", str(out), "--quiet",
                           "--floor-fraction", str(FLOOR_FRACTION)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return request.param, out


def test_open_run_gives_the_results_of_wadsim_analyze(analysed):
    reference, out = analysed
    universe, frames, analysis = wadsim.open_run(out, floor_fraction=FLOOR_FRACTION)
    analysis.run()
    res = analysis.results
    api = run_results(out, frames, analysis)
    cli = pd.read_csv(out / "results.csv")
    pd.testing.assert_frame_equal(api.reset_index(drop=True), cli, check_dtype=False,
                                  rtol=1e-12)
    # results_table is a join of what it is given and reads no file: without the check and
    # the onset, their columns are empty and every other column is results.csv's.
    joined = results_table(frames, analysis)
    checked = [c for c in joined.columns if "check" in c or "protocol" in c]
    assert joined[checked + ["rho_over_onset"]].isna().all().all()
    rest = [c for c in joined.columns if c not in checked + ["rho_over_onset"]]
    pd.testing.assert_frame_equal(joined[rest].reset_index(drop=True), cli[rest],
                                  check_dtype=False, rtol=1e-12)
    crossings = pd.read_csv(out / "crossings.csv")
    np.testing.assert_array_equal(res.crossings["load_bearing"].to_numpy(),
                                  crossings["load_bearing"].to_numpy())
    # The floor is the reference frame's mean crossing force times the fraction.
    ref = int(np.flatnonzero(frames["stage"] == "reference")[0])
    mean_ref = res.crossings.loc[res.crossings["frame"] == ref, "force_over_Efd2"].mean()
    assert res.force_floor == pytest.approx(FLOOR_FRACTION * mean_ref, rel=1e-12)


def test_the_floor_changes_the_network_so_the_identity_means_something(analysed):
    # Without the floor (the API's default before the paths were one) more crossings
    # count as load-bearing: a path that dropped it could not reproduce results.csv.
    _, out = analysed
    cli = pd.read_csv(out / "results.csv")
    _, _, no_floor = wadsim.open_run(out, floor_fraction=0.0)
    no_floor.run()
    unfloored = no_floor.results.frames["n_load_contacts"].to_numpy()
    assert np.all(cli["n_load_contacts"].to_numpy() <= unfloored)
    assert np.any(cli["n_load_contacts"].to_numpy() < unfloored)


def test_analyze_from_python_writes_what_the_cli_wrote(analysed, tmp_path):
    _, out = analysed
    cli = pd.read_csv(out / "results.csv")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PhysicsWarning)
        table = wadsim.analyze(out, floor_fraction=FLOOR_FRACTION)
    pd.testing.assert_frame_equal(table, cli, check_dtype=False, rtol=1e-12)
    # The physics caveats reach a Python user as warnings, as the CLI prints them.
    assert any(issubclass(w.category, PhysicsWarning) and "did not settle" in str(w.message)
               for w in caught)


def test_distributions_on_request_are_the_per_bead_nonaffinity(analysed):
    """``analyze --distributions`` writes each bead's nonaffinity per frame, whose mean is
    the frame's results.csv value; an analysis without it removes the file, so it never
    stands beside results of another analysis."""
    _, out = analysed
    proc = subprocess.run([sys.executable, "-m", "wadsim", "analyze", str(out), "--quiet",
                           "--floor-fraction", str(FLOOR_FRACTION), "--distributions"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    results = pd.read_csv(out / "results.csv").set_index("frame")
    dist = pd.read_csv(out / "nonaffinity.csv")
    n_beads = wadsim.open_run(out)[0].atoms.n_atoms
    assert (dist.groupby("frame").size() == n_beads).all()
    means = dist.groupby("frame")["nonaffinity"].mean()
    np.testing.assert_allclose(means.to_numpy(), results.loc[means.index, "nonaffinity"],
                               rtol=1e-9)
    wadsim.analyze(out, floor_fraction=FLOOR_FRACTION, warn=False)
    assert not (out / "nonaffinity.csv").exists()
