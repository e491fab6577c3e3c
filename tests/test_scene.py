"""Scenes, presets, the protocol schedule and the build (no LAMMPS run)."""

from __future__ import annotations

from pathlib import Path

import re

import numpy as np
import pandas as pd
import pytest

from wadsim.protocol import compression
from wadsim.builder import build
from wadsim.errors import FileFormatError, InputError
from wadsim.protocol.parameters import ProtocolParameters, gap_for_density, schedule
from wadsim.fibres.parameters import GenerationParameters
from wadsim.model.calibration import ModelParameters
from wadsim.scene import PRESETS, Scene


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_resolve_and_roundtrip_through_toml(name, tmp_path):
    scene = Scene.preset(name)
    path = tmp_path / "scene.toml"
    path.write_text(scene.to_toml())
    assert Scene.load(path) == scene


def test_settings_are_typed_and_derived_defaults_follow():
    scene = Scene().with_settings(["persistence_length=20", 'reference="relaxed"',
                                   "n_frames=12", "rho0_d2=5.86e-3"])
    assert scene.generation.persistence_length == 20.0
    assert scene.generation.box_side == 100.0          # 5 L_p follows the new L_p
    assert scene.generation.reference_density == 5.86e-3
    assert scene.protocol.reference == "relaxed" and scene.protocol.n_frames == 12
    ratio = Scene().with_settings(["rho_max_d2=0.0293"]).protocol.compaction_ratio
    assert ratio == pytest.approx(10.0)


def test_unknown_key_suggests_the_closest():
    with pytest.raises(InputError, match="unknown scene key 'persistance_length' "
                                         r"\(did you mean 'persistence_length'\?\)"):
        Scene().with_settings(["persistance_length=5"])


def test_an_unknown_key_error_is_short_and_points_at_the_table():
    # Fifty key names on one line were the old message; now the table's page is named.
    with pytest.raises(InputError) as caught:
        Scene().with_settings(["relax=1"])
    message = str(caught.value)
    assert "did you mean 'relaxation'?" in message and "docs/keys.md" in message
    assert len(message) < 150 and "wall_friction" not in message


def test_bad_values_and_files_are_one_line_errors(tmp_path):
    with pytest.raises(InputError, match="reference must be one of 'unrelaxed', 'relaxed'"):
        Scene().with_settings(['reference="half"'])
    with pytest.raises(InputError, match=r"compaction_ratio must be in \(1, 100\]"):
        ProtocolParameters(compaction_ratio=1.0)
    with pytest.raises(InputError, match="key=value"):
        Scene().with_settings(["persistence_length"])
    bad = tmp_path / "bad.toml"
    bad.write_text("persistence_length = = 3\n")
    with pytest.raises(FileFormatError, match="bad.toml is not valid TOML"):
        Scene.load(bad)
    with pytest.raises(FileFormatError, match="missing.toml"):
        Scene.load(tmp_path / "missing.toml")
    with pytest.raises(InputError, match="preset must be one of"):
        Scene.preset("huge")
    # A word where a number belongs is refused by name, also where ρ0 is reconciled
    # from an onset (this was a ValueError traceback).
    with pytest.raises(InputError, match="reference_over_onset must be a number, got 'half'"):
        Scene.preset("smoke").with_settings(["reference_over_onset=half",
                                             "reference_density=0.2"])
    # "none" clears it, and the onset that came with it: ρ0 is then the one given.
    cleared = Scene.preset("smoke").with_settings(["reference_over_onset=none",
                                                   "reference_density=0.2"])
    assert cleared.generation.reference_density == 0.2
    assert cleared.generation.onset_density is None
    with pytest.raises(InputError, match="onset_density must be a number, got 'abc'"):
        Scene.preset("smoke").with_settings(["onset_density=abc"])


