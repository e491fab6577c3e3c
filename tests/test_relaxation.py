"""Relaxation methods, holds that end on evidence, and the protocol check.

The deck-level tests read the generated commands; the LAMMPS tests run the tests' tiny wad
(300 d of fibre in a 12 d box, seconds a run).
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pandas as pd
import pytest

import wadsim
from wadsim.builder import build
from wadsim.errors import InputError, PhysicsWarning
from wadsim.model.beamtheory import critical_damping_time, pinned_bending_frequency
from wadsim.protocol import compression
from wadsim.rundir import RunDir
from wadsim.scene import Scene

TINY = Scene.preset("smoke").with_settings([
    "box_side=12.0", "total_length=300.0", "onset_density=0.1308", "punch_speed=0.02",
    "relax_steps=3000", "compaction_relax_steps=3000", "n_frames=3", "n_compaction_frames=1",
    "compaction_ratio=2.0", "protocol_check=false"])


def _deck(tmp_path, *settings) -> list[str]:
    build(TINY.with_settings(list(settings)), tmp_path)
    return (tmp_path / "in.wad").read_text().splitlines()


def _first_setup(lines: list[str]) -> list[str]:
    """The commands of frame 0's setup (every later setup repeats them)."""
    end = next(i for i, ln in enumerate(lines) if ln.startswith("# --- compaction"))
    return lines[:end]


def test_cundall_is_the_default_and_adds_no_viscous_fix(tmp_path):
    setup = _first_setup(_deck(tmp_path))
    assert any(ln.startswith("fix wadsim_damping all damping/cundall 0.5 0.5") for ln in setup)
    assert not any("viscous" in ln for ln in setup)


def test_viscous_relaxation_drags_velocity_and_spin_with_its_damping_times(tmp_path):
    setup = _first_setup(_deck(tmp_path, 'relaxation="viscous"', "viscous_time=400.0",
                               "rotation_damping_time=20.0"))
    coeffs = RunDir(tmp_path).record().coefficients
    drag = next(ln for ln in setup if ln.startswith("fix wadsim_drag"))
    spin = next(ln for ln in setup if ln.startswith("fix wadsim_spin"))
    # γ = m/τ for translation; for spin γ_r = I/τ_r with I = m·d²/10 (a solid sphere, d = 1).
    assert drag.split()[3] == "viscous" and spin.split()[3] == "viscous/sphere"
    assert float(drag.split()[4]) == pytest.approx(coeffs.bead_mass / 400.0, rel=1e-15)
    assert float(spin.split()[4]) == pytest.approx(0.1 * coeffs.bead_mass / 20.0, rel=1e-15)
    assert not any("damping/cundall" in ln for ln in setup)


def test_viscous_default_is_critical_for_a_span_across_the_box(tmp_path):
    setup = _first_setup(_deck(tmp_path, 'relaxation="viscous"'))
    coeffs = RunDir(tmp_path).record().coefficients
    gamma = float(next(ln for ln in setup if ln.startswith("fix wadsim_drag")).split()[-1])
    # Independent: ω1 = (π/L)²·√(EI/μ) with EI = E·πd⁴/64 and μ = ρ·πd²/4 (d = E = ρ = 1),
    # so √(EI/μ) = 1/4; critical damping γ = 2·m·ω1.
    omega1 = (math.pi / 12.0) ** 2 / 4
    assert gamma == pytest.approx(2 * coeffs.bead_mass * omega1, rel=1e-12)
    assert critical_damping_time(12.0, coeffs.bending_rigidity, coeffs.mass_per_length) \
        == pytest.approx(0.5 / omega1, rel=1e-12)
    assert pinned_bending_frequency(12.0, math.pi / 64, math.pi / 4) == \
        pytest.approx(omega1, rel=1e-12)


