"""Runs that go wrong are stopped and explained: fibres driven through each other, energy
from nowhere, scenes at the extremes."""

from __future__ import annotations

import numpy as np
import pytest

from test_punch_energy import _pressed_scene
from wadsim.lammps import deck as deckmod
from wadsim.builder import build
from wadsim.lammps.datafile import write_data
from wadsim.errors import LammpsRunError
from wadsim.model.calibration import calibrate
from wadsim.lammps.runner import run_deck
from wadsim.fibres.wad import Wad

pytestmark = pytest.mark.lammps

B = 0.5
COEFFS = calibrate(B)


LIMIT = deckmod.max_overlap(B)
N_BEADS = 11   # short fibres: 5 d, nearly rigid, so a fast one cannot drape over the other


def collision_deck(tmp_path, speed: float, guard: bool = True) -> deckmod.Deck:
    """Fibre 2 (along y) falls at ``speed`` onto fibre 1 (along x), 1.5 d below it; their
    middle beads are above each other."""
    n = N_BEADS
    a = np.column_stack([12.5 + np.arange(n) * B, np.full(n, 15.0), np.full(n, 10.0)])
    b = np.column_stack([np.full(n, 15.0), 12.5 + np.arange(n) * B, np.full(n, 11.5)])
    wad = Wad.from_fibres([a, b], box=[30.0, 30.0, 20.0], bead_spacing=B)
    write_data(tmp_path / "wad.data", wad, COEFFS, box_lo=[0, 0, 0], box_hi=[30, 30, 20])
    deck = deckmod.Deck("test: collision")
    deck.add("model", deckmod.model_lines(COEFFS, "wad.data"))
    deck.add("integrator", deckmod.integrator_lines(COEFFS))
    deck.add("motion", ["group falling molecule 2", f"velocity falling set 0 0 {-speed}"])
    deck.add("output", deckmod.thermo_lines(10))
    deck.add("guards", deckmod.guard_lines(10) +
             (deckmod.overlap_guard_lines(LIMIT, deckmod.overlap_force_limit(COEFFS, LIMIT))
              if guard else []))
    # Long enough for the falling fibre to travel 4 d at 1 d per time unit.
    deck.run(int(4.0 / COEFFS.timestep))
    deck.add("heights", ["write_dump all custom final.dump id z modify sort id"])
    deck.add("end", deckmod.end_lines())
    return deck


def _height_above(path):
    """z of fibre 2's middle bead above fibre 1's: negative once it has passed through."""
    z = np.loadtxt(path, skiprows=9)[:, 1]
    mid = N_BEADS // 2
    return z[N_BEADS + mid] - z[mid]


def test_without_the_guard_the_fast_fibre_passes_through_silently(tmp_path):
    # The scenario is a real pass-through: unguarded, LAMMPS reports nothing and the
    # falling fibre ends up below the other one.
    run_deck(collision_deck(tmp_path, speed=1.5, guard=False), tmp_path, quiet=True)
    assert _height_above(tmp_path / "final.dump") < -0.5


def test_fibres_driven_through_each_other_stop_the_run(tmp_path):
    with pytest.raises(LammpsRunError, match="passing through each other") as err:
        run_deck(collision_deck(tmp_path, speed=1.5), tmp_path, quiet=True)
    assert deckmod.OVERLAP_FIX in err.value.error_line


def test_a_gentle_collision_bounces_within_the_overlap_limit(tmp_path):
    # At 0.02 d per time unit the contact stops the fibre at an overlap of ~0.04 d.
    result = run_deck(collision_deck(tmp_path, speed=0.02), tmp_path, quiet=True)
    assert np.isfinite(result.thermo["ke"]).all()
    assert _height_above(tmp_path / "final.dump") > 0.9     # bounced, still above


def test_the_overlap_limit_is_half_what_a_pass_through_needs():
    # d − b/√2 is the least overlap at which two centrelines can cross (wadsim.deck).
    assert deckmod.max_overlap(1.0) == pytest.approx(0.5 * (1 - 1 / np.sqrt(2)))
    assert deckmod.max_overlap(0.5) == pytest.approx(0.5 * (1 - 0.5 / np.sqrt(2)))


