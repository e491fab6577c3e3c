"""The smoke compression end to end (build → LAMMPS → frames table → contact analysis),
unrelaxed and relaxed.

Each run takes about a minute on the project's 2-core machine, so they run once per module.
"""

from __future__ import annotations

import glob
import json
import math
import re
import shutil
import subprocess
import sys

import MDAnalysis as mda
import numpy as np
import pandas as pd
import pytest

from wadsim import deck as deckmod
from wadsim.build import build
from wadsim.datafile import MDANALYSIS_ATOM_STYLE
from wadsim.pipeline import frames_table, is_complete, run
from wadsim.report import LOAD_BEARING_TRANSMISSION
from wadsim.scene import Scene

pytestmark = [pytest.mark.lammps, pytest.mark.slow]

SMOKE = Scene.preset("smoke")


@pytest.fixture(scope="module")
def unrelaxed(smoke_run):
    return smoke_run, frames_table(smoke_run)


@pytest.fixture(scope="module")
def relaxed(tmp_path_factory):
    out = tmp_path_factory.mktemp("relaxed")
    run(out, SMOKE.with_settings(['reference="relaxed"']), quiet=True)
    return out, frames_table(out)


def _compression(table):
    return table[table["stage"].isin(["reference", "relaxed", "compression"])]


def test_stress_rises_with_density(unrelaxed):
    _, table = unrelaxed
    comp = table[table["stage"].isin(["reference", "compression"])]
    assert np.all(np.diff(comp["rho_d2"]) > 0)
    assert np.all(np.diff(comp["s_top"]) > 0)
    assert comp["s_top"].iloc[-1] > 0


def test_density_and_gap_are_consistent_with_the_box(unrelaxed):
    out, table = unrelaxed
    info = json.loads((out / "build.json").read_text())
    side = info["box"][0]
    # ρ = total fibre length / (L² h) exactly: both come from the same punch position.
    np.testing.assert_allclose(table["rho_d2"] * side**2 * table["gap"],
                               info["total_length"], rtol=1e-12)
    # Each frame is recorded at its scheduled gap (the ramp stops exactly there).
    np.testing.assert_allclose(table["gap"], [f["gap"] for f in info["frames"]], rtol=1e-12)
    ref = table[table["stage"] == "reference"]
    assert ref["rho_d2"].iloc[0] == pytest.approx(SMOKE.generation.reference_density,
                                                  rel=1e-12)


def test_settled_frames_are_quasi_static(unrelaxed):
    _, table = unrelaxed
    settled = table[table["settled"]]
    # The first load-bearing frame: the first whose bottom punch carries at least half of
    # the top punch's load (before it the wad is a loose pile that the top punch pushes
    # into; at ρ0 the bottom punch feels 1.5 % of it). Every frame past it must settle
    # (measured: the load-bearing frame itself ends its 60,000-step hold with the punch
    # forces 23 % apart, creeping at the onset of rigidity; all later ones settle).
    share = LOAD_BEARING_TRANSMISSION                  # 1/2, as `wadsim report` uses
    bearing = table[(table["s_top"] > 0) & (table["s_bottom"] >= share * table["s_top"])]
    past = table[table["frame"] > int(bearing["frame"].iloc[0])]
    assert len(past) >= 3 and past["settled"].all()
    tol = SMOKE.protocol.force_tolerance
    assert np.all(settled["force_mismatch"] <= tol + 1e-12)
    # Kinetic energy against the stored elastic energy (quasi-static ∫F dh): < 1 %.
    assert np.all(settled["ke"] < 0.01 * settled["elastic_energy"])


