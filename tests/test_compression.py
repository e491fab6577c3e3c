"""The smoke compression end to end (build → LAMMPS → frames table → contact analysis),
unrelaxed and relaxed.

Each run takes about a minute on the project's 2-core machine, so they run once per module.
"""

from __future__ import annotations

import glob
import math
import re
import shutil
import subprocess
import sys

import MDAnalysis as mda
import numpy as np
import pandas as pd
import pytest

from wadsim.lammps import deck as deckmod
from wadsim.protocol import compression
from wadsim.lammps.datafile import MDANALYSIS_ATOM_STYLE
from wadsim.rundir import RunDir
from wadsim import run
from wadsim.protocol.frames import LOAD_BEARING_TRANSMISSION
from wadsim.scene import Scene

pytestmark = [pytest.mark.lammps, pytest.mark.slow]

SMOKE = Scene.preset("smoke")


@pytest.fixture(scope="module")
def unrelaxed(smoke_run):
    return smoke_run, RunDir(smoke_run).frames()


@pytest.fixture(scope="module")
def relaxed(smoke_relaxed_run):
    return smoke_relaxed_run, RunDir(smoke_relaxed_run).frames()


def _compression(table):
    return table[table["stage"].isin(["reference", "relaxed", "compression"])]


def test_punch_stress_is_the_hertz_force_of_the_beads_it_touches(unrelaxed):
    """Each frame's S_top and S_bottom, recomputed from the atom snapshot alone: a bead at
    height z touches the top punch (at h) with overlap δ = z + d/2 − h and the bottom one
    with δ = d/2 − z, each pushing with the Hertz sphere–flat force (4/3)·E*·√(d/2)·δ^{3/2},
    E* = E_f/(2(1−ν²)) (both bodies of the fibre's material). The snapshot and the frames
    table are written at the same step; positions are printed to 17 digits, the punch
    force is summed from them in LAMMPS in another order, hence 1e-8."""
    from wadsim.lammps.dumps import read_atoms_dump

    out, table = unrelaxed
    run_dir = RunDir(out)
    area = run_dir.record().side ** 2
    nu = SMOKE.model.poisson_ratio
    k_hertz = 4.0 / 3.0 * 1.0 / (2 * (1 - nu**2)) * math.sqrt(0.5)
    for row in table.itertuples():
        z = read_atoms_dump(run_dir.snapshot("atoms", row.frame)).positions[:, 2]
        top = np.clip(z + 0.5 - row.h_over_d, 0.0, None)
        bottom = np.clip(0.5 - z, 0.0, None)
        assert np.sum(k_hertz * top**1.5) / area == pytest.approx(row.S_top_over_Ef, rel=1e-8)
        assert np.sum(k_hertz * bottom**1.5) / area == pytest.approx(row.S_bottom_over_Ef,
                                                                     rel=1e-8)
    comp = table[table["stage"].isin(["reference", "compression"])]
    assert np.all(np.diff(comp["rho_d2"]) > 0)
    assert comp["S_top_over_Ef"].iloc[-1] > 0


def test_density_and_gap_are_consistent_with_the_box(unrelaxed):
    out, table = unrelaxed
    record = RunDir(out).record()
    # ρ = total fibre length / (L² h) exactly: both come from the same punch position.
    np.testing.assert_allclose(table["rho_d2"] * record.side**2 * table["h_over_d"],
                               record.total_length, rtol=1e-12)
    # Each frame is recorded at its scheduled gap (the ramp stops exactly there).
    np.testing.assert_allclose(table["h_over_d"], [f.gap for f in record.frames], rtol=1e-12)
    ref = table[table["stage"] == "reference"]
    assert ref["rho_d2"].iloc[0] == pytest.approx(SMOKE.generation.reference_density,
                                                  rel=1e-12)


