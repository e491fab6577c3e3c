"""The affine drive (``compaction_drive`` / ``compression_drive`` "affine"): its schedule,
its deck, and, in LAMMPS, that it squeezes a wad homogeneously where the punch does not."""

from __future__ import annotations

import numpy as np
import pytest

from wadsim import build, run
from wadsim.errors import InputError
from wadsim.lammps.dumps import read_atoms_dump
from wadsim.protocol import compression
from wadsim.protocol.parameters import (AFFINE_STRAIN_STEP, ProtocolParameters,
                                        affine_increments, schedule)
from wadsim.rundir import RunDir
from wadsim.scene import Scene


def test_affine_increments_bound_the_strain_and_keep_the_mean_speed():
    for gap_from, gap_to, steps in ((80.0, 75.0, 2500), (75.0, 15.0, 30000),
                                    (20.0, 19.99, 5), (10.0, 12.0, 1000)):
        n, each = affine_increments(gap_from, gap_to, steps)
        strain = abs(gap_from - gap_to) / n / min(gap_from, gap_to)
        assert strain <= AFFINE_STRAIN_STEP * (1 + 1e-12)
        # One increment fewer would exceed the bound: the ramp is not cut finer than needed.
        assert n == 1 or abs(gap_from - gap_to) / (n - 1) / min(gap_from, gap_to) \
            > AFFINE_STRAIN_STEP
        assert each >= 1
        # The mean speed is the punch's to within half a step per increment (rounding),
        # unless there are more increments than steps and each gets its one step.
        assert abs(n * each - steps) <= n / 2 or (each == 1 and steps < n)
    assert affine_increments(5.0, 5.0, 100) == (0, 0)


def test_schedule_drives_the_stages_as_the_keys_say():
    p = ProtocolParameters(n_frames=3, n_compaction_frames=2, compaction_ratio=2.0,
                           compaction_drive="affine")
    frames = schedule(total_length=1000.0, side=20.0, start_gap=60.0,
                      reference_density=0.05, protocol=p, timestep=0.05)
    assert [(f.stage, f.drive) for f in frames] == [
        ("compaction", "affine"), ("compaction", "affine"), ("reference", "affine"),
        ("compression", "punch"), ("compression", "punch")]
    for f in frames:
        assert (f.affine_increments > 0) == (f.drive == "affine")
        if f.drive == "affine":
            assert f.ramp_steps % f.affine_increments == 0
            assert 0 < f.affine_strain <= AFFINE_STRAIN_STEP * (1 + 1e-12)
        else:
            assert f.affine_strain == 0.0
    both = ProtocolParameters(n_frames=3, n_compaction_frames=0, compaction_ratio=2.0,
                              compaction_drive="affine", compression_drive="affine")
    assert {f.drive for f in schedule(1000.0, 20.0, 60.0, 0.05, both, 0.05)} == {"affine"}


def test_the_onset_scan_of_an_affine_scene_squeezes_every_frame():
    # The onset belongs to the way the reference is made, so the scan drives all its ramps
    # as the scene drives the wad to rho0; the scene's own compression keeps the punch.
    scene = Scene.preset("smoke").with_settings(['compaction_drive="affine"'])
    assert scene.protocol.compression_drive == "punch"
    assert scene.onset_scan().protocol.compression_drive == "affine"
    assert Scene.preset("smoke").onset_scan().protocol.compression_drive == "punch"


def test_a_drive_must_be_named():
    with pytest.raises(InputError, match="compaction_drive"):
        ProtocolParameters(compaction_drive="squeeze")
    with pytest.raises(InputError, match="compression_drive"):
        Scene.preset("smoke").with_settings(["compression_drive=1"])


def test_the_affine_ramp_moves_beads_and_punch_together():
    p = ProtocolParameters(n_frames=2, n_compaction_frames=0, compaction_ratio=2.0,
                           compaction_drive="affine")
    ref = schedule(1000.0, 20.0, 60.0, 0.05, p, 0.05)[0]
    text = "\n".join(compression.drive_lines(ref, 0.01, 0.05))
    step = ref.ramp_distance / ref.affine_increments
    assert f"loop {ref.affine_increments}" in text
    assert f"displace_atoms all ramp z 0.0 {-step:.17g} z 0.0 $(v_gap:%.17g) units box" \
        in text
    assert f"variable top_dz equal -${{wadsim_affine_k}}*({step:.17g})" in text
    # The energy account runs at the ramp's mean speed and stops with it.
    mean = ref.ramp_distance / (ref.ramp_steps * 0.05)
    assert text.index(f"variable punch_speed equal {mean:.17g}") < text.index("loop")
    assert text.rstrip().endswith("variable punch_speed equal 0.0")
    # The punch drive writes none of it.
    punched = schedule(1000.0, 20.0, 60.0, 0.05, ProtocolParameters(
        n_frames=2, n_compaction_frames=0, compaction_ratio=2.0), 0.05)[0]
    assert "displace_atoms" not in "\n".join(compression.drive_lines(punched, 0.01, 0.05))