def test_schedule_gaps_match_densities():
    p = ProtocolParameters(compaction_ratio=10, n_frames=5, n_compaction_frames=3,
                           punch_speed=0.01)
    frames = schedule(total_length=1000.0, side=20.0, start_gap=60.0, reference_density=0.05,
                      protocol=p, timestep=0.05)
    assert [f.stage for f in frames] == ["compaction"] * 3 + ["reference"] + \
        ["compression"] * 4
    rho = np.array([f.density for f in frames])
    assert rho[3] == pytest.approx(0.05) and rho[-1] == pytest.approx(0.5)
    np.testing.assert_allclose(np.diff(np.log(rho[3:])), np.log(10) / 4)   # log-spaced
    for f in frames:
        assert f.gap == pytest.approx(gap_for_density(1000.0, 20.0, f.density))
        assert f.ramp_steps * 0.01 * 0.05 >= f.ramp_distance - 1e-12  # the ramp gets there
    assert sum(f.ramp_distance for f in frames) == pytest.approx(60.0 - frames[-1].gap)


def test_holds_given_in_time_keep_their_length_when_the_timestep_changes():
    steps = ProtocolParameters(relax_steps=4000, compaction_relax_steps=1000)
    timed = ProtocolParameters(relax_steps=4000, compaction_relax_steps=1000,
                               relax_time=300, compaction_relax_time=50.0)
    for dt in (0.05, 0.1, 0.2):
        # Counted in steps, a hold is as many steps at any dt; given in time, it is as long.
        assert steps.hold_steps("compression", dt) == 4000
        assert steps.hold_steps("compaction", dt) == 1000
        assert timed.hold_steps("compression", dt) * dt == pytest.approx(300.0)
        assert timed.hold_steps("reference", dt) * dt == pytest.approx(300.0)
        assert timed.hold_steps("compaction", dt) * dt == pytest.approx(50.0)
    # Without a compaction hold of its own, the frames before ρ0 take the main one.
    assert ProtocolParameters(relax_time=300.0).hold_steps("compaction", 0.1) == 3000
    frames = schedule(total_length=1000.0, side=20.0, start_gap=60.0, reference_density=0.05,
                      protocol=timed, timestep=0.1)
    assert [f.hold_steps for f in frames] == [500] * 4 + [3000] * 20
    with pytest.raises(InputError, match=r"relax_time must be in \[0, 1e\+09\] time units"):
        ProtocolParameters(relax_time=-1.0)


def test_a_hold_given_in_steps_replaces_a_presets_hold_in_time():
    paper = Scene.preset("paper")
    assert paper.protocol.relax_time == 6000.0
    assert paper.protocol.hold_steps("compression", 0.1) == 60000        # 6000 time units
    assert Scene.preset("paper").with_settings(["bead_spacing=0.3333333333333333"]) \
        .protocol.hold_steps("compression", 0.2 / 3) == 90000
    mine = paper.with_settings(["relax_steps=2000"]).protocol
    assert mine.relax_time is None and mine.hold_steps("compression", 0.1) == 2000
    # Both given: the time is used (and a resolved scene.toml, which lists both, loads back).
    both = paper.with_settings(["relax_steps=2000", "relax_time=300"]).protocol
    assert both.hold_steps("compression", 0.1) == 3000


@pytest.mark.parametrize("name", ["small", "paper", "paper_loaded", "fair"])
def test_the_study_presets_squeeze_affinely_at_the_largest_measured_timestep(name):
    """docs/relaxation.md (iv): dt = 0.4·b and the affine drive, measured on study A; the
    build warns only above that timestep (wadsim.model.calibration.WARNED_TIMESTEP_SHARE)."""
    import warnings

    from wadsim.builder import _warn_about_timestep
    from wadsim.errors import PhysicsWarning
    from wadsim.model.calibration import calibrate

    scene = Scene.preset(name)
    assert scene.protocol.compaction_drive == scene.protocol.compression_drive == "affine"
    coeffs = calibrate(scene.generation.bead_spacing, scene.model)
    assert coeffs.timestep == pytest.approx(0.4 * scene.generation.bead_spacing)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PhysicsWarning)
        _warn_about_timestep(coeffs)


def test_every_committed_run_can_be_run_again_from_its_own_scene():
    """A committed study is reproduced from the scene.toml each of its runs keeps, not
    from a preset that may have moved on: every one must still load with today's keys
    and ranges, and say the same scene when written out and read back."""
    from pathlib import Path

    docs = Path(__file__).parent.parent / "docs"
    scenes = sorted(docs.glob("**/seed*/scene.toml"))
    assert scenes
    for path in scenes:
        scene = Scene.load(path)
        assert Scene.from_mapping(scene.to_flat()) == scene, path