@pytest.mark.slow
@pytest.mark.parametrize("setting, cause", [
    # dt = 0.9 b is past the bpm chain's stability limit (~0.6 b, `wadsim verify`).
    ("timestep=0.9", "timestep"),
    # The punch moves 0.1 d per step: beads cannot get out of its way.
    ("punch_speed=1.0", "punch_speed"),
])
def test_a_scene_pushed_past_its_limits_stops_with_the_knob_to_change(tmp_path, setting,
                                                                     cause):
    from wadsim.rundir import RunDir
    from wadsim import run
    from wadsim.scene import Scene

    with pytest.raises(LammpsRunError, match="the run blew up") as err:
        run(tmp_path, Scene.preset("smoke").with_settings([setting]), quiet=True)
    assert cause in str(err.value)
    assert not RunDir(tmp_path).is_complete()
    assert not (tmp_path / "results.csv").exists()   # nothing analysed as if it were good


#: A small fast variant of the smoke scene (300 d of fibre in a 12 d box, 4 frames), from
#: ρ0·d² = 0.1 as the extremes below were measured.
EXTREME_BASE = ["box_side=12.0", "total_length=300.0", "punch_speed=0.02",
                "relax_steps=3000", "compaction_relax_steps=3000", "n_frames=3",
                "n_compaction_frames=1", "reference_density=0.1"]


#: The knobs a blow-up message may name (wadsim.lammps.runner._HALT_REASONS).
KNOBS = ("timestep", "punch_speed", "contact_modulus_scale", "loading rate")


@pytest.mark.slow
@pytest.mark.parametrize("setting", [
    "persistence_length=2.0",                      # very crimped
    "persistence_length=1000.0",                   # straight across the box
    "bead_spacing=0.3",                            # the allowed range's ends
    "bead_spacing=1.0",
    "contact_modulus_scale=100.0",                 # contacts far stiffer than bending
    "contact_modulus_scale=0.01",                  # contacts far softer
    "compaction_ratio=6.0",                        # to volume fraction 0.47
    # To ρ/ρ0 = 20 and 40 from ρ0·d² = 0.02 and 0.01 (to volume fraction 0.31).
    "reference_density=0.02 generation_density=0.01 compaction_ratio=20.0",
    "reference_density=0.01 generation_density=0.005 compaction_ratio=40.0",
])
def test_extreme_scenes_complete_or_stop_with_the_knob_to_change(tmp_path, setting):
    # Whichever way a scene at the extremes goes, it goes one of two honest ways: it runs
    # to the end with every frame finite, recorded and flagged for quasi-staticity (and
    # a warning naming the frames that are not), or it stops with the cause and a knob,
    # leaving nothing analysed as if it were good.
    import warnings

    import pandas as pd

    from wadsim import run
    from wadsim.errors import PhysicsWarning
    from wadsim.protocol.frames import unsettled_warning
    from wadsim.rundir import RunDir
    from wadsim.scene import Scene

    scene = Scene.preset("smoke").with_settings(EXTREME_BASE + setting.split())
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", PhysicsWarning)
            run(tmp_path, scene, quiet=True)
    except LammpsRunError as err:
        assert "the run blew up" in str(err)
        assert any(knob in str(err) for knob in KNOBS), str(err)
        assert not RunDir(tmp_path).is_complete()
        assert not (tmp_path / "results.csv").exists()
        return
    assert RunDir(tmp_path).is_complete()
    results = pd.read_csv(tmp_path / "results.csv")
    assert len(results) == RunDir(tmp_path).record().n_records
    assert np.isfinite(results[["S_top_over_Ef", "S_bottom_over_Ef", "rho_d2"]]).all().all()
    assert results["settled"].dtype == bool
    loaded = results[results["stage"] != "compaction"]
    warning = unsettled_warning(results)
    assert (warning is None) == bool(loaded["settled"].all())
    if warning:
        assert "raise relax_steps" in warning or "stall_wave_periods" in warning
        assert warning in [str(w.message) for w in caught]


