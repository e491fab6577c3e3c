"""The study planner (issue 17, item 2): its cost is the build's own estimate, its l_c the
measured ratio to the random-contact spacing, its choice the longest segments in budget."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import wadsim
from wadsim.errors import InputError
from wadsim.protocol.onset import MEASURED_ONSET_CONTACTS
from wadsim.scene import Scene
from wadsim.study.plan import LC_RANDOM_CONTACT_RATIO, best, plan, run_steps

#: Fibre per L_p of the planned test wads (the paper's is 1500): enough that the densest
#: frame leaves the punches more than a pressed fibre apart (with 60, 0.62 d: refused).
FIBRE_PER_LP = 150
BASE = Scene.preset("smoke").with_settings(["protocol_check=false", "n_frames=4",
                                           "relax_steps=2000", "compaction_relax_steps=500"])


def test_run_steps_is_the_build_estimate(tmp_path):
    """Without a wad, from the generation height: the build, with its wad, starts the
    top punch at the highest bead instead, a few d lower, which only shortens the first
    ramp (at 0.003 d per 0.1 time unit, ~3,000 steps per d of ~170,000 in all)."""
    scene = BASE.with_settings(["total_length=300", "box_side=12", "onset_density=0.1308"])
    with pytest.raises(InputError, match="run_steps needs a scene whose rho0 is known"):
        run_steps(BASE.with_settings(["total_length=300", "box_side=12"]))
    record = wadsim.build(scene, tmp_path / "run")
    gap = scene.generation.height + 0.6 - record.top_start
    per_d = 1 / (scene.protocol.punch_speed * record.timestep)
    assert run_steps(scene) == pytest.approx(record.expected_steps, abs=gap * per_d + 2)


#: Every committed run that build plans by measured hold shares: the wave-gated holds of
#: the fair protocol (the affine studies at L_p = 20 and 25 d, the three cases each, the
#: punch-driven runs and the L_p = 35 d run, which the shares were not fitted to) and the
#: settling runs (the same holds with a minimum length).
DOCS = Path(__file__).parent.parent / "docs"
SHARE_PLANNED_RUNS = sorted(str(p.relative_to(DOCS)) for pattern in (
    "study_fair/bd/*/seed*", "study_fair25/*/seed*", "study_attribution/punch/*/seed*",
    "study_attribution/settling/*/seed*", "study_attribution/lp35/*/seed*",
    "study_attribution/b05/*/seed*", "study_attribution/punch_relaxed_2rho0/*/seed*")
    for p in DOCS.glob(pattern))


def test_hold_shares_follow_the_protocol():
    from wadsim.builder import (GATED_HOLD_SHARES, HOLD_FRACTION, SETTLE_HOLD_SHARES,
                                HoldShares, hold_shares)

    fair = Scene.preset("fair")
    assert hold_shares(fair.protocol) == GATED_HOLD_SHARES["affine"]
    assert hold_shares(fair.with_settings(['compression_drive="punch"']).protocol) == \
        GATED_HOLD_SHARES["punch"]
    assert hold_shares(Scene.preset("small").protocol) == HoldShares.uniform(HOLD_FRACTION)
    assert hold_shares(fair.with_settings(["settle_wave_periods=2"]).protocol) == \
        SETTLE_HOLD_SHARES


@pytest.mark.parametrize("run", SHARE_PLANNED_RUNS)
def test_the_estimate_is_within_the_spread_of_its_committed_runs(run):
    """Wave-gated viscous holds take a share of their caps by kind: the reference most,
    the later frames least. The estimate for each archived run (its own frames and caps)
    against the steps it took (its last frame's step). Within 30 % of the estimate: the
    shares are these runs' means, around which the reference's share alone spreads from 0.48 to 0.83 of a cap;
    the relaxed-at-2 rho0 runs, whose denser reference and frames settle fastest, lie
    lowest (0.74-0.84 of the estimate; with punches 0.80-0.81). The settling runs' minimum holds have shares of
    their own (seed 1's, so that seed 2, when archived, is the check that does not fit
    itself). The b = d/2 run, at half the timestep and twice the caps in steps, took 1.20×
    its estimate (566,000 steps): its later holds were 0.95-1.65× the 25 d seeds' mean in τ."""
    import pandas as pd

    from wadsim.builder import expected_steps, hold_shares
    from wadsim.rundir import RunDir

    archive = RunDir(DOCS / run)
    record = archive.record()
    expected = expected_steps(record.frames, record.total_steps,
                              hold_shares(archive.scene().protocol))
    taken = int(pd.read_csv(archive.path / "frames.csv")["step"].iloc[-1])
    assert 0.7 < taken / expected < 1.3, run


def test_run_steps_uses_the_protocols_shares():
    """The planner's steps are the build's estimate with the same shares."""
    from wadsim.builder import HOLD_FRACTION
    from wadsim.rundir import RunDir

    scene = RunDir(DOCS / "study_fair25/unrelaxed_rho0/seed1").scene()
    assert run_steps(scene) < run_steps(scene, fraction=HOLD_FRACTION)


def test_plan_rows_follow_the_dimensionless_groups():
    table = plan(1e9, BASE, [8, 12], fibre_per_lp=FIBRE_PER_LP, reference_over_onset=1.2)
    n_hi = MEASURED_ONSET_CONTACTS[1]
    for _, row in table.iterrows():
        assert row["box_side"] == 5 * row["persistence_length"]
        # ρ_on = n_on/(π/2·L_f); ρ0 = r·ρ_on; l_c = 1/(π/2·ρ0) within the measured ratio.
        assert row["onset_density"] == pytest.approx(
            n_hi / (math.pi / 2 * row["mean_fibre_length"]), rel=1e-12)
        assert row["reference_density"] == pytest.approx(1.2 * row["onset_density"])
        assert row["contacts_at_rho0"] == pytest.approx(1.2 * n_hi)
        assert row["lc_rho0_over_d"] == pytest.approx(
            2 / (math.pi * row["reference_density"]), rel=1e-12)
        assert row["lc_rho0_lo"] == pytest.approx(LC_RANDOM_CONTACT_RATIO[0] *
                                                  row["lc_rho0_over_d"])
    assert table["fits_budget"].all()


def test_fibres_too_short_for_a_loaded_reference_are_marked_not_run():
    # L_p = 2 d: fibres of ~8 d would need ρ0 above the densest a scene allows.
    (row,) = plan(1e9, BASE, [2], fibre_per_lp=FIBRE_PER_LP).to_dict("records")
    assert not row["feasible"] and not row["fits_budget"]
    assert "reference_density" in row["note"] and math.isnan(row["study_core_hours"])


def test_best_is_the_longest_segments_within_budget():
    table = plan(1e9, BASE, [8, 12], fibre_per_lp=FIBRE_PER_LP)
    assert table["study_core_hours"].iloc[1] > table["study_core_hours"].iloc[0]
    between = float(table["study_core_hours"].mean())
    tight = plan(between, BASE, [8, 12], fibre_per_lp=FIBRE_PER_LP)
    assert tight["fits_budget"].tolist() == [True, False]
    assert best(tight)["persistence_length"] == 8
    assert best(plan(1e-9, BASE, [8], fibre_per_lp=FIBRE_PER_LP)) is None
    with pytest.raises(InputError, match="budget_core_hours"):
        plan(0, BASE, [8])


def test_the_proposed_keys_build_a_scene_squeezed_affinely():
    from wadsim.study.plan import scene_settings

    (row,) = plan(1e9, BASE, [12], fibre_per_lp=FIBRE_PER_LP).to_dict("records")
    settings = scene_settings(row, reference_over_onset=1.5)
    scene = BASE.with_settings(settings + [f"onset_density={row['onset_density']!r}"])
    assert scene.protocol.compaction_drive == "affine"
    assert scene.protocol.compression_drive == "affine"
    assert scene.generation.reference_density == pytest.approx(1.5 * row["onset_density"])