def test_snapshots_open_in_mdanalysis(unrelaxed):
    out, table = unrelaxed
    dumps = sorted(glob.glob(str(out / deckmod.FRAMES_DIR / "atoms.*.dump")))
    assert len(dumps) == len(table)
    u = mda.Universe(str(out / "wad.data"), dumps, format="LAMMPSDUMP",
                     atom_style=MDANALYSIS_ATOM_STYLE["bpm"])
    assert len(u.trajectory) == len(table)
    u.trajectory[-1]
    assert u.atoms.positions[:, 2].max() < table["gap"].iloc[-1]  # inside the punches
    contacts = sorted(glob.glob(str(out / deckmod.FRAMES_DIR / "contacts.*.dump")))
    assert len(contacts) == len(table)


def test_a_complete_run_is_not_run_again(unrelaxed):
    out, table = unrelaxed
    assert is_complete(out)
    stamp = (out / "log.lammps").stat().st_mtime
    again = run(out, quiet=True, analyse=False)
    assert (out / "log.lammps").stat().st_mtime == stamp
    assert again.equals(frames_table(out))


def test_relaxed_reference_carries_no_load(unrelaxed, relaxed):
    _, loaded = unrelaxed
    _, table = relaxed
    s_unrelaxed = loaded.loc[loaded["stage"] == "reference", "s_top"].iloc[0]
    s_relaxed = table.loc[table["stage"] == "relaxed", "s_top"].iloc[0]
    assert s_unrelaxed > 0
    assert abs(s_relaxed) < 0.01 * s_unrelaxed
    comp = table[table["stage"] == "compression"]
    assert np.all(np.diff(comp["s_top"]) > 0)
    # No contact carries load in the relaxed state (the paper's case (ii)): fibres still
    # touch, but their forces fall below the run's floor (1 % of the mean contact force
    # at the unrelaxed reference; measured: ~3000 times below it).
    out, _ = relaxed
    results = pd.read_csv(out / "results.csv").set_index("stage")
    assert results.loc["relaxed", "n_geom_contacts"] > 0
    assert results.loc["relaxed", "n_load_contacts"] == 0
    assert results.loc["reference", "n_load_contacts"] > 10
    assert np.isnan(results.loc["relaxed", "lc_over_d"])


#: The smoke preset made small (300 d of fibre, 12 d box, 5 frames): a few seconds a run.
TINY = SMOKE.with_settings(["box_side=12.0", "total_length=300.0", "punch_speed=0.02",
                            "relax_steps=3000", "compaction_relax_steps=3000", "n_frames=4",
                            "n_compaction_frames=1", "compaction_ratio=2.0"])


def test_the_same_deck_runs_under_mpiexec_and_repeats_on_as_many_ranks(tmp_path, mpiexec, lmp_exe):
    run(tmp_path / "serial", TINY, quiet=True)
    serial = frames_table(tmp_path / "serial")
    mpi_out = tmp_path / "mpi"
    # Frames, checkpoints and reloads, and the analysis with its check against LAMMPS'
    # pair dump (under MPI each pair must be listed once) all run on two ranks.
    run(mpi_out, TINY, lmp_command=f"{mpiexec} -n 2 {lmp_exe}", quiet=True)
    table = frames_table(mpi_out)
    grid = re.search(r"(\d+) by (\d+) by (\d+) MPI processor grid",
                     (mpi_out / "log.lammps").read_text())
    assert grid and math.prod(int(g) for g in grid.groups()) == 2
    np.testing.assert_allclose(table["gap"], serial["gap"], rtol=1e-12)
    # Two ranks reorder the force sums, so the contact dynamics take another path to
    # another nearby equilibrium: small networks like this differ by 15-25 % in S between
    # such runs (measured on the smoke preset), so only what MPI can break outright is
    # checked here (punch forces summed on one rank only, or contacts counted twice, are
    # factors of 2); tests/test_punch_energy.py compares ranks where the path is unique,
    # and the next test shows why it cannot be compared here.
    last = table["s_top"].iloc[-1] / serial["s_top"].iloc[-1]
    assert 0.5 < last < 2.0
    assert (mpi_out / "results.csv").is_file()
    # On the same number of ranks the decomposition and so the order of every sum are
    # the same: a second run repeats the first to the last bit.
    again = tmp_path / "mpi_again"
    run(again, TINY, lmp_command=f"{mpiexec} -n 2 {lmp_exe}", quiet=True, analyse=False)
    for name in (deckmod.FRAMES_FILE, deckmod.THERMO_FILE):
        assert (again / name).read_bytes() == (mpi_out / name).read_bytes()


