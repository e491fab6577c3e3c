"""The declared conditions of the attribution study (scripts/conditions/*.toml) change
what they name and nothing else: each against the L_p = 25 d study's committed scene of
the same seed, key by key, and, where ρ0 follows an onset they measure, by that study's
own scan (the method its onset came from)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from wadsim.scene import Scene
from wadsim.study.study import Study

ROOT = Path(__file__).parent.parent
CONDITIONS = ROOT / "scripts" / "conditions"
STUDIES = ROOT / "docs" / "study_fair25"
STUDY = STUDIES / "unrelaxed_rho0"
SCAN = ROOT / "docs" / "bench" / "onset" / "scans" / "lp25_box125_affine_b1" / "seed_1"
#: The keys ρ0's onset sets (measured anew where a condition scans, so they differ).
ONSET_KEYS = {"onset_density", "reference_density"}
#: The keys a change of scale moves: the lengths tied to L_p and the generation density.
SCALE_KEYS = {"persistence_length", "box_side", "total_length", "generation_density"}
#: What each condition may change against the study, beyond the seed's own wad.
CHANGED = {
    "lp35": SCALE_KEYS | {"relax_time"} | ONSET_KEYS,
    "lp50": SCALE_KEYS | {"relax_time"} | ONSET_KEYS,
    "b05": {"bead_spacing"},
    "punch_relaxed_2rho0": {"compression_drive"},
    # The cap too (the cut wad creeps past the study's), and the range: the study's
    # first 10 frames (scripts/conditions/fibre62.toml).
    "fibre62": {"max_fibre_length", "relax_time", "compaction_ratio", "n_frames"}
    | ONSET_KEYS,
}


#: The onset scans of declared conditions, made and committed: their ρ0 is given from
#: them (``onset_density``), so the condition no longer scans.
SCANNED = {"lp35": ROOT / "docs" / "bench" / "onset" / "scans" / "lp35_box175_affine_b1"}


def _scan(name: str) -> Scene:
    """The scan a condition's onset comes from: the committed one, or the one it runs."""
    if name in SCANNED:
        return Scene.load(SCANNED[name] / "seed_1" / "scene.toml")
    return Study.load(CONDITIONS / f"{name}.toml").scan_base().onset_scan()


def _same(x, y) -> bool:
    # A derived float (a scan's compaction ratio, ρ_last/ρ0) may differ in its last digit
    # from one numpy to the next; 1e-12 is far below any key's declared precision.
    if isinstance(x, float) and isinstance(y, float):
        return math.isclose(x, y, rel_tol=1e-12)
    return x == y


def _differences(a: Scene, b: Scene) -> set[str]:
    fa, fb = a.to_flat(), b.to_flat()
    return {k for k in fa.keys() | fb.keys() if not _same(fa.get(k), fb.get(k))}


def test_every_declared_condition_is_tested():
    assert sorted(p.stem for p in CONDITIONS.glob("*.toml")) == sorted(CHANGED)


def _case(study: Study) -> str:
    """A condition is one of the study's cases, varied: its one case, by that case's name."""
    (case,) = study.cases
    return case


@pytest.mark.parametrize("name", sorted(CHANGED))
def test_a_condition_changes_only_what_it_names(name):
    """Against the study's scene of the same case and seed (the unrelaxed one, or the
    relaxed one the condition names)."""
    study = Study.load(CONDITIONS / f"{name}.toml")
    case = _case(study)
    assert (STUDIES / case).is_dir() and len(study.seeds) >= 2
    for seed in study.seeds[:2]:
        committed = Scene.load(STUDIES / case / f"seed{seed}" / "scene.toml")
        assert _differences(study.scene(case, seed), committed) == CHANGED[name]


def test_a_shorter_range_keeps_the_studys_frames():
    """fibre62 ends at the study's tenth frame: the frames from ρ0 are log-spaced to
    compaction_ratio × ρ0 (wadsim.protocol.parameters.schedule), so its densities over
    ρ0 are the study's first ten, 7^(k/11), to the 5 digits declared."""
    import numpy as np

    short = Study.load(CONDITIONS / "fibre62.toml").scene("unrelaxed_rho0", 1).protocol
    study = Scene.load(STUDY / "seed1" / "scene.toml").protocol
    np.testing.assert_allclose(
        np.geomspace(1, short.compaction_ratio, short.n_frames),
        np.geomspace(1, study.compaction_ratio, study.n_frames)[:10], rtol=1e-4)


