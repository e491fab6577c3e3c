"""Punch forces and stored energy on a scene whose answer is known exactly.

One straight fibre lies on the bottom punch; the top punch presses it. Each bead touches
both punches with overlap δ = (d − h)/2 (by symmetry), so the punch force is the Hertz law
of n sphere–flat contacts and the stored energy is that of 2n contacts,
F = n·K·δ^{3/2}, E = 2n·(2/5)·K·δ^{5/2}, K = (4/3)·E*·√(d/2). Fibres store no bending energy.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pytest

from wadsim.builder import build
from wadsim.errors import InputError
from wadsim.model.hertz import effective_modulus
from wadsim.rundir import RunDir
from wadsim import run
from wadsim.scene import Scene
from wadsim.fibres.wad import Wad

pytestmark = pytest.mark.lammps

N_BEADS, SPACING, SIDE = 19, 0.5, 10.0
FIRST_CONTACT_GAP, REFERENCE_GAP, FINAL_GAP = 1.0, 0.98, 0.9


def _pressed_scene():
    x = 0.5 + np.arange(N_BEADS) * SPACING
    fibre = np.column_stack([x, np.full(N_BEADS, SIDE / 2), np.full(N_BEADS, 0.5)])
    wad = Wad.from_fibres([fibre], box=[SIDE, SIDE, 1.0], bead_spacing=SPACING)
    length = (N_BEADS - 1) * SPACING
    scene = Scene().with_settings([
        "persistence_length=10", f"box_side={SIDE}", f"total_length={length}",
        f"bead_spacing={SPACING}", f"reference_density={length / (SIDE**2 * REFERENCE_GAP)}",
        f"generation_density={length / (SIDE**2 * 1.3)}",
        f"compaction_ratio={REFERENCE_GAP / FINAL_GAP}", "n_frames=9", "n_compaction_frames=6",
        "punch_speed=0.001", "relax_steps=20000", "thermo_every=1000"])
    return scene, wad


@pytest.fixture(scope="module")
def pressed_fibre(tmp_path_factory):
    out = tmp_path_factory.mktemp("pressed")
    scene, wad = _pressed_scene()
    build(scene, out, wad=wad)
    run(out, quiet=True)
    return out


def _hertz():
    return 4.0 / 3.0 * effective_modulus(1.0, 0.3) * math.sqrt(0.5)


def test_punch_stress_is_the_hertz_law_of_the_pressed_beads(pressed_fibre):
    table = RunDir(pressed_fibre).frames()
    delta = np.clip((FIRST_CONTACT_GAP - table["h_over_d"]) / 2, 0, None)
    expected = N_BEADS * _hertz() * delta**1.5 / SIDE**2
    loaded = expected > 0
    assert loaded.sum() >= 8
    assert np.all(table.loc[~loaded, "S_top_over_Ef"] == 0)
    # Frames are held until the punch forces agree within 2 %, so each punch may be off
    # the equilibrium force by that much; the contact law itself is exact.
    np.testing.assert_allclose(table.loc[loaded, "S_top_over_Ef"], expected[loaded], rtol=0.02)
    np.testing.assert_allclose(table.loc[loaded, "S_bottom_over_Ef"], expected[loaded], rtol=0.02)


def test_stored_energy_is_the_quasi_static_punch_work(pressed_fibre):
    table = RunDir(pressed_fibre).frames()
    delta = (FIRST_CONTACT_GAP - table["h_over_d"].iloc[-1]) / 2
    exact = 2 * N_BEADS * 0.4 * _hertz() * delta**2.5
    # Trapezoidal ∫F dh over frames 0.01 d apart: for F ∝ δ^{3/2} the rule's error is
    # below 1 % of the total here (the interval where contact starts contributes most).
    assert table["elastic_energy_over_Efd3"].iloc[-1] == pytest.approx(exact, rel=0.02)


def test_a_lone_fibre_has_no_segments_and_says_so(pressed_fibre):
    # One fibre touches only the punches: no crossing in any frame, so l_c is undefined
    # (NaN in results.csv, never 0), while the stress is still reported.
    results = pd.read_csv(pressed_fibre / "results.csv")
    assert len(results) == len(RunDir(pressed_fibre).frames())
    assert (results["n_geom_contacts"] == 0).all() and (results["n_load_contacts"] == 0).all()
    assert results["lc_over_d"].isna().all() and results["lc_geom_over_d"].isna().all()
    assert results["S_top_over_Ef"].iloc[-1] > 0


def test_a_given_wad_must_fit_the_scene(tmp_path):
    fibre = np.column_stack([0.5 + np.arange(5) * 0.5, np.full(5, 2.0), np.full(5, 0.5)])
    wad = Wad.from_fibres([fibre], box=[6.0, 6.0, 1.0], bead_spacing=0.5)
    with pytest.raises(InputError, match="must match box_side"):
        build(Scene.preset("smoke"), tmp_path, wad=wad)


def test_mpi_ranks_give_the_same_stress_where_the_path_is_unique(pressed_fibre, tmp_path,
                                                                 mpiexec, lmp_exe):
    # On this scene the quasi-static path is unique (no contact between fibres, nothing
    # to buckle), so two MPI ranks must reproduce the serial stresses: the punch forces
    # are summed over both ranks' beads and the fibre's bonds cross the rank boundary.
    # Frames settle to 2 % force agreement, which bounds any difference.
    scene, wad = _pressed_scene()
    build(scene, tmp_path, wad=wad)
    run(tmp_path, lmp_command=f"{mpiexec} -n 2 {lmp_exe}", quiet=True, analyse=False)
    grid = re.search(r"(\d+) by (\d+) by (\d+) MPI processor grid",
                     (tmp_path / "log.lammps").read_text())
    assert grid and math.prod(int(g) for g in grid.groups()) == 2
    serial, mpi = RunDir(pressed_fibre).frames(), RunDir(tmp_path).frames()
    loaded = serial["S_top_over_Ef"] > 0
    assert loaded.sum() >= 8
    for column in ("S_top_over_Ef", "S_bottom_over_Ef"):
        np.testing.assert_allclose(mpi.loc[loaded, column], serial.loc[loaded, column],
                                   rtol=0.02)