def test_relaxation_holds_of_a_relaxed_build_follow_relax_time(tmp_path):
    scene = Scene.preset("smoke").with_settings(['reference="relaxed"', "relax_time=1000",
                                                 "compaction_relax_time=100"])
    built = build(scene, tmp_path)            # smoke: b = d, dt = 0.1
    holds = [f.hold_steps for f in built.frames]
    n_before = scene.protocol.n_compaction_frames
    assert holds == [1000] * n_before + [10000] * scene.protocol.n_frames
    ramps = sum(f.ramp_steps for f in built.frames)
    # Each of the relax_iterations rest-shape resets is followed by one full hold; the
    # preset's protocol check holds every frame from ρ0 on twice.
    checked = sum(f.hold_steps for f in built.frames if f.stage != "compaction")
    assert built.total_steps == ramps + sum(holds) + 2 * 10000 + checked


def test_relaxed_reference_needs_bpm():
    """A rule between the protocol and the model: checked when a Scene is made, however it
    is made, so no Scene breaks it."""
    import dataclasses

    with pytest.raises(InputError, match="relaxed' needs representation = 'bpm'"):
        Scene.preset("smoke").with_settings(['reference="relaxed"', 'representation="angle"',
                                             "allow_inexact=true"])
    angle = Scene.preset("smoke").with_settings(['representation="angle"',
                                                 "allow_inexact=true"])
    relaxed = Scene.preset("smoke").with_settings(['reference="relaxed"'])
    with pytest.raises(InputError, match="relaxed' needs representation = 'bpm'"):
        dataclasses.replace(angle, protocol=relaxed.protocol)


def test_build_writes_a_complete_run_folder(tmp_path):
    scene = Scene.preset("smoke").with_settings(['reference="relaxed"'])
    result = build(scene, tmp_path)
    for name in ("in.wad", "wad.data", "wad.npz", "scene.toml", "build.json"):
        assert (tmp_path / name).is_file(), name
    assert (tmp_path / compression.FRAMES_DIR).is_dir()
    assert Scene.load(tmp_path / "scene.toml") == scene
    deck = (tmp_path / "in.wad").read_text()
    # One record per frame plus the relaxed reference; resets re-read the written state.
    assert deck.count(f"append {compression.FRAMES_FILE}") == len(result.frames) + 1
    assert deck.count(f"read_data {compression.RELAX_DATA}") == scene.protocol.relax_iterations
    # Each reset's hold is tabulated, after a header; an unrelaxed deck has neither.
    assert deck.count(f"append {compression.RESETS_FILE}") == scene.protocol.relax_iterations
    assert deck.count(f"file {compression.RESETS_FILE}") == 1
    build(Scene.preset("smoke"), tmp_path / "unrelaxed")
    assert compression.RESETS_FILE not in (tmp_path / "unrelaxed" / "in.wad").read_text()
    assert "label wadsim_end" in deck.splitlines()[-1]
    # The wad's fibre between the punches at the start; the generator cuts the last fibre
    # to total_length within one bead spacing.
    g = scene.generation
    assert result.start_density * g.box_side**2 * result.top_start == pytest.approx(
        g.total_length, abs=g.bead_spacing)
    assert "fibres" in result.summary() and "steps" in result.summary()
    # The run time estimate: every ramp, and part of every hold (frame holds and the
    # relaxation holds at rho0 alike), never more than all of them.
    ramps = sum(f.ramp_steps for f in result.frames)
    holds = sum(f.hold_steps for f in result.frames) + \
        scene.protocol.relax_iterations * scene.protocol.relax_steps + \
        scene.protocol.protocol_check * sum(f.hold_steps for f in result.frames
                                            if f.stage != "compaction")
    assert result.total_steps == ramps + holds
    assert ramps < result.expected_steps < result.total_steps
    assert result.estimated_wall_s < result.max_wall_s


def test_frames_table_of_a_run_that_recorded_nothing_yet(tmp_path):
    from wadsim.rundir import RunDir

    build(Scene.preset("smoke"), tmp_path)
    header = "# " + " ".join(compression.FRAME_COLUMNS) + "\n"
    (tmp_path / compression.FRAMES_FILE).write_text(header)
    assert RunDir(tmp_path).frames().empty
    assert not RunDir(tmp_path).is_complete()