@pytest.mark.slow
def test_soft_contacts_stop_where_hertz_says_their_overlap_passes_the_guard(tmp_path):
    # A Hertz contact pushing with force F overlaps by δ = (F/k)^{2/3}, k ∝ E: at the same
    # loads, contacts 100x softer overlap 100^{2/3} = 21.5x deeper. From the deepest
    # overlap of the base run's last frame follows whether the soft run must pass the
    # overlap guard (max_overlap(b)); it must then stop and say which knob to turn.
    import warnings

    import pandas as pd

    from wadsim import run
    from wadsim.scene import Scene

    base = Scene.preset("smoke").with_settings(EXTREME_BASE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run(tmp_path / "base", base, quiet=True)
    crossings = pd.read_csv(tmp_path / "base" / "crossings.csv")
    deepest = crossings.loc[crossings["frame"] == crossings["frame"].max(), "max_overlap_over_d"].max()
    predicted = deepest * 100 ** (2 / 3)
    limit = deckmod.max_overlap(base.generation.bead_spacing)
    assert predicted > 2 * limit      # far past the guard, not a marginal case
    with pytest.raises(LammpsRunError, match="the run blew up") as err:
        run(tmp_path / "soft", base.with_settings(["contact_modulus_scale=0.01"]), quiet=True)
    assert "raise contact_modulus_scale" in str(err.value)


def _punch_work_bound_deck(tmp_path, jump: float):
    """The pressed-fibre scene (tests/test_punch_energy.py) with the top punch made to
    jump down by ``jump`` [d] as the first compression frame starts (the fibre is
    pressed by ~0.01 d), a move the deck's work account (punch force × the speed it was
    told) does not see: energy from nowhere, as a numerical blow-up makes it."""
    scene, wad = _pressed_scene()
    build(scene, tmp_path, wad=wad)
    deck = (tmp_path / "in.wad").read_text()
    head, sep, tail = deck.partition("# --- compression, rho_d2")   # the first loaded frame
    ramp = "variable top_dz equal \"-ternary("
    assert sep and ramp in tail
    tail = tail.replace(ramp, f"variable top_dz equal \"-{jump!r}-ternary(", 1)
    (tmp_path / "in.jump").write_text(head + sep + tail)
    return tmp_path / "in.jump"


def test_a_punch_force_the_work_cannot_pay_for_stops_the_run(tmp_path):
    from wadsim.rundir import RunDir

    # A 0.03 d jump onto the beads (pressed by ~0.01 d) raises the punch force ~5x and
    # the stored energy ~15x the punch work: the energy guards must stop the run, while
    # the overlap guards (beads 0.32 d deep, a force of 0.055 per bead) see nothing.
    with pytest.raises(LammpsRunError, match="creating energy") as err:
        run_deck(_punch_work_bound_deck(tmp_path, 0.03), tmp_path, quiet=True)
    assert deckmod.ENERGY_FIX in err.value.error_line or \
        deckmod.PUNCH_FORCE_FIX in err.value.error_line
    # The last good frame's checkpoint is kept, so the run can resume from before it.
    assert RunDir(tmp_path).resume_point() is not None


def test_without_the_jump_the_energy_guards_stay_silent(tmp_path):
    # The same deck with a zero jump: every bound holds along a sound trajectory, so the
    # run records every frame, and the kinetic energy stays below twice the punch work
    # (the bound the guard enforces, checked here from the recorded frames).
    from wadsim.rundir import RunDir

    run_deck(_punch_work_bound_deck(tmp_path, 0.0), tmp_path, quiet=True)
    run_dir = RunDir(tmp_path)
    assert run_dir.is_complete()
    frames = run_dir.frames()
    work = frames["work_over_Efd3"].cumsum()
    assert frames["work_over_Efd3"].iloc[-1] > 0
    assert np.all(frames["ke_over_Efd3"] <= 2 * work + run_dir.record().energy_floor)
