"""The MDAnalysis analysis class on hand-made frames: a Universe from a data file and
dumps, known crossings and segments per frame, and the LAMMPS cross-check's failures."""

from __future__ import annotations

import math

import MDAnalysis as mda
import numpy as np
import pytest

from wadsim.analysis import LoadBearingContacts
from wadsim.model.beadpairs import near_pairs
from wadsim.model.hertz import ContactLaw
from wadsim.lammps.datafile import MDANALYSIS_ATOM_STYLE, write_data
from wadsim.lammps.dumps import (PAIR_COLUMNS, read_atoms_dump, read_pairs_dump,
                                 write_atoms_dump)
from wadsim.errors import ConsistencyError, FileFormatError
from wadsim.model.calibration import calibrate
from wadsim.fibres.wad import Wad

B = 0.5
SIDE = 40.0
COEFFS = calibrate(B)
LAW = ContactLaw.from_coefficients(COEFFS)


def _frames():
    """Fibre 0 along x (40 d); fibres 1-3 along y crossing it at x = 5, 12, 30 with a bead
    on each crossing point, 0.98 d above (frame 0); in frame 1 fibre 2 is lifted clear."""
    base = np.column_stack([np.arange(81) * B, np.full(81, 20.0), np.full(81, 5.0)])
    crossers = [np.column_stack([np.full(41, x), 10 + np.arange(41) * B, np.full(41, 5.98)])
                for x in (5.0, 12.0, 30.0)]
    first = np.concatenate([base, *crossers])
    second = first.copy()
    second[81 + 41:81 + 82, 2] += 1.0
    return Wad.from_fibres([base, *crossers], box=[SIDE, SIDE, 12.0], bead_spacing=B), \
        [first, second]


def _write_pairs_dump(path, step, positions, fibre_id, contour, scale=1.0, drop=0):
    """A contacts dump in LAMMPS' format (patom1 patom2 dist fx fy fz), optionally with
    forces scaled or pairs dropped, to exercise the cross-check."""
    pairs, contact = near_pairs(positions, fibre_id, contour, B)
    i, j = pairs.i[contact][drop:], pairs.j[contact][drop:]
    f = LAW.forces(positions, i, j) * scale
    r = np.linalg.norm(positions[i] - positions[j], axis=1)
    rows = "".join(f"{b + 1} {a + 1} {d:.17g} {-x:.17g} {-y:.17g} {-z:.17g}\n"
                   for a, b, d, (x, y, z) in zip(i, j, r, f))   # LAMMPS may list j first
    path.write_text(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ENTRIES\n{len(i)}\n"
                    "ITEM: BOX BOUNDS ff ff ff\n0 40\n0 40\n0 12\n"
                    f"ITEM: ENTRIES {' '.join(PAIR_COLUMNS)}\n" + rows)
    return path


@pytest.fixture
def hand_run(tmp_path):
    wad, frames = _frames()
    write_data(tmp_path / "wad.data", wad, COEFFS, box_lo=[0, 0, 0], box_hi=[SIDE, SIDE, 12])
    box = np.array([[0, SIDE], [0, SIDE], [0, 12.0]])
    dumps = [write_atoms_dump(tmp_path / f"atoms.{k:04d}.dump", 100 * (k + 1), pos,
                              wad.fibre_id + 1, box) for k, pos in enumerate(frames)]
    u = mda.Universe(str(tmp_path / "wad.data"), [str(p) for p in dumps], format="LAMMPSDUMP",
                     atom_style=MDANALYSIS_ATOM_STYLE["bpm"], dt=COEFFS.timestep)
    return tmp_path, wad, frames, u


def test_known_crossings_and_segments_per_frame(hand_run):
    tmp, wad, frames, u = hand_run
    pair_dumps = [_write_pairs_dump(tmp / f"contacts.{k}.dump", 100 * (k + 1), pos,
                                    wad.fibre_id, wad.contour) for k, pos in enumerate(frames)]
    ana = LoadBearingContacts(u.atoms, wad.contour, LAW, B, pair_dumps=pair_dumps).run()
    res = ana.results.frames
    assert res["step"].tolist() == [100, 200]
    assert res["lammps_checked"].all()
    assert res["n_geom_contacts"].tolist() == [3, 2]
    assert res["n_load_contacts"].tolist() == [3, 2]
    # Frame 0: segments 7 and 18 on fibre 0. Frame 1: crossings at 5 and 30 only.
    assert res["lc_over_d"].tolist() == pytest.approx([12.5, 25.0], abs=1e-9)
    assert res["lc_count_over_d"].iloc[0] == pytest.approx(wad.total_length / 6)
    seg = ana.results.segments
    load0 = seg[(seg["frame"] == 0) & (seg["network"] == "load")]
    assert load0["length_over_d"].tolist() == pytest.approx([7.0, 18.0], abs=1e-9)
    assert res["n_dangling"].tolist() == [8, 6]
    cross = ana.results.crossings
    assert cross.loc[cross["frame"] == 0, "s_a_over_d"].tolist() == pytest.approx([5, 12, 30],
                                                                            abs=1e-9)
    # The three crossings press equally (same overlap 0.02 d at one bead pair each).
    f = cross.loc[cross["frame"] == 0, "force_over_Efd2"].to_numpy()
    np.testing.assert_allclose(f, LAW.magnitude(np.array([0.98]))[0], rtol=1e-12)