def test_a_compression_past_solid_packing_is_refused():
    # ρ_max·πd²/4 = 0.1·6·π/4 = 0.47 is allowed, 0.1·7·π/4 = 0.55 is past the limit 0.5.
    smoke = Scene.preset("smoke").with_settings(["reference_density=0.1"])
    smoke.with_settings(["compaction_ratio=6"])
    with pytest.raises(InputError, match="compaction_ratio 7 takes the wad to a fibre "
                                         "volume fraction of 0.55"):
        smoke.with_settings(["compaction_ratio=7"])
    # The same limit once ρ0 follows a measured onset: 1.5·0.1 = 0.15 allows 0.5·4/π/0.15.
    onset = Scene.preset("smoke").with_settings(["onset_density=0.1"])
    with pytest.raises(InputError, match="at most 4.244"):
        onset.with_settings(["compaction_ratio=5"])


def test_a_scene_too_big_for_the_machine_is_refused_before_any_output(tmp_path, monkeypatch):
    import wadsim.builder as buildmod

    monkeypatch.setattr(buildmod, "_physical_memory_bytes", lambda: 2**29)   # 0.5 GiB
    out = tmp_path / "big"
    with pytest.raises(InputError, match="beads and needs .* GiB, more than 80 % of this "
                                         "machine's 0.5 GiB"):
        build(Scene.preset("paper"), out)
    assert not out.exists()


def test_explicit_values_survive_a_later_change_of_what_defaults_derive_from():
    # Regression: changing ρ0 of the smoke preset reset its box (20 d) and fibre length
    # (800 d) to the defaults 5 L_p and 1500 L_p; only derived values may follow.
    g = Scene.preset("smoke").with_settings(["reference_density=0.2"]).generation
    assert (g.box_side, g.total_length) == (20.0, 800.0)
    assert g.generation_density == 0.05                    # the preset's own value
    g = Scene.preset("small").with_settings(["reference_density=0.01"]).generation
    assert g.total_length == 6000.0
    assert g.generation_density == pytest.approx(0.005)    # derived: 0.5 ρ0, follows
    g = Scene().with_settings(["persistence_length=20"]).generation
    assert (g.box_side, g.total_length) == (100.0, 30000.0)


def test_the_initial_energy_of_a_wad_is_its_hertz_contacts():
    from wadsim.builder import initial_energy
    from wadsim.fibres.generate import generate_wad
    from wadsim.fibres.wad import Wad
    from wadsim.model.calibration import calibrate

    coeffs = calibrate(0.5)
    # A generated wad keeps beads d apart and d/2 from the walls: it starts with none.
    assert initial_energy(generate_wad(persistence_length=10, box_side=12,
                                       total_length=200, seed=1), coeffs) == 0.0
    # Fibre a along x crosses fibre b along y 0.9 d above it; b lies 0.1 d deep in the
    # bottom punch. U = (2/5)·F·δ for each contact, F = (4/3)·E*·√R·δ^{3/2} with
    # E* = E/(2(1 − ν²)): the bead pair (R = d/4, E = √2·E_f) and three beads on the wall
    # (R = d/2, E = E_f); ν = 0.3, E_f = 1.
    a = np.array([[4.0, 5.0, 1.3], [4.5, 5.0, 1.3], [5.0, 5.0, 1.3]])
    b = np.array([[4.5, 4.5, 0.4], [4.5, 5.0, 0.4], [4.5, 5.5, 0.4]])
    wad = Wad.from_fibres([a, b], box=[10.0, 10.0, 3.0], bead_spacing=0.5)
    e_star = 1.0 / (2 * (1 - 0.3**2))
    pair = 0.4 * 4 / 3 * np.sqrt(2) * e_star * np.sqrt(0.25) * 0.1**2.5
    wall = 3 * 0.4 * 4 / 3 * e_star * np.sqrt(0.5) * 0.1**2.5
    assert initial_energy(wad, coeffs) == pytest.approx(pair + wall, rel=1e-9)


def test_unsettled_frames_from_rho0_on_are_named_in_a_warning():
    from wadsim.protocol.frames import unsettled_warning

    table = pd.DataFrame({"frame": [0, 1, 2, 3], "settled": [False, True, False, True],
                          "stage": ["compaction", "reference", "compression", "compression"],
                          "force_mismatch": [np.nan, 0.01, 0.25, 0.0]})
    warning = unsettled_warning(table)
    assert "1 of 3 frames" in warning and "frames 2;" in warning and "25%" in warning
    assert unsettled_warning(table.assign(settled=True)) is None