def test_the_residual_sees_the_wall_forces_and_not_the_damping(tmp_path):
    """store/force must come after every wall fix (their forces are physical) and before
    the damping (which is not), in every setup of the deck."""
    for relaxation in ("cundall", "viscous"):
        lines = _deck(tmp_path / relaxation, f'relaxation="{relaxation}"')
        starts = [i for i, ln in enumerate(lines) if ln.startswith(
            f"fix {compression.NET_FORCE_FIX} ")]
        # One per setup: each frame starts over from its predecessor's checkpoint, and
        # each from ρ0 on once more from the state its ramp ended in.
        n_records = RunDir(tmp_path / relaxation).record().n_records
        assert len(starts) == 2 * n_records - TINY.protocol.n_compaction_frames
        for i in starts:
            before = [ln for ln in lines[max(0, i - 40):i] if ln.startswith("fix ")]
            assert [ln for ln in before if "wall/gran" in ln][-4:], "walls come first"
            following = next(ln for ln in lines[i + 1:] if ln.startswith("fix "))
            assert "damping/cundall" in following or "viscous" in following


@pytest.mark.parametrize("settings, key", [
    (['protocol_check="viscous"'], "protocol_check"),
    (['relaxation="viscous"', "drag_time=100.0"], "drag_time"),
    (['relaxation="fire"'], "relaxation"),
    (["viscous_time=0.5"], "viscous_time"),
    (["rotation_damping_time=0.0"], "rotation_damping_time"),
    (["stall_fraction=0.0"], "stall_fraction"),
    (["residual_tolerance=-1.0"], "residual_tolerance"),
])
def test_bad_relaxation_settings_are_refused_by_name(settings, key):
    with pytest.raises(InputError, match=key):
        TINY.with_settings(settings)


@pytest.mark.parametrize("settings, key", [
    (['relaxation="viscous"', "rotation_damping_time=0.2"], "rotation_damping_time"),
    (['ramp_relaxation="viscous"', "viscous_time=1.0", "timestep=1.0"], None),
    (['relaxation="viscous"', "rotation_damping_time=1.0", "viscous_time=1.0",
      "timestep=1.0"], None),
    (["protocol_check=true", "rotation_damping_time=0.3"], "rotation_damping_time"),
    (["rotation_damping_time=0.2"], None),      # Cundall holds write no spin drag
])
def test_a_drag_shorter_than_the_timestep_is_refused_before_any_output(tmp_path, settings,
                                                                       key):
    """At dt = 0.4 (b = d), a spin drag of 0.1 τ lost a bond within ten steps: an explicit
    drag of damping time τ < dt reverses the spin it damps. Such a drag is refused by name
    where the deck would write it (and only there), with the folder left empty; a damping
    time equal to the timestep is allowed. The rule joins two groups (the protocol's drag,
    the model's timestep) and is checked when the Scene is made: no Scene breaks it."""
    if key is None:
        build(TINY.with_settings(["timestep_fraction=0.4", *settings]), tmp_path)
        return
    with pytest.raises(InputError, match=rf"{key} must be at least the timestep, 0.4 time "
                                         r"units here .*, got 0\.[23]$"):
        TINY.with_settings(["timestep_fraction=0.4", *settings])
    fine = TINY.with_settings(["timestep_fraction=0.1", *settings])     # dt 0.1: allowed
    coarse = TINY.with_settings(["timestep_fraction=0.4"]).model
    with pytest.raises(InputError, match=f"{key} must be at least the timestep"):
        dataclasses.replace(fine, model=coarse)


def test_the_protocol_check_holds_only_the_frames_from_rho0_on(tmp_path):
    lines = _deck(tmp_path, "protocol_check=true")
    record = RunDir(tmp_path).record()
    checked = [ln for ln in lines if ln.startswith("# --- protocol check: hold")]
    assert all("'viscous'" in ln for ln in checked)     # the other method than cundall
    n_loaded = record.n_records - TINY.protocol.n_compaction_frames
    assert len(checked) == n_loaded
    # The run's own holds come after the check, from the same kept state; without the
    # check they start over from it too, so that both runs make the same frames.
    def restarts(lines):
        return sum(ln.startswith(f"read_restart {compression.PREHOLD_RESTART}")
                   for ln in lines)
    assert restarts(lines) == 2 * n_loaded
    assert restarts(_deck(tmp_path / "plain")) == n_loaded