@pytest.mark.parametrize("name", ["lp35", "lp50"])
def test_a_scale_condition_scales_every_length_the_paper_ties_to_lp(name):
    """Box 5 L_p and 1500 L_p of fibre (the paper's), ρ·L_p² at generation as at 25 d
    (the same wad in units of L_p, to the 4 digits declared), the hold cap the same
    fraction of the deck's slowest-wave period T0 at ρ0 as the 25 d study's (T0 measured
    at each scale, docs/bench/wave_hold_model.csv; within 1 %, the caps being rounded to
    the hundred τ), the scan's cap scaled as the holds'."""
    import pandas as pd

    study = Study.load(CONDITIONS / f"{name}.toml")
    committed = Scene.load(STUDY / "seed1" / "scene.toml")
    g, g25 = study.base.generation, committed.generation
    ratio = g.persistence_length / g25.persistence_length
    assert g.box_side == 5 * g.persistence_length
    assert g.total_length == 1500 * g.persistence_length
    assert g.generation_density * ratio ** 2 == pytest.approx(g25.generation_density,
                                                               rel=1e-4)
    periods = pd.read_csv(ROOT / "docs" / "bench" / "wave_hold_model.csv")
    period = periods.groupby("persistence_length_over_d")["T0_deck_over_tau"].mean()
    cap_over_period_25 = committed.protocol.relax_time / period[25.0]
    assert study.base.protocol.relax_time / period[g.persistence_length] == \
        pytest.approx(cap_over_period_25, rel=0.01)
    scan, scan25 = _scan(name), Scene.load(SCAN / "scene.toml")
    assert scan.protocol.relax_time / scan25.protocol.relax_time == pytest.approx(
        study.base.protocol.relax_time / committed.protocol.relax_time, rel=0.01)


@pytest.mark.parametrize("name", ["lp35", "lp50"])
def test_a_condition_that_measures_its_onset_uses_the_studys_scan(name):
    """The scan this condition runs (or ran) and the one the 25 d study's onset came from
    differ in scale alone: the same frames in units of L_p (first at 1.1 x the generation
    density, 2^(1/4) apart), the same holds, timestep and stall, the cap scaled (above).
    An onset belongs to the way it was measured, so ρ0/onset is the same only so. A
    committed scan may end sooner (fewer frames, the same first ones), and its onset is
    the one the condition gives."""
    study = Study.load(CONDITIONS / f"{name}.toml")
    scan, scan25 = _scan(name), Scene.load(SCAN / "scene.toml")
    scale = SCALE_KEYS | {"reference_density", "seed"}
    shorter = {"compaction_ratio", "n_frames"} if name in SCANNED else set()
    assert _differences(scan, scan25) - scale - shorter == {"relax_time", "ramp_relaxation"}
    # None relaxes the ramps as the holds: the same Cundall ramps.
    assert scan25.protocol.ramp_relaxation is None
    assert scan.protocol.ramp_relaxation == scan.protocol.relaxation == "cundall"
    ratio = scan.generation.persistence_length / scan25.generation.persistence_length
    assert scan.generation.reference_density * ratio ** 2 == pytest.approx(
        scan25.generation.reference_density, rel=1e-4)
    # The scan's frames are the 25 d scan's first ones: ρ_k = ρ_0·c^(k/(n-1)).
    assert scan.protocol.compaction_ratio ** (1 / (scan.protocol.n_frames - 1)) == \
        pytest.approx(scan25.protocol.compaction_ratio ** (1 / (scan25.protocol.n_frames - 1)))
    if name in SCANNED:
        import pandas as pd

        onset = pd.read_csv(SCANNED[name] / "onset.csv")
        assert list(onset["seed"]) == [1]         # as the 25 d study's: seed 1's scan
        assert not study.needs_onset()
        assert study.base.generation.onset_density == pytest.approx(
            onset["onset_density"].iloc[0], rel=1e-4)
    else:
        assert study.needs_onset()


#: Each committed run of a declared condition, by the declaration's name, with the
#: realizations it has so far (docs/attribution.md says which are still to run).
COMMITTED = {"fibre62": (ROOT / "docs" / "study_attribution" / "fibre62" / "unrelaxed_rho0", 3),
             "lp35": (ROOT / "docs" / "study_attribution" / "lp35" / "unrelaxed_rho0", 2),
             "b05": (ROOT / "docs" / "study_attribution" / "b05" / "unrelaxed_rho0", 1),
             "punch_relaxed_2rho0": (ROOT / "docs" / "study_attribution" / "punch_relaxed_2rho0"
                                     / "relaxed_2rho0", 2)}


@pytest.mark.parametrize("name", sorted(COMMITTED))
def test_the_committed_runs_are_the_declared_condition(name):
    """Every archived realization was built from its task's scene exactly, so that the
    tables under docs/ are the condition as declared (and `study run` makes them again)."""
    study = Study.load(CONDITIONS / f"{name}.toml")
    folder, realizations = COMMITTED[name]
    runs = sorted(folder.glob("seed*"))
    assert len(runs) == realizations
    for run in runs:
        seed = int(run.name.removeprefix("seed"))
        assert seed in study.seeds
        assert Scene.load(run / "scene.toml").to_flat() == \
            study.scene(_case(study), seed).to_flat(), run
