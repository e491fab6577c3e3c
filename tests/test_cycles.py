"""Unload–reload cycles: the schedule, the deck's upward ramps, and the loop analysis
(dissipated energy, set density) against loops whose answers are known in closed form."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from wadsim.analysis.cycles import cycles_table, loop_work, set_density
from wadsim.errors import InputError
from wadsim.protocol import compression
from wadsim.protocol.frames import cycle_numbers
from wadsim.protocol.parameters import ProtocolParameters, gap_for_density, schedule

TOTAL, SIDE, START = 1000.0, 10.0, 100.0


def _frames(**kwargs):
    p = ProtocolParameters(compaction_ratio=2.0, n_frames=3, n_compaction_frames=1, **kwargs)
    return schedule(TOTAL, SIDE, START, 0.2, p, 0.05)


def test_cycles_go_up_to_the_strain_fraction_and_back_to_rho_max():
    frames = _frames(n_cycles=2, cycle_frames=3, unload_strain_fraction=0.25)
    plain = _frames()
    assert [f.stage for f in frames[:len(plain)]] == [f.stage for f in plain]
    assert [f.gap for f in frames[:len(plain)]] == [f.gap for f in plain]
    cycles = frames[len(plain):]
    assert [f.stage for f in cycles] == (["unload"] * 3 + ["reload"] * 3) * 2
    h0, h_max = gap_for_density(TOTAL, SIDE, 0.2), gap_for_density(TOTAL, SIDE, 0.4)
    # Strain 1 − h/h0 at the end of unloading is a quarter of the largest, 1 − h_max/h0.
    h_u = cycles[2].gap
    assert 1 - h_u / h0 == pytest.approx(0.25 * (1 - h_max / h0), rel=1e-12)
    assert cycles[5].gap == pytest.approx(h_max, rel=1e-12) and cycles[-1].gap == cycles[5].gap
    for f in cycles:
        assert f.density * f.gap == pytest.approx(TOTAL / SIDE**2, rel=1e-12)
        assert (f.ramp_distance < 0) == (f.stage == "unload")
        assert f.ramp_steps == int(np.ceil(abs(f.ramp_distance) / (0.01 * 0.05)))


def test_unloading_ramps_move_the_punch_up_and_count_its_work_negative():
    frame = _frames(n_cycles=1)[-5]
    assert frame.stage == "unload"
    lines = "\n".join(compression.ramp_lines(frame, 0.01))
    assert 'top_dz equal "ternary(' in lines          # up: the gap grows
    assert ", -0.01, 0)" in lines                      # downward speed negative
    down = "\n".join(compression.ramp_lines(_frames()[-1], 0.01))
    assert 'top_dz equal "-ternary(' in down and ", 0.01, 0)" in down


@pytest.mark.parametrize("kwargs, match", [
    ({"n_cycles": -1}, r"n_cycles must be an integer in \[0, 100\]"),
    ({"unload_strain_fraction": 1.0}, r"unload_strain_fraction must be in \[0, 1\)"),
    ({"cycle_frames": 0}, r"cycle_frames must be an integer in \[1, 1000\]"),
])
def test_bad_cycle_parameters(kwargs, match):
    with pytest.raises(InputError, match=match):
        ProtocolParameters(**kwargs)


def test_cycle_numbers_count_the_unloadings_begun():
    stages = ["compaction", "reference", "compression", "unload", "unload", "reload",
              "unload", "reload", "reload"]
    assert cycle_numbers(np.array(stages)).tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2]


def _loop(s_unload, s_reload, gaps, cycle=1):
    """A results-like table: the ρ_max frame, unloading to the top gap, reloading back."""
    h = np.concatenate([gaps, gaps[-2::-1]])
    s = np.concatenate([s_unload, s_reload[-2::-1]])
    stages = ["compression"] + ["unload"] * (len(gaps) - 1) + ["reload"] * (len(gaps) - 1)
    return pd.DataFrame({"stage": stages, "cycle": [0] + [cycle] * (2 * len(gaps) - 2),
                         "h_over_d": h, "rho_d2": 10.0 / h, "S_top_over_Ef": s,
                         "settled": True})


def test_an_elastic_loop_dissipates_nothing_and_sets_where_the_stress_vanishes():
    # S = k·(h* − h) for h < h*, 0 above, the same on both branches: the trapezoids of
    # the two branches cancel exactly, and S is linear where it crosses 1 % of S_max.
    gaps = np.linspace(5.0, 8.0, 7)
    stress = np.clip(2e-3 * (7.0 - gaps), 0, None)
    table = cycles_table(_loop(stress, stress, gaps), area=100.0)
    assert len(table) == 1
    row = table.iloc[0]
    assert row["dissipated_energy_over_Efd3"] == pytest.approx(0.0, abs=1e-18)
    h_set = 7.0 - 0.01 * 2e-3 * 2.0 / 2e-3          # S = 0.01·S_max = 0.01·2e-3·2
    assert row["rho_set_d2"] == pytest.approx(10.0 / h_set, rel=1e-12)
    assert row["S_max_over_Ef"] == pytest.approx(4e-3)
    assert row["rho_unloaded_d2"] == pytest.approx(10.0 / 8.0)
    assert row["closure"] == pytest.approx(0.0, abs=1e-15)


def test_a_frictional_loop_dissipates_the_enclosed_area():
    # Reloading needs c more stress than unloading at every gap between the ends: the loop
    # encloses c·(h_u − h_max)·L², less the two end trapezoids where the branches meet.
    gaps = np.linspace(5.0, 8.0, 4)
    unload = 1e-3 * (8.0 - gaps)
    c = 2e-4
    reload = unload + np.where((gaps > 5.0) & (gaps < 8.0), c, 0.0)
    area = 100.0
    table = cycles_table(_loop(unload, reload, gaps), area=area)
    dh = gaps[1] - gaps[0]
    expected = area * c * (gaps[-1] - gaps[0] - dh)      # c on the interior, c/2 at each end
    assert table.iloc[0]["dissipated_energy_over_Efd3"] == pytest.approx(expected, rel=1e-12)
    reload_work = loop_work(reload[::-1], gaps[::-1], area)
    assert table.iloc[0]["loss_factor"] == pytest.approx(expected / reload_work, rel=1e-12)
    # S falls to 1 % of S_max = 3e-3 between the gaps 7 (1e-3) and 8 (0), linearly.
    h_set = 7.0 + (1e-3 - 0.01 * 3e-3) / 1e-3
    assert table.iloc[0]["rho_set_d2"] == pytest.approx(10.0 / h_set, rel=1e-12)


def test_a_wad_that_stays_loaded_has_no_set_density_and_monotonic_runs_no_cycles():
    assert np.isnan(set_density([3.0, 2.0, 1.0], [5.0, 6.0, 7.0], [2.0, 10 / 6, 10 / 7]))
    table = pd.DataFrame({"stage": ["reference", "compression"], "cycle": [0, 0],
                          "h_over_d": [6.0, 5.0], "rho_d2": [1.0, 1.2],
                          "S_top_over_Ef": [0.0, 1.0], "settled": True})
    assert cycles_table(table, area=1.0).empty


# -- in LAMMPS -------------------------------------------------------------------------------

WOODPILE_SIDE, WOODPILE_LAYERS = 10.0, 4


#: Layer spacing of the woodpile: at a crossing each fibre lies in the groove between two
#: beads of the other (in-plane offsets b/2 = 0.25 d both ways), touching at d.
WOODPILE_SPACING = float(np.sqrt(1 - 2 * 0.25**2))
WOODPILE_HEIGHT = (WOODPILE_LAYERS - 1) * WOODPILE_SPACING + 1.0


def _woodpile(end_overlap: float = 0.0):
    """Straight fibres in layers that cross at right angles, 2 d apart, each layer
    resting on the one below, every crossing in the grooves between beads (a crossing
    over a bead would be a ball on a ball, which a frictionless fibre rolls off): a
    network whose equilibrium under the punch is unique, so an elastic loop closes. The
    fibres end against the lateral walls, which keeps each on its axis; with
    ``end_overlap`` [d] they press on them (the box is 2·end_overlap narrower), so that
    wall friction holds their ends as the layers move up and down. Returns the wad and
    its box side. (The accuracy benchmark's ``wadsim.fibres.geometry.woodpile`` has free
    fibre ends and mixed bead registries, along which its fibres can still slide.)"""
    from wadsim.fibres.wad import Wad

    b = 0.5
    side = WOODPILE_SIDE - 2 * end_overlap
    start = 0.5 - end_overlap
    along = start + b * np.arange(int(round((WOODPILE_SIDE - 1.0) / b)) + 1)
    fibres = []
    for layer in range(WOODPILE_LAYERS):
        z = 0.5 + layer * WOODPILE_SPACING
        for across in start + 0.25 + np.array([1.0, 3.0, 5.0, 7.0]):
            line = np.column_stack([along, np.full_like(along, across), np.full_like(along, z)])
            fibres.append(line if layer % 2 == 0 else line[:, [1, 0, 2]])
    return Wad.from_fibres(fibres, box=np.array([side, side, 5.0]), bead_spacing=b), side


def _build_woodpile(out, end_overlap: float = 0.0, settings=()) -> float:
    """Build the woodpile compressed from just below its height to 0.1 d into it, with
    one unload–reload cycle back to ρ0's gap (2 frames a branch); returns the box side."""
    from wadsim.builder import build
    from wadsim.scene import Scene

    wad, side = _woodpile(end_overlap)
    h0 = WOODPILE_HEIGHT - 0.03          # the punch presses every layer at ρ0
    scene = Scene().with_settings([
        f"box_side={side!r}", "bead_spacing=0.5", "persistence_length=10.0",
        f"total_length={wad.total_length!r}",
        f"reference_density={wad.total_length / (side**2 * h0)!r}",
        "generation_density=0.2", f"compaction_ratio={h0 / (WOODPILE_HEIGHT - 0.1)!r}",
        "n_frames=2", "n_compaction_frames=0", "n_cycles=1", "cycle_frames=2",
        "relax_steps=50000", "punch_speed=0.002", "residual_tolerance=0.005",
        "force_tolerance=0.005", "stall_fraction=1.0", *settings])
    build(scene, out, wad)
    return side