@pytest.mark.lammps
@pytest.mark.slow
def test_the_protocol_check_leaves_the_run_unchanged_and_measures_the_spread(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicsWarning)
        plain = wadsim.run(tmp_path / "plain", TINY, quiet=True)
        checked = wadsim.run(tmp_path / "checked",
                             TINY.with_settings(["protocol_check=true"]), quiet=True)
    # A restart repeats a state exactly, so the run's own frames are bit for bit those
    # of the run without the check.
    for column in ("step", "S_top_over_Ef", "S_bottom_over_Ef", "lc_over_d",
                   "force_residual", "hold_steps"):
        np.testing.assert_array_equal(plain[column].to_numpy(), checked[column].to_numpy())
    loaded = checked["stage"] != "compaction"
    assert checked.loc[loaded, "S_check_over_Ef"].notna().all()
    assert checked.loc[~loaded, "S_check_over_Ef"].isna().all()
    # The uncertainty is half the difference of the two holds, from independent columns.
    check = RunDir(tmp_path / "checked").check_frames()
    s_check = 0.5 * (check["S_top_over_Ef"] + check["S_bottom_over_Ef"]).to_numpy()
    np.testing.assert_allclose(checked.loc[loaded, "S_check_over_Ef"], s_check, rtol=0)
    np.testing.assert_allclose(checked.loc[loaded, "S_protocol_uncertainty_over_Ef"],
                               0.5 * np.abs(checked.loc[loaded, "S_over_Ef"] - s_check),
                               rtol=1e-12)
    # The check's hold is another relaxation: it ends somewhere else.
    assert not np.array_equal(checked.loc[loaded, "S_over_Ef"].to_numpy(), s_check)
    assert checked.loc[loaded, "lc_check_over_d"].notna().any()