def test_settled_frames_are_quasi_static(unrelaxed):
    _, table = unrelaxed
    settled = table[table["settled"]]
    # The first load-bearing frame: the first whose bottom punch carries at least half of
    # the top punch's load (before it the wad is a loose pile that the top punch pushes
    # into). Near that onset a frictionless network creeps and its frames may not settle
    # within the preset's holds (the relaxation issue); every frame at twice the onset
    # density or above, a network that carries the load through, must.
    share = LOAD_BEARING_TRANSMISSION                  # 1/2, as `wadsim report` uses
    top, bottom = table["S_top_over_Ef"], table["S_bottom_over_Ef"]
    onset = table.loc[(top > 0) & (bottom >= share * top), "rho_d2"].iloc[0]
    far = table[table["rho_d2"] >= 2 * onset]
    assert len(far) >= 1 and far["settled"].all()
    tol = SMOKE.protocol.force_tolerance
    assert np.all(settled["force_mismatch"] <= tol + 1e-12)
    # Kinetic energy against the stored elastic energy (quasi-static ∫F dh): < 1 %.
    assert np.all(settled["ke_over_Efd3"] < 0.01 * settled["elastic_energy_over_Efd3"])


def test_snapshots_open_in_mdanalysis(unrelaxed):
    out, table = unrelaxed
    dumps = sorted(glob.glob(str(out / compression.FRAMES_DIR / "atoms.*.dump")))
    assert len(dumps) == len(table)
    u = mda.Universe(str(out / "wad.data"), dumps, format="LAMMPSDUMP",
                     atom_style=MDANALYSIS_ATOM_STYLE["bpm"])
    assert len(u.trajectory) == len(table)
    u.trajectory[-1]
    assert u.atoms.positions[:, 2].max() < table["h_over_d"].iloc[-1]  # inside the punches
    contacts = sorted(glob.glob(str(out / compression.FRAMES_DIR / "contacts.*.dump")))
    assert len(contacts) == len(table)


def test_a_complete_run_is_not_run_again(unrelaxed):
    out, table = unrelaxed
    assert RunDir(out).is_complete()
    stamp = (out / "log.lammps").stat().st_mtime
    again = run(out, quiet=True, analyse=False)
    assert (out / "log.lammps").stat().st_mtime == stamp
    assert again.equals(RunDir(out).frames())


def test_relaxed_reference_carries_no_load(unrelaxed, relaxed):
    _, loaded = unrelaxed
    _, table = relaxed
    s_unrelaxed = loaded.loc[loaded["stage"] == "reference", "S_top_over_Ef"].iloc[0]
    s_relaxed = table.loc[table["stage"] == "relaxed", "S_top_over_Ef"].iloc[0]
    assert s_unrelaxed > 0
    assert abs(s_relaxed) < 0.01 * s_unrelaxed
    comp = table[table["stage"] == "compression"]
    assert np.all(np.diff(comp["S_top_over_Ef"]) > 0)
    # No contact carries load in the relaxed state (the paper's case (ii)): fibres still
    # touch, but their forces fall below the run's floor (1 % of the mean contact force
    # at the unrelaxed reference; measured: ~3000 times below it).
    out, _ = relaxed
    results = pd.read_csv(out / "results.csv").set_index("stage")
    assert results.loc["relaxed", "n_geom_contacts"] > 0
    assert results.loc["relaxed", "n_load_contacts"] == 0
    assert results.loc["reference", "n_load_contacts"] > 10
    assert np.isnan(results.loc["relaxed", "lc_over_d"])
    # Each rest-shape reset's hold is tabulated; the last one ends where the relaxed
    # frame is recorded, in the same state.
    resets = pd.read_csv(out / "resets.csv")
    assert resets["reset"].tolist() == list(range(1, SMOKE.protocol.relax_iterations + 1))
    assert np.all(np.diff(resets["step"]) > 0)
    last, frame = resets.iloc[-1], table[table["stage"] == "relaxed"].iloc[0]
    assert last["step"] == frame["step"]
    assert last["S_top_over_Ef"] == pytest.approx(frame["S_top_over_Ef"], rel=1e-12, abs=1e-30)
    reference = table[table["stage"] == "reference"].iloc[0]["S_top_over_Ef"]
    assert last["stress_fraction"] == pytest.approx(
        max(abs(frame["S_top_over_Ef"]), abs(frame["S_bottom_over_Ef"])) / reference,
        rel=1e-9)