def test_a_selection_of_frames_is_checked_against_its_own_dumps(hand_run):
    # Regression: the contact dump must be the trajectory frame's, not the n-th analysed.
    tmp, wad, frames, u = hand_run
    pair_dumps = [_write_pairs_dump(tmp / f"contacts.{k}.dump", 100 * (k + 1), pos,
                                    wad.fibre_id, wad.contour) for k, pos in enumerate(frames)]
    ana = LoadBearingContacts(u.atoms, wad.contour, LAW, B, pair_dumps=pair_dumps)
    ana.run(frames=[1])
    assert ana.results.frames["step"].tolist() == [200]
    assert ana.results.frames["lammps_checked"].all()


def test_a_force_floor_leaves_weak_networks_without_load(hand_run):
    tmp, wad, frames, u = hand_run
    f = LAW.magnitude(np.array([0.98]))[0]      # every crossing's force in frame 0
    for floor, expected in ((0.5 * f, [3, 2]), (2 * f, [0, 0])):
        res = LoadBearingContacts(u.atoms, wad.contour, LAW, B, force_floor=floor,
                                  exponential_samples=0).run().results.frames
        assert res["n_load_contacts"].tolist() == expected
        assert res["n_geom_contacts"].tolist() == [3, 2]
    assert np.isnan(res["lc_over_d"]).all()      # no load-bearing crossing: NaN, not 0


def test_full_precision_reads_the_dump_in_float64(hand_run):
    tmp, wad, frames, u = hand_run
    snap = read_atoms_dump(tmp / "atoms.0000.dump")
    np.testing.assert_array_equal(snap.positions, frames[0])
    assert u.atoms.positions.dtype == np.float32   # why the analysis reads it again


@pytest.mark.parametrize("tamper, message", [
    (dict(scale=1 + 1e-5), "contact forces differ"),
    (dict(drop=1), "only in the snapshot"),
])
def test_a_mismatch_with_lammps_is_an_error(hand_run, tamper, message):
    tmp, wad, frames, u = hand_run
    pair_dumps = [_write_pairs_dump(tmp / f"contacts.{k}.dump", 100 * (k + 1), pos,
                                    wad.fibre_id, wad.contour, **(tamper if k == 1 else {}))
                  for k, pos in enumerate(frames)]
    with pytest.raises(ConsistencyError, match=message):
        LoadBearingContacts(u.atoms, wad.contour, LAW, B, pair_dumps=pair_dumps).run()


def test_a_contact_dump_of_another_step_is_an_error(hand_run):
    tmp, wad, frames, u = hand_run
    pair_dumps = [_write_pairs_dump(tmp / f"contacts.{k}.dump", 999, pos, wad.fibre_id,
                                    wad.contour) for k, pos in enumerate(frames)]
    with pytest.raises(ConsistencyError, match="step 999"):
        LoadBearingContacts(u.atoms, wad.contour, LAW, B, pair_dumps=pair_dumps).run()


def test_pairs_dump_is_canonicalised(hand_run):
    tmp, wad, frames, _ = hand_run
    path = _write_pairs_dump(tmp / "c.dump", 5, frames[0], wad.fibre_id, wad.contour)
    pairs = read_pairs_dump(path)
    assert np.all(pairs.i < pairs.j)
    # Written with j first and the force on j: read back as the force on i.
    np.testing.assert_allclose(pairs.force, LAW.forces(frames[0], pairs.i, pairs.j),
                               rtol=1e-15)


def test_truncated_dumps_are_reported_with_their_name(tmp_path, hand_run):
    tmp, *_ = hand_run
    text = (tmp / "atoms.0000.dump").read_text().splitlines(keepends=True)
    (tmp_path / "cut.dump").write_text("".join(text[:-3]))
    with pytest.raises(FileFormatError, match="cut.dump.*truncated"):
        read_atoms_dump(tmp_path / "cut.dump")
    (tmp_path / "head.dump").write_text("".join(text[:4]))
    with pytest.raises(FileFormatError, match="head.dump.*truncated"):
        read_atoms_dump(tmp_path / "head.dump")


def test_in_memory_universe_needs_full_precision_off(hand_run):
    _, wad, frames, _ = hand_run
    u = mda.Universe(str(hand_run[0] / "wad.data"), atom_style=MDANALYSIS_ATOM_STYLE["bpm"])
    u.load_new(np.stack(frames).astype(np.float32))
    ana = LoadBearingContacts(u.atoms, wad.contour, LAW, B, full_precision=False).run()
    # float32 positions (here exact multiples of 1/2^k up to ~6e-8 d) find the same
    # crossings; only the force precision differs.
    assert ana.results.frames["n_geom_contacts"].tolist() == [3, 2]
    assert not math.isnan(ana.results.frames["lc_over_d"].iloc[0])