def test_the_punch_drive_deck_is_unchanged_by_the_keys():
    smoke = Scene.preset("smoke")
    explicit = smoke.with_settings(['compaction_drive="punch"', 'compression_drive="punch"'])
    assert smoke.protocol == explicit.protocol


# A loose wad of a few fibres: 120 d of fibre in a 12 d box, generated 83 d high and
# squeezed by 9 %, at a density far below any contact between fibres. Viscous relaxation
# drags each bead against its own velocity, so a free fibre's momentum stays zero (Cundall
# damping acts against each bead's force and moved the centres by up to 0.02 d here).
LOOSE = Scene.from_mapping(dict(
    persistence_length=6.0, box_side=12.0, total_length=120.0, bead_spacing=1.0,
    generation_density=0.01, reference_density=0.011, n_compaction_frames=0, n_frames=2,
    compaction_ratio=1.05, relax_steps=400, punch_speed=0.01, relaxation="viscous",
    seed=2))


@pytest.mark.lammps
@pytest.mark.filterwarnings("ignore::wadsim.errors.PhysicsWarning")   # a pile, on purpose
def test_an_affine_squeeze_moves_every_fibre_as_its_height_says_and_the_punch_does_not(
        tmp_path):
    """A fibre that touches nothing keeps its shape (the squeeze's bending relaxes) and its
    centre of mass moves as the squeeze moves its own height, z → z·h1/h0: the drive is
    linear in z and viscous relaxation conserves momentum. Fibres that the punches reach are left
    out: a fibre keeps its size while the gap shrinks, so the top punch comes down onto
    the highest ones and the lowest are pressed into the bottom punch. Pushed by the
    punch instead, a fibre below its reach does not move at all."""
    moved = {}
    for drive in ("affine", "punch"):
        out = tmp_path / drive
        run(out, LOOSE.with_settings([f'compaction_drive="{drive}"']), quiet=True,
            analyse=False)
        wad = np.load(out / "wad.npz")
        ref = RunDir(out).frames().iloc[0]
        assert ref["stage"] == "reference"
        end = read_atoms_dump(out / "frames" / "atoms.0000.dump").positions[:, 2]
        moved[drive] = (wad["fibre_id"], wad["positions"][:, 2], end, ref["h_over_d"],
                        RunDir(out).record().top_start)
    fibre, start, end, h1, h0 = moved["affine"]
    ids = np.unique(fibre)
    per_fibre = lambda f, z: np.array([f(z[fibre == i]) for i in ids])   # noqa: E731
    centre = per_fibre(np.mean, start)
    shift = centre * (h1 / h0 - 1.0)
    # Clear of both punches by 0.05 d all along, had it moved rigidly with its centre.
    free = (per_fibre(np.min, start) + shift > 0.55) & \
        (per_fibre(np.max, start) + shift < h1 - 0.55)
    assert free.sum() >= 3 and not free.all()
    # Rounding of 1e-16 per increment over some hundred increments; positions are
    # written to 17 digits.
    np.testing.assert_allclose(per_fibre(np.mean, end)[free], centre[free] * h1 / h0,
                               rtol=0, atol=1e-9)
    fibre, start, end, h1, h0 = moved["punch"]
    below = per_fibre(np.max, start) + 0.5 < h1
    assert below.any() and not below.all()
    np.testing.assert_allclose(per_fibre(np.mean, end)[below],
                               per_fibre(np.mean, start)[below], rtol=0, atol=1e-9)


# The tests' tiny wad (300 d of fibre in a 12 d box), squeezed affinely all the way.
TINY_AFFINE = Scene.preset("smoke").with_settings([
    "box_side=12.0", "total_length=300.0", "onset_density=0.1308", "punch_speed=0.02",
    "relax_steps=3000",
    "compaction_relax_steps=3000", "n_frames=4", "n_compaction_frames=1",
    "compaction_ratio=2.0", 'compaction_drive="affine"', 'compression_drive="affine"'])


@pytest.mark.lammps
@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::wadsim.errors.PhysicsWarning")
def test_an_affine_run_stopped_and_resumed_repeats_the_uninterrupted_one(tmp_path):
    # Affine ramps after a checkpoint start from a restart file (LAMMPS then needs a run
    # before displace_atoms); a resumed run starts from one, and must go the same way.
    from conftest import stop_after_checkpoint

    from wadsim.lammps import deck as deckmod

    whole, stopped = tmp_path / "whole", tmp_path / "stopped"
    run(whole, TINY_AFFINE, quiet=True, analyse=False)
    assert RunDir(whole).frames()["S_top_over_Ef"].iloc[-1] > 0   # squeezed into contact
    build(TINY_AFFINE, stopped)
    stop_after_checkpoint(stopped, 2)
    run(stopped, quiet=True, analyse=False)
    for name in (compression.FRAMES_FILE, deckmod.THERMO_FILE):
        assert (stopped / name).read_bytes() == (whole / name).read_bytes(), name