def test_the_unsettled_advice_fits_how_the_holds_ended():
    """A hold at its cap wants a longer one; a stalled hold (its residual stopped falling)
    would not settle in a longer one, and is not told to raise relax_steps."""
    from wadsim.protocol.frames import unsettled_warning

    def table(ends):
        n = len(ends)
        return pd.DataFrame({"frame": range(n), "settled": False, "stage": "compression",
                             "force_mismatch": 0.1, "hold_end": ends})

    stalled = unsettled_warning(table(["stalled"]))
    assert "raise relax_steps" not in stalled and "stall_wave_periods" in stalled
    capped = unsettled_warning(table(["cap"]))
    assert "1 reached the hold's cap: raise relax_steps" in capped
    unloaded = unsettled_warning(table(["cap"]).assign(force_mismatch=np.inf))
    assert "inf%" not in unloaded and "the top punch felt no force" in unloaded
    both = unsettled_warning(table(["cap", "stalled"]))
    assert "raise relax_steps" in both and "1 stalled" in both


def test_a_physics_warning_points_at_the_callers_line():
    import warnings

    from wadsim.errors import PhysicsWarning, warn_physics

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warn_physics("a frame did not settle")
    assert caught[0].category is PhysicsWarning
    assert caught[0].filename == __file__


def test_a_reference_state_that_bears_no_load_is_warned_about():
    from wadsim.protocol.frames import unloaded_reference_warning

    table = pd.DataFrame({"stage": ["compaction", "reference", "compression"],
                          "S_top_over_Ef": [1e-7, 1e-6, 2e-6],
                          "S_bottom_over_Ef": [0.0, 3e-7, 1.9e-6]})
    warning = unloaded_reference_warning(table)
    assert "bottom punch carries 30% of the top punch's force" in warning
    bearing = table.assign(S_bottom_over_Ef=[0.0, 6e-7, 2e-6])
    assert unloaded_reference_warning(bearing) is None
    # A wad with no load at all warns too.
    results = pd.DataFrame({"stage": ["reference"], "S_top_over_Ef": [0.0],
                            "S_bottom_over_Ef": [0.0]})
    assert "carries 0%" in unloaded_reference_warning(results)


def test_a_build_refused_on_its_wad_leaves_the_folder_as_it_was(tmp_path):
    # A hand-made wad whose fibre already fills the box past ρ0: the schedule refuses it
    # (one line, naming reference_density), and neither a new folder nor the files of a
    # partial build are left behind, in a new folder or in one that existed.
    from wadsim.fibres.wad import Wad

    # The onset given again: a changed box would otherwise have it measured anew.
    scene = Scene.preset("smoke").with_settings(["box_side=10.0", "onset_density=0.1308"])
    chains = [np.column_stack([0.5 + np.arange(9) * 1.0, np.full(9, 0.5 + k), np.full(9, 0.5)])
              for k in range(10)]
    wad = Wad.from_fibres(chains, box=[10.0, 10.0, 1.0], bead_spacing=1.0)
    # 80 d of fibre over 10 x 10 x 1.1 d is ρ·d² = 0.73, above the preset's ρ0 = 0.1.
    for out in (tmp_path / "new", tmp_path):
        before = sorted(p.name for p in tmp_path.iterdir())
        with pytest.raises(InputError, match="reference_density must exceed the density"):
            build(scene, out, wad=wad)
        assert not (tmp_path / "new").exists()
        assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.lammps