def _cycle_woodpile(out, end_overlap: float = 0.0, settings=()):
    """Build and run the woodpile (:func:`_build_woodpile`): its results and cycles."""
    from wadsim import run

    side = _build_woodpile(out, end_overlap, settings)
    results = run(out, quiet=True)
    return results, cycles_table(results, side**2)


@pytest.mark.lammps
@pytest.mark.slow
def test_an_elastic_network_cycles_on_a_closed_loop(tmp_path):
    results, table = _cycle_woodpile(tmp_path)
    assert len(table) == 1 and table["all_settled"].all()
    # Every frame settles to a force residual of 0.5 % of the mean contact force and
    # punches that agree to 0.5 %: the two branches at one gap are the same state to
    # about that, and the loop encloses about that fraction of the reloading work (at
    # the preset's 5 % residual they were 3 % apart).
    loop = table.iloc[0]
    assert loop["reload_work_over_Efd3"] > 0
    assert abs(loop["loss_factor"]) < 0.01 and abs(loop["closure"]) < 0.01
    s = results["S_top_over_Ef"].to_numpy()
    stages = results["stage"].to_numpy()
    unload, reload = (np.flatnonzero(stages == st) for st in ("unload", "reload"))
    assert s[unload[0]] == pytest.approx(s[reload[0]], rel=0.01)    # the same mid gap