@pytest.mark.lammps
@pytest.mark.slow
def test_holds_end_when_settled_stalled_or_capped(tmp_path):
    scene = TINY.with_settings(["stall_fraction=0.25"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicsWarning)
        table = wadsim.run(tmp_path, scene, quiet=True, analyse=False)
    cap = scene.protocol.relax_steps
    window = 0.25 * cap
    assert set(table["hold_end"]) <= {"settled", "stalled", "cap"}
    stalled = table[table["hold_end"] == "stalled"]
    capped = table[table["hold_end"] == "cap"]
    # A stalled hold ends after at least one stall window and before its cap; a capped
    # one lasts its cap; a settled one is flagged settled and meets every criterion.
    assert np.all((stalled["hold_steps"] >= window - 100) & (stalled["hold_steps"] < cap))
    assert np.all(capped["hold_steps"] == cap)
    assert (table["hold_end"] == "settled").equals(table["settled"].astype(bool))
    settled = table[table["settled"].astype(bool)]
    assert np.all(settled["force_residual"] <= scene.protocol.residual_tolerance)
    assert not stalled.empty, "the tiny wad's compaction frames cannot settle: they stall"


def test_folders_written_before_the_hold_columns_still_read(tmp_path):
    """frames.dat without force_residual, hold_steps, hold_end: read as unknown."""
    from wadsim.protocol.frames import frames_table

    raw = pd.DataFrame([[0, 1, 100, 10.0, 20.0, 0.1, 1e-6, 1e-6, 0.0, 0.0, 1]],
                       columns=compression.FRAME_COLUMNS[:11])
    table = frames_table(raw, side=12.0)
    assert table["force_residual"].isna().all() and table["hold_end"].isna().all()


def test_the_report_adds_the_protocol_uncertainty_to_the_standard_error():
    """Three realizations, two frames: S = 1, 2, 3 (sd 1) and 1, 1.1, 0.9 (sd 0.1), each
    with a protocol uncertainty of 0.5. The error bar is √(se² + 0.5²); the protocol
    exceeds the scatter in the second frame only."""
    from wadsim.analysis.scaling import combine_realizations
    from wadsim.study.report import with_protocol_uncertainty

    def table(s):
        return pd.DataFrame({"frame": [0, 1], "stage": ["reference", "compression"],
                             "rho_d2": [0.1, 0.2], "S_over_Ef": s,
                             "S_protocol_uncertainty_over_Ef": [0.5, 0.5]})
    tables = [table([1.0, 1.0]), table([2.0, 1.1]), table([3.0, 0.9])]
    out = with_protocol_uncertainty(combine_realizations(tables, ["S_over_Ef"]), tables)
    se = np.array([1.0, 0.1]) / np.sqrt(3)
    np.testing.assert_allclose(out["S_over_Ef_se"], se, rtol=1e-12)
    np.testing.assert_allclose(out["S_over_Ef_err"], np.sqrt(se**2 + 0.25), rtol=1e-12)
    assert out["S_over_Ef_protocol_exceeds_scatter"].tolist() == [False, True]
    assert "lc_over_d_se" not in out        # no l_c uncertainty given: left alone


def test_two_ranks_only_for_wads_large_enough_to_gain_and_where_there_are_cores():
    from wadsim.lammps.runner import MPI_MIN_BEADS, default_ranks

    assert default_ranks(MPI_MIN_BEADS, cores=2, busy=0) == 2
    assert default_ranks(MPI_MIN_BEADS - 1, cores=16, busy=0) == 1
    assert default_ranks(10**6, cores=1, busy=0) == 1
    # A core taken by another run: one rank, not two ranks sharing the last core.
    assert default_ranks(10**6, cores=2, busy=1) == 1
    assert default_ranks(10**6, cores=16, busy=12) == 2


def test_ranks_are_refused_with_another_launcher(tmp_path):
    from wadsim.pipeline import _launch

    with pytest.raises(InputError, match="ranks"):
        _launch("python", None, 2, 100)
    with pytest.raises(InputError, match="ranks"):
        _launch(None, "mpiexec -n 4 lmp", 2, 100)
    with pytest.raises(InputError, match="ranks"):
        _launch(None, None, 0, 100)
    backend, command = _launch(None, None, 2, 100)
    assert backend == "subprocess" and command[1:3] == ["-n", "2"]
    # A small wad, nothing chosen: one rank, the default backend.
    assert _launch(None, None, None, 100) == (None, None)


def test_the_wave_gate_is_written_only_where_the_scene_asks_for_it(tmp_path):
    """Without ``stall_wave_periods`` the deck has no wave period; with it, every setup
    defines it and only the holds from rho0 on wait for it (the compaction holds bear no
    load, and a relaxed reference's rest-shape resets none either)."""
    plain = "\n".join(_deck(tmp_path / "plain"))
    assert "wadsim_wave_period" not in plain
    lines = _deck(tmp_path / "gated", "stall_wave_periods=2.0", 'reference="relaxed"')
    coeffs = RunDir(tmp_path / "gated").record().coefficients
    definitions = [ln for ln in lines if ln.startswith("variable wadsim_wave_period ")]
    setups = [ln for ln in lines if ln.startswith(f"fix {compression.NET_FORCE_FIX} ")]
    assert len(definitions) == len(setups) > 1
    assert f"v_rho_d2*{coeffs.mass_per_length:.17g}/(2*abs(v_s_top)" in definitions[0]
    stall_tests = [ln for ln in lines if ln.startswith('if "${wadsim_since} >= ')]
    gated = [ln for ln in stall_tests if "2*v_wadsim_wave_period" in ln]
    # TINY: one compaction frame, rho0 and 3 frames from it, 5 resets at rho0.
    scene = TINY.with_settings(['reference="relaxed"'])
    assert len(stall_tests) == (scene.protocol.n_compaction_frames + scene.protocol.n_frames
                                + scene.protocol.relax_iterations)
    assert len(gated) == scene.protocol.n_frames


def _periods_held(table: pd.DataFrame, dt: float) -> tuple[pd.DataFrame, pd.Series]:
    """The frames from rho0 on and how long each held in periods of the deck's estimate
    T = 2h·√(ρ·μ/(2·S_top)) (μ = π/4, the fibre's mass per length), recomputed from the rows."""
    loaded = table[table["stage"] != "compaction"]
    estimate = 2 * loaded["h_over_d"] * np.sqrt(loaded["rho_d2"] * math.pi / 4
                                                / (2 * loaded["S_top_over_Ef"].abs()))
    return loaded, loaded["hold_steps"] * dt / estimate


def test_the_settle_gate_joins_the_tolerances_only_from_rho0_on(tmp_path):
    """``settle_wave_periods`` adds "held that many wave periods" to the settled test of
    every hold from rho0 on (so the row's ``settled`` says both), and to no other; it
    brings the wave period with it where the stall gate is off."""
    lines = _deck(tmp_path, "settle_wave_periods=2.5", "stall_wave_periods=0.0",
                  'reference="relaxed"')
    assert any(ln.startswith("variable wadsim_wave_period ") for ln in lines)
    tests = [ln for ln in lines if ln.startswith("variable settled equal ")]
    gate = "&& ((step-v_wadsim_hold_start)*dt >= 2.5*v_wadsim_wave_period)"
    gated = [ln for ln in tests if gate in ln]
    scene = TINY.with_settings(['reference="relaxed"'])
    assert len(tests) == (scene.protocol.n_compaction_frames + scene.protocol.n_frames
                          + scene.protocol.relax_iterations)
    assert len(gated) == scene.protocol.n_frames
    assert all(ln.endswith(gate + '"') for ln in gated)
    # No gate asked: the deck is the one it was (the committed runs' decks stay valid).
    plain = _deck(tmp_path / "plain")
    assert not any("wadsim_wave_period" in ln for ln in plain)


@pytest.mark.lammps
@pytest.mark.slow
def test_from_rho0_on_a_frame_settles_only_after_its_wave_periods(tmp_path):
    """Held to the tolerances alone (no stall), the tiny wad's densest frame settles at its
    first passage, 1.3 periods of the deck's estimate T = 2h·√(ρ·μ/(2·S_top)) into its
    hold; with ``settle_wave_periods`` = 2 it holds on to 2 periods, recomputed here from
    its row, and still settles, and no frame from rho0 on settles sooner."""
    k = 2.0
    scene = TINY.with_settings(["stall_fraction=1.0", "relax_steps=20000"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicsWarning)
        plain = wadsim.run(tmp_path / "plain", scene, quiet=True, analyse=False)
        gated = wadsim.run(tmp_path / "gated",
                           scene.with_settings([f"settle_wave_periods={k}"]),
                           quiet=True, analyse=False)
    dt = RunDir(tmp_path / "gated").record().timestep
    loaded_plain, held_plain = _periods_held(plain, dt)
    loaded, held = _periods_held(gated, dt)
    assert loaded_plain["settled"].iloc[-1] and held_plain.iloc[-1] < k, \
        "premise: the densest frame settles within k periods when not gated"
    assert loaded["settled"].iloc[-1]
    assert loaded["hold_steps"].iloc[-1] > loaded_plain["hold_steps"].iloc[-1]
    settled = loaded["settled"].astype(bool)
    # The gate is tested at the step the row records, so the bound is exact up to rounding.
    assert np.all(held[settled] >= k * (1 - 1e-9))
    # The compaction hold is not gated.
    np.testing.assert_array_equal(plain[plain["stage"] == "compaction"]["hold_steps"],
                                  gated[gated["stage"] == "compaction"]["hold_steps"])


@pytest.mark.lammps
@pytest.mark.slow
def test_from_rho0_on_a_hold_stalls_only_after_its_wave_periods(tmp_path):
    """The tiny wad's reference hold stalls within its cap when the residual alone
    decides; gated at 3 wave periods it holds on. No gated hold stalls before 3 periods
    of the deck's estimate, T = 2h·√(ρ·μ/(2·S_top)), recomputed here from its row."""
    k = 3.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicsWarning)
        plain = wadsim.run(tmp_path / "plain", TINY, quiet=True, analyse=False)
        gated = wadsim.run(tmp_path / "gated", TINY.with_settings([f"stall_wave_periods={k}"]),
                           quiet=True, analyse=False)
    dt = RunDir(tmp_path / "gated").record().timestep
    ref_plain = plain[plain["stage"] == "reference"].iloc[0]
    ref_gated = gated[gated["stage"] == "reference"].iloc[0]
    assert ref_plain["hold_end"] == "stalled", "premise: without the gate rho0 stalls"
    assert ref_gated["hold_steps"] > ref_plain["hold_steps"]
    loaded, held = _periods_held(gated, dt)
    stalled = loaded["hold_end"] == "stalled"
    # The gate is tested at the step the row records, so the bound is exact up to rounding.
    assert np.all(held[stalled] >= k * (1 - 1e-9))
    # The compaction hold is not gated: it stalls as it did without the gate.
    comp_plain = plain[plain["stage"] == "compaction"]["hold_steps"].to_numpy()
    comp_gated = gated[gated["stage"] == "compaction"]["hold_steps"].to_numpy()
    np.testing.assert_array_equal(comp_plain, comp_gated)


def _blocks(lines: list[str]) -> dict[str, list[str]]:
    """The deck's blocks by their headers (``# --- NAME``), in order."""
    blocks, name = {}, None
    for ln in lines:
        if ln.startswith("# --- "):
            name = ln[len("# --- "):]
            blocks[name] = []
        elif name is not None:
            blocks[name].append(ln)
    return blocks


def test_ramps_can_relax_otherwise_than_holds(tmp_path):
    """ramp_relaxation="cundall" with viscous holds: every unit's own setup (its ramp, and
    the compaction hold that shares it) damps by Cundall; every hold's setup drags."""
    blocks = _blocks(_deck(tmp_path, 'relaxation="viscous"', 'ramp_relaxation="cundall"'))
    ramp = [b for name, b in blocks.items() if name.startswith("relaxation (frame")]
    hold = [b for name, b in blocks.items() if name.startswith("relaxation (hold)")]
    assert len(ramp) == TINY.protocol.n_compaction_frames + TINY.protocol.n_frames
    assert len(hold) == TINY.protocol.n_frames
    for b in ramp:
        assert any(ln.startswith("fix wadsim_damping all damping/cundall 0.5 0.5") for ln in b)
        assert not any("viscous" in ln for ln in b)
    for b in hold:
        assert any(ln.startswith("fix wadsim_drag all viscous") for ln in b)
        assert not any("damping/cundall" in ln for ln in b)
    # Without it the ramps relax as the holds do.
    same = _blocks(_deck(tmp_path / "same", 'relaxation="viscous"'))
    assert all(any(ln.startswith("fix wadsim_drag all viscous") for ln in b)
               for name, b in same.items() if name.startswith("relaxation ("))
    with pytest.raises(InputError, match="ramp_relaxation"):
        TINY.with_settings(['ramp_relaxation="fire"'])
    # The extra drag belongs to Cundall damping: viscous ramps cannot carry it.
    with pytest.raises(InputError, match="ramp_relaxation 'viscous'"):
        TINY.with_settings(['ramp_relaxation="viscous"', "drag_time=500.0"])