def test_the_build_record_says_where_it_came_from(tmp_path):
    import datetime
    import subprocess

    import wadsim
    from wadsim.lammps.env import import_lammps
    from wadsim.rundir import RunDir

    build(Scene.preset("smoke"), tmp_path)
    prov = RunDir(tmp_path).record().provenance
    assert prov.wadsim_version == wadsim.__version__
    with import_lammps().lammps(cmdargs=["-screen", "none", "-log", "none"]) as lmp:
        assert prov.lammps_version == str(lmp.version())
        assert all(p in prov.lammps_build for p in ("GRANULAR", "BPM"))
    created = datetime.datetime.fromisoformat(prov.created_utc)
    assert abs(datetime.datetime.now(datetime.timezone.utc) - created).total_seconds() < 600
    head = subprocess.run(["git", "-C", str(Path(wadsim.__file__).parent), "rev-parse",
                           "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:                     # installed from a git checkout
        assert prov.git_commit.split("+")[0] == head.stdout.strip()
    assert prov.command_line                     # the command that ran the build (pytest)


@pytest.mark.parametrize("settings, message", [
    (["punch_speed=1e-8"], "more than the 2,147,483,647 LAMMPS runs in one command"),
    (["punch_speed=5e-324"], "inf steps"),
    (["relax_time=1e9"], "the hold"),
    (["n_cycles=100", "cycle_frames=1000"], "200,009 frames"),
])
def test_scenes_that_cannot_run_are_refused_at_build(tmp_path, settings, message):
    """Refused in one line before anything is written, not by LAMMPS hours into the run
    (`Invalid run command N value`) or by a deck of gigabytes."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")                  # and no numpy warning on the way
        with pytest.raises(InputError, match=re.escape(message)):
            build(Scene.preset("smoke").with_settings(settings), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_punches_closer_than_a_pressed_fibre_allows_are_refused(tmp_path):
    """One fibre of b = d/2 pressed between the punches: a gap of 0.9 d is a Hertz squeeze
    (tests/test_punch_energy.py), 0.3 d would overlap each punch by 0.35 d, deeper than the
    overlap guard lets a sound run go (0.5·(d − b/√2) = 0.32 d): refused at build."""
    from wadsim.fibres.wad import Wad
    from wadsim.protocol.parameters import min_gap

    assert min_gap(0.5) == pytest.approx(1 - (1 - 0.5 / np.sqrt(2)), rel=1e-12)
    n, b, side = 19, 0.5, 10.0
    x = 0.5 + np.arange(n) * b
    wad = Wad.from_fibres([np.column_stack([x, np.full(n, side / 2), np.full(n, 0.5)])],
                          box=[side, side, 1.0], bead_spacing=b)
    length = (n - 1) * b

    def scene(final_gap):
        return Scene().with_settings([
            "persistence_length=10", f"box_side={side}", f"total_length={length}",
            f"bead_spacing={b}", f"reference_density={length / (side**2 * 0.98)}",
            f"generation_density={length / (side**2 * 1.3)}",
            f"compaction_ratio={0.98 / final_gap}", "n_frames=3", "n_compaction_frames=1"])

    build(scene(0.9), tmp_path / "squeeze", wad=wad)
    with pytest.raises(InputError, match="below 0.354 d"):
        build(scene(0.3), tmp_path / "through", wad=wad)
    assert not (tmp_path / "through").exists()


def test_bond_damping_is_derived_where_a_viscous_hold_meets_b_below_d():
    # The smoke preset holds each frame a second time with viscous drag (protocol_check):
    # at b = d/2 that hold grew the chains' zig-zag until the guard stopped seed 3, and
    # ζ = 0.05 ran it through (docs/limits.md); at b = d the preset keeps none.
    smoke = Scene.preset("smoke")
    assert smoke.model.bond_damping is None
    assert smoke.resolved_model().bond_damping == 0.0
    half = smoke.with_settings(["bead_spacing=0.5"])
    assert half.resolved_model().bond_damping == pytest.approx(0.05)
    # Without a viscous hold nothing derives it; a value given is kept, 0 included.
    cundall = half.with_settings(["protocol_check=false"])
    assert cundall.resolved_model().bond_damping == 0.0
    assert half.with_settings(["bond_damping=0"]).resolved_model().bond_damping == 0.0
    # Kept unset in the scene: back at b = d it derives 0 again.
    assert half.with_settings(["bead_spacing=1.0"]).resolved_model().bond_damping == 0.0


def test_bond_damping_is_derived_where_the_zig_zag_mode_grew():
    """b < d with viscous holds (the protocol check's count) grew a chain's zig-zag mode
    until the guard stopped the smoke run at b = d/2 (docs/limits.md, relaxation.md (vi));
    there an unset bond_damping is 0.05, elsewhere 0, and a value given is kept."""
    smoke = Scene.preset("smoke")                        # protocol_check: viscous holds
    assert smoke.protocol.protocol_check
    half = smoke.with_settings(["bead_spacing=0.5"])
    assert half.model.bond_damping is None               # unset in the scene itself
    assert half.resolved_model().bond_damping == 0.05
    assert smoke.resolved_model().bond_damping == 0.0    # b = d: the mode did not grow
    cundall = half.with_settings(["protocol_check=false"])
    assert cundall.protocol.relaxation != "viscous"
    assert cundall.resolved_model().bond_damping == 0.0  # Cundall damps every component
    given = half.with_settings(["bond_damping=0"])
    assert given.resolved_model().bond_damping == 0.0
    # bead spacing changed back: derived again, not carried over
    assert half.with_settings(["bead_spacing=1"]).resolved_model().bond_damping == 0.0


#: For a range whose bound follows another key: other values of that key, so that the
#: test sees the bound move with it (each valid with the class's other defaults).
FOLLOWED = {"bead_spacing": [0.5, 1.0], "persistence_length": [50.0, 10.0],
            "reference_density": [0.00293, 0.01]}


@pytest.mark.parametrize("klass", [GenerationParameters, ModelParameters, ProtocolParameters],
                         ids=lambda k: k.__name__)
def test_each_range_is_declared_once_and_enforced(klass):
    """A key's allowed values live in its class's RANGES alone: its docstring does not
    state them again (they drifted: poisson_ratio read [0, 0.5) while [0, 0.499] was
    enforced), docs/keys.md prints them from RANGES, a value just outside is refused by
    name and one just inside is not; a bound that follows another key (2·bead_spacing,
    persistence_length/2, below reference_density) does so at two values of that key."""
    from wadsim.scene import _attribute_docs, key_table
    from wadsim.validation import Of

    docs = _attribute_docs(klass)
    rows = {r["key"]: r["meaning"] for r in key_table()}
    # The generation density the onset's keys need, below any ρ0 the test makes.
    context = {"reference_over_onset": {"generation_density": 1e-7},
               "onset_density": {"reference_over_onset": 1.5, "generation_density": 1e-7}}
    assert klass.RANGES
    for key, allowed in klass.RANGES.items():
        assert not re.search(r"Range [\[(]", docs[key]), key
        assert rows[key].endswith(f"range {allowed.text()}"), key
        followed = [b.key for b in (allowed.lo, allowed.hi) if isinstance(b, Of)]
        settings = [{**context.get(key, {}), **({f: v} if followed else {})}
                    for f in followed[:1] for v in FOLLOWED[f]] or [context.get(key, {})]
        for given in settings:
            lo, hi = allowed.bounds(vars(klass(**given)))
            step = 1 if allowed.integer else max(1e-9, 1e-6 * abs(hi - lo))
            below = lo if allowed.lo_open else lo - step
            above = hi if allowed.hi_open else hi + step
            for value in (below, above):
                value = int(value) if allowed.integer else float(value)
                with pytest.raises(InputError, match=rf"^{key} must be"):
                    klass(**{**given, key: value})
            inside = lo + step if allowed.lo_open else lo
            try:                  # not refused by its range (other rules may refuse it:
                klass(**{**given, key: inside})     # a 1 d total_length is no wad)
            except InputError as exc:
                assert not str(exc).startswith(f"{key} must be"), exc
            if allowed.or_zero:         # 0 is off; between 0 and the interval is not
                assert getattr(klass(**{**given, key: 0.0}), key) == 0.0
                with pytest.raises(InputError, match=rf"^{key} must be 0 or in"):
                    klass(**{**given, key: lo / 2})


def test_scene_toml_says_what_each_key_is_from_the_declaration(tmp_path):
    """scene.toml carries, above each key, the key table's meaning and the declared range
    (RANGES), so a user editing it sees what a value may be; the comments change nothing
    that loads."""
    scene = Scene.preset("smoke")
    lines = scene.to_toml().splitlines()
    for klass in (GenerationParameters, ModelParameters, ProtocolParameters):
        for key, allowed in klass.RANGES.items():
            at = next(k for k, line in enumerate(lines)
                      if line.startswith((f"{key} = ", f"# {key} = ")))
            assert lines[at - 1] == f"# range {allowed.text()}", key
    (tmp_path / "scene.toml").write_text("\n".join(lines) + "\n")
    assert Scene.load(tmp_path / "scene.toml") == scene
