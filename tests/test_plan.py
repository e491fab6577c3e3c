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


@pytest.mark.parametrize("settings, runs", [
    (['reference="unrelaxed"'],
     ["unrelaxed_rho0/seed1", "unrelaxed_rho0/seed2", "unrelaxed_rho0/seed3"]),
    (['reference="relaxed"'], ["relaxed_rho0/seed1", "relaxed_rho0/seed2"]),
    # Run after the fraction was set from the five above: an independent check (1.11x).
    (['reference="relaxed"', "reference_over_onset=3.0", "compaction_ratio=2.5"],
     ["relaxed_2rho0/seed1"])])
def test_the_fair_estimate_is_within_the_spread_of_its_committed_runs(settings, runs):
    """Wave-gated viscous holds end far inside their caps: the estimate for the fair
    preset uses their measured fraction. Checked against the steps the committed runs
    took (their last frame's step). 15 %: the estimate rests on the first five runs' mean
    fraction, around which they spread by −13 % to +12 % (the relaxed runs' rest-shape
    resets take a larger share of their caps than the frames' holds)."""
    import pandas as pd

    from wadsim.builder import HOLD_FRACTION, hold_fraction

    scene = Scene.preset("fair").with_settings(settings)
    assert hold_fraction(scene.protocol) < HOLD_FRACTION
    assert hold_fraction(Scene.preset("small").protocol) == HOLD_FRACTION   # Cundall
    root = Path(__file__).parent.parent / "docs" / "study_fair" / "bd"
    for run in runs:
        taken = int(pd.read_csv(root / run / "frames.csv")["step"].iloc[-1])
        assert run_steps(scene) == pytest.approx(taken, rel=0.15), run



#: The committed punch-drive runs of the L_p = 25 d scene (docs/attribution.md, the drive).
PUNCH_RUNS = Path(__file__).parent.parent / "docs" / "study_attribution" / "punch" / \
    "unrelaxed_rho0"
PUNCH_SEEDS = ["seed2", "seed3"]


@pytest.mark.parametrize("seed", PUNCH_SEEDS)
def test_the_punch_estimate_is_within_the_spread_of_its_committed_runs(seed):
    """Punch-driven wave-gated holds take their own share of their caps
    (PUNCH_GATED_HOLD_FRACTION, set from seed 2 alone): the estimate for the archived
    scene against the steps each run took. Seeds 1 and 3 ran after it was set, an
    independent check; 15 % as for the affine runs above."""
    import pandas as pd

    from wadsim.builder import GATED_HOLD_FRACTION, PUNCH_GATED_HOLD_FRACTION, hold_fraction
    from wadsim.rundir import RunDir

    run = RunDir(PUNCH_RUNS / seed)
    scene = run.scene()
    assert hold_fraction(scene.protocol) == PUNCH_GATED_HOLD_FRACTION > GATED_HOLD_FRACTION
    taken = int(pd.read_csv(run.path / "frames.csv")["step"].iloc[-1])
    assert run_steps(scene) == pytest.approx(taken, rel=0.15), seed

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
