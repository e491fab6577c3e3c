"""The smoke compression end to end (build → LAMMPS → frames table), unrelaxed and relaxed.

Each run takes about a minute on the project's 2-core machine, so they run once per module.
"""

from __future__ import annotations

import glob
import json

import MDAnalysis as mda
import numpy as np
import pytest

from wadsim import deck as deckmod
from wadsim.datafile import MDANALYSIS_ATOM_STYLE
from wadsim.pipeline import frames_table, is_complete, run
from wadsim.scene import Scene

pytestmark = [pytest.mark.lammps, pytest.mark.slow]

SMOKE = Scene.preset("smoke")


@pytest.fixture(scope="module")
def unrelaxed(tmp_path_factory):
    out = tmp_path_factory.mktemp("unrelaxed")
    return out, run(out, SMOKE, quiet=True)


@pytest.fixture(scope="module")
def relaxed(tmp_path_factory):
    out = tmp_path_factory.mktemp("relaxed")
    return out, run(out, SMOKE.with_settings(['reference="relaxed"']), quiet=True)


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
    # The network carries load well by the end: the last two frames must have settled.
    assert settled["frame"].tolist()[-2:] == table["frame"].tolist()[-2:]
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
    again = run(out, quiet=True)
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


def test_the_same_deck_runs_under_mpiexec(unrelaxed, tmp_path, mpiexec, lmp_exe):
    out, serial = unrelaxed
    mpi_out = tmp_path / "mpi"
    table = run(mpi_out, SMOKE, lmp_command=f"{mpiexec} -n 2 {lmp_exe}", quiet=True)
    assert "MPI processor grid" in (mpi_out / "log.lammps").read_text()
    assert "by 2 MPI processor grid" in (mpi_out / "log.lammps").read_text() or \
        "2 by 1 by 1" in (mpi_out / "log.lammps").read_text()
    np.testing.assert_allclose(table["gap"], serial["gap"], rtol=1e-12)
    # Two ranks reorder the force sums, so the contact dynamics take another path to
    # another nearby equilibrium. Equivalent serial runs of this 48-fibre smoke network
    # already differ by ~15-20 % in S at the last frame (measured: it is far from the
    # quasi-static limit), so only what MPI can break outright is checked here: punch
    # forces summed on one rank only, or contacts counted twice, are factors of 2.
    last = table["s_top"].iloc[-1] / serial["s_top"].iloc[-1]
    assert 0.5 < last < 2.0
    assert np.all(np.diff(table.loc[table["stage"] != "compaction", "s_top"]) > 0)