#: The smoke preset made small (300 d of fibre, 12 d box, 5 frames): a few seconds a run.
#: (The smoke wad's onset kept by name: a changed box would have it measured anew.)
TINY = SMOKE.with_settings(["box_side=12.0", "total_length=300.0", "onset_density=0.1308",
                            "punch_speed=0.02",
                            "relax_steps=3000", "compaction_relax_steps=3000", "n_frames=4",
                            "n_compaction_frames=1", "compaction_ratio=2.0"])


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """The TINY scene run once (build, LAMMPS on one rank, analysis) for the tests that
    compare other runs of it against it."""
    out = tmp_path_factory.mktemp("tiny") / "serial"
    run(out, TINY, quiet=True)
    return out


def _punch_stresses_from_snapshots(out):
    """S_top, S_bottom of every recorded frame recomputed from its atom snapshot: each bead
    within d/2 of a punch pushes with the Hertz law of a sphere of radius R = d/2 on a
    flat, F = (4/3)·E*·√R·δ^{3/2}, E* = E_f/(2(1 − ν²)) (E_f = 1, ν = 0.3), over L²."""
    from wadsim.lammps.dumps import read_atoms_dump

    run_dir = RunDir(out)
    side = run_dir.record().side
    k = 4 / 3 * (1 / (2 * (1 - 0.3**2))) * np.sqrt(0.5)
    top, bottom = [], []
    for row in run_dir.frames().itertuples():
        z = read_atoms_dump(run_dir.snapshot("atoms", row.frame)).positions[:, 2]
        top.append(np.sum(k * np.clip(z + 0.5 - row.h_over_d, 0, None) ** 1.5) / side**2)
        bottom.append(np.sum(k * np.clip(0.5 - z, 0, None) ** 1.5) / side**2)
    return np.array(top), np.array(bottom)