@pytest.mark.lammps
@pytest.mark.slow
def test_a_frictional_loop_dissipates_more_the_higher_the_friction(tmp_path):
    # The woodpile's fibres press on the lateral walls at their ends (δ = 0.01 d, N =
    # 5e-4 E_f·d² each); as the layers move down and up with the punch, the ends slide
    # on the walls once the tangential spring reaches μ·N (μN/k_t = 8e-4 d at μ = 0.1,
    # 3e-3 d at 0.4, against strokes of 0.01-0.06 d), so each cycle dissipates about
    # μ·N times the sliding path: positive, and more at the higher μ.
    losses = {}
    for mu in (0.0, 0.1, 0.4):
        _, table = _cycle_woodpile(tmp_path / f"mu{mu:g}", end_overlap=0.01,
                                   settings=[f"friction={mu!r}", f"wall_friction={mu!r}"])
        assert len(table) == 1 and table["all_settled"].all()
        losses[mu] = table.iloc[0]
    # Without friction the pressed ends slide freely: the loop closes as before (measured
    # loss 3e-4 of the reloading work). The spring–slider estimate of the ends alone,
    # 4·μN·(A − μN/k_t) summed over the 32 ends with amplitudes A = 0.002-0.016 d from
    # the layers' share of the stroke, is 4e-5 E_f·d³ at μ = 0.1 and 1e-4 at 0.4
    # (measured: 2.7e-5 and 4.5e-5; the crossings' own friction stiffens the stack).
    work = {mu: row["dissipated_energy_over_Efd3"] for mu, row in losses.items()}
    assert abs(losses[0.0]["loss_factor"]) < 0.01
    assert work[0.1] > 10 * abs(work[0.0])
    assert 1e-5 < work[0.1] < 1e-4
    assert work[0.4] > 1.3 * work[0.1]


@pytest.mark.lammps
@pytest.mark.slow
def test_a_frictional_run_stopped_and_resumed_repeats_the_uninterrupted_one(tmp_path):
    # The contact history (tangential springs of bead pairs and walls) must travel with
    # the checkpoints: a resumed frictional run restarts from one, and any history lost
    # there would send it on another path.
    from conftest import stop_after_checkpoint

    from wadsim import run
    from wadsim.lammps import deck as deckmod
    from wadsim.protocol import compression

    rough = ["friction=0.4", "wall_friction=0.4"]
    whole, stopped = tmp_path / "whole", tmp_path / "stopped"
    for out in (whole, stopped):
        _build_woodpile(out, end_overlap=0.01, settings=rough)
    run(whole, quiet=True, analyse=False)
    stop_after_checkpoint(stopped, 2, timeout=120)
    run(stopped, quiet=True, analyse=False)
    for name in (compression.FRAMES_FILE, deckmod.THERMO_FILE):
        assert (stopped / name).read_bytes() == (whole / name).read_bytes(), name