def test_a_wad_path_is_not_unique_so_ranks_cannot_agree_within_2_percent(tmp_path):
    # Moving one bead by 1e-12 d, the size of the rounding differences two ranks make,
    # sends this serial run to other equilibria (snap-throughs of the sparse network), so
    # no decomposition can reproduce S(ρ) within 2 %: measured 24 % at the first
    # load-bearing frame and 4 % at the last.
    tables = []
    for name, shift in (("exact", 0.0), ("shifted", 1e-12)):
        out = tmp_path / name
        build(TINY, out)
        if shift:
            data = out / "wad.data"
            lines = data.read_text().splitlines()
            first = lines.index(next(ln for ln in lines if ln.startswith("Atoms"))) + 2
            fields = lines[first].split()            # id mol type diameter density x y z
            fields[5] = repr(float(fields[5]) + shift)
            lines[first] = " ".join(fields)
            data.write_text("\n".join(lines) + "\n")
        run(out, quiet=True, analyse=False)
        tables.append(frames_table(out))
    exact, shifted = tables
    np.testing.assert_allclose(shifted["gap"], exact["gap"], rtol=1e-12)
    loaded = exact["s_top"] > 0
    change = np.abs(shifted["s_top"][loaded] / exact["s_top"][loaded] - 1)
    assert change.max() > 0.02


def test_run_writes_results_checked_against_lammps(unrelaxed):
    out, table = unrelaxed
    from wadsim.analysis import RESULT_COLUMNS, open_run

    results = pd.read_csv(out / "results.csv")
    assert tuple(results.columns) == RESULT_COLUMNS
    assert results["step"].tolist() == table["step"].tolist()
    # Every frame's contacts were recomputed from the snapshot and matched LAMMPS' own
    # pair forces (pairs, forces to 1e-6, and the load-bearing crossings built from each).
    _, _, analysis = open_run(out)
    analysis.run()
    assert analysis.results.frames["lammps_checked"].all()
    assert analysis.results.frames["n_bead_contacts"].iloc[-1] > 0
    # Compression creates contacts: the last frame has more crossings than ρ0.
    ref = results[results["stage"] == "reference"].iloc[0]
    last = results.iloc[-1]
    assert last["n_geom_contacts"] > ref["n_geom_contacts"]
    assert last["n_load_contacts"] <= last["n_geom_contacts"]
    assert np.isfinite(last["lc_over_d"]) and last["lc_over_d"] > 0
    assert last["rho_lc_d"] == pytest.approx(last["rho_d2"] * last["lc_over_d"])
    segments = pd.read_csv(out / "segments.csv")
    load_last = segments[(segments["frame"] == last["frame"]) & (segments["network"] == "load")]
    assert len(load_last) == last["n_segments"]
    assert load_last["length"].mean() == pytest.approx(last["lc_over_d"])


def test_analysis_of_a_tampered_contact_dump_fails(unrelaxed, tmp_path):
    out, _ = unrelaxed
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    path = sorted((copy / deckmod.FRAMES_DIR).glob("contacts.*.dump"))[-1]
    lines = path.read_text().splitlines(keepends=True)
    fields = lines[9].split()
    fields[3] = repr(float(fields[3]) * 1.001)      # one force component off by 0.1 %
    lines[9] = " ".join(fields) + "\n"
    path.write_text("".join(lines))
    proc = subprocess.run([sys.executable, "-m", "wadsim", "analyze", str(copy), "--quiet"],
                          capture_output=True, text=True)
    assert proc.returncode == 1
    assert "contact forces differ from LAMMPS'" in proc.stderr
    assert "Traceback" not in proc.stderr