def test_the_same_deck_runs_under_mpiexec_and_repeats_on_as_many_ranks(tmp_path, mpiexec, lmp_exe,
                                                                     tiny_run):
    serial = RunDir(tiny_run).frames()
    mpi_out = tmp_path / "mpi"
    # Frames, checkpoints and reloads, and the analysis with its check against LAMMPS'
    # pair dump (under MPI each pair must be listed once) all run on two ranks.
    run(mpi_out, TINY, lmp_command=f"{mpiexec} -n 2 {lmp_exe}", quiet=True)
    table = RunDir(mpi_out).frames()
    log = (mpi_out / "log.lammps").read_text()
    grids = re.findall(r"(\d+) by (\d+) by (\d+) MPI processor grid", log)
    assert grids and all(math.prod(int(g) for g in grid) == 2 for grid in grids)
    # Columns at every reload: LAMMPS' own grid cuts z, the box keeps the generated height
    # and the punch squeezes the wad into its lower half, where one rank would own every
    # bead (2x the mean). The columns are balanced to 5 % at each read; what a frame's
    # ramp and hold move across the cut leaves the busier rank far below 2x.
    assert all(grid[2] == "1" for grid in grids)
    owned = re.findall(r"^Nlocal:\s+([\d.]+) ave\s+([\d.]+) max", log, re.M)
    assert owned and float(owned[-1][1]) < 1.5 * float(owned[-1][0])
    np.testing.assert_allclose(table["h_over_d"], serial["h_over_d"], rtol=1e-12)
    # Two ranks reorder the force sums, so the contact dynamics take another path to
    # another nearby equilibrium (S differs by 15-25 % between such runs of sparse
    # networks): what MPI can break outright is the sum over ranks. Each punch's stress
    # must be the Hertz force of the beads touching it in the frame's snapshot, on two
    # ranks as on one (a force summed on one rank only would miss the other's beads).
    for out, frames in ((tiny_run, serial), (mpi_out, table)):
        top, bottom = _punch_stresses_from_snapshots(out)
        assert top[-1] > 0 and bottom[-1] > 0
        np.testing.assert_allclose(frames["S_top_over_Ef"], top, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(frames["S_bottom_over_Ef"], bottom, rtol=1e-9, atol=1e-15)
    assert (mpi_out / "results.csv").is_file()
    # On the same number of ranks the decomposition and so the order of every sum are
    # the same: a second run repeats the first to the last bit.
    again = tmp_path / "mpi_again"
    run(again, TINY, lmp_command=f"{mpiexec} -n 2 {lmp_exe}", quiet=True, analyse=False)
    for name in (compression.FRAMES_FILE, deckmod.THERMO_FILE):
        assert (again / name).read_bytes() == (mpi_out / name).read_bytes()


def test_atom_snapshots_end_at_the_punch_and_carry_forces_on_request(tmp_path, tiny_run):
    from wadsim.lammps.dumps import read_atoms_dump

    plain, forced = tiny_run, tmp_path / "forces"
    run(forced, TINY.with_settings(["dump_forces=true"]), quiet=True, analyse=False)
    # Writing snapshots touches no state: the run is the same to the last bit.
    for name in (compression.FRAMES_FILE, deckmod.THERMO_FILE):
        assert (forced / name).read_bytes() == (plain / name).read_bytes()
    run_dir = RunDir(forced)
    area = run_dir.record().side ** 2
    for row in run_dir.frames().itertuples():
        snap = read_atoms_dump(run_dir.snapshot("atoms", row.frame))
        assert read_atoms_dump(RunDir(plain).snapshot("atoms", row.frame)).forces is None
        # The cell is the space between the punches (both written from v_gap at %.17g).
        assert snap.box[2, 0] == 0.0 and snap.box[2, 1] == row.h_over_d
        assert np.all(snap.positions[:, 2] < snap.box[2, 1])
        # Bonds and contacts between beads cancel in the sum of the net forces, and the
        # lateral walls push along x and y only: what is left along z is the bottom punch
        # pushing up minus the top one pushing down. The residual is the rounding of the
        # internal force sums (a few 1e-16 of each, over ~10^3 terms).
        scale = np.abs(snap.forces).sum() + (row.S_top_over_Ef + row.S_bottom_over_Ef) * area
        assert snap.forces[:, 2].sum() == pytest.approx(
            (row.S_bottom_over_Ef - row.S_top_over_Ef) * area, abs=1e-10 * scale + 1e-300)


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
    # l_c again from the crossings table alone: the load-bearing crossings' contact
    # points along each fibre, sorted; the gaps between neighbours are the segments (two
    # crossings at one bead make a gap of 0, counted as the analysis counts it).
    crossings = pd.read_csv(out / "crossings.csv")
    loaded = crossings[(crossings["frame"] == last["frame"]) & crossings["load_bearing"]]
    points = pd.concat([loaded[["fibre_a", "s_a_over_d"]].set_axis(["fibre", "s"], axis=1),
                        loaded[["fibre_b", "s_b_over_d"]].set_axis(["fibre", "s"], axis=1)])
    gaps = np.concatenate([np.diff(np.sort(g["s"].to_numpy()))
                           for _, g in points.groupby("fibre")])
    assert len(gaps) == last["n_segments"]
    assert gaps.mean() == pytest.approx(last["lc_over_d"], rel=1e-12)
    segments = pd.read_csv(out / "segments.csv")
    load_last = segments[(segments["frame"] == last["frame"]) & (segments["network"] == "load")]
    assert len(load_last) == last["n_segments"]
    assert load_last["length_over_d"].mean() == pytest.approx(last["lc_over_d"])


def test_analysis_of_a_tampered_contact_dump_fails(unrelaxed, tmp_path):
    out, _ = unrelaxed
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    path = sorted((copy / compression.FRAMES_DIR).glob("contacts.*.dump"))[-1]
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
