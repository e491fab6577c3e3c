"""The load-bearing onset (issue 17, item 1): its definition on frames tables, the scan's
scene, the scene keys that put ρ0 relative to it, and, on LAMMPS runs, that build
resolves them and that a scan of the smoke wad agrees with the transmission curve of the
smoke preset's own full run."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib

import numpy as np
import pandas as pd
import pytest

import wadsim
from wadsim.builder import OnsetPending, pending_scene
from wadsim.errors import InputError
from wadsim.onset import measure_onset, onset_summary
from wadsim.protocol.frames import load_bearing_from, transmission
from wadsim.protocol.onset import (ONSET_SPACING, ONSET_STALL_FRACTION, ONSET_START_FACTOR,
                                   combined_onset, contacts_per_fibre, onset_from_frames,
                                   scan_densities)
from wadsim.rundir import BuildRecord, RunDir
from wadsim.scene import Scene


def _frames(rho, share, top=1e-6):
    rho = np.asarray(rho, float)
    top = np.full(len(rho), top) if np.isscalar(top) else np.asarray(top, float)
    return pd.DataFrame({"rho_d2": rho, "S_top_over_Ef": top,
                         "S_bottom_over_Ef": top * np.asarray(share, float)})


def test_random_contact_law_counts_the_contacts_of_random_rods():
    """Toll's law against a count: 16 boxes of 500 isotropic rods 20 d long at ρ·d² 0.08,
    every touching pair found by the exact segment distance (tests/random_rods.py), the
    rods' ends' share of the excluded volume taken off. ~12,000 pairs: the mean's
    standard error is ~1.1 %, so 5 % is four of them."""
    from random_rods import count_crossings, end_contacts

    rng = np.random.default_rng(2026)
    length, box, n_rods, n_boxes = 20.0, 50.0, 500, 16
    pairs = sum(count_crossings(n_rods, length, box, rng)[0] for _ in range(n_boxes))
    others = (n_rods - 1) / box**3                  # partners' number density [d⁻³]
    per_fibre = 2 * pairs / (n_boxes * n_rods) - end_contacts(others, length)
    assert contacts_per_fibre(others * length, length) == pytest.approx(per_fibre, rel=0.05)


def test_onset_is_where_every_denser_frame_carries_load():
    # The transmission swings across the threshold near the onset (as measured on the
    # smoke wad): the first frame above it (0.6) is not the onset, the one after the
    # last frame below it is.
    rho = 0.05 * ONSET_SPACING ** np.arange(7)
    onset = onset_from_frames(_frames(rho, [0, 0.1, 0.6, 0.3, 0.55, 0.9, 1.0]), 16.0)
    assert onset.density == pytest.approx(rho[4], rel=1e-15)
    assert onset.lower == pytest.approx(rho[3], rel=1e-15)
    assert onset.transmission == pytest.approx(0.55)
    assert onset.contacts_per_fibre == pytest.approx(contacts_per_fibre(rho[4], 16.0))
    assert onset.n_frames == 7


def test_onset_edges():
    rho = [0.1, 0.12, 0.14]
    # Load-bearing throughout: the onset is at or below the first frame.
    onset = onset_from_frames(_frames(rho, [0.7, 0.8, 0.9]), 10.0)
    assert onset.density == 0.1 and math.isnan(onset.lower)
    # Not at the densest frame: no onset in the scan.
    assert onset_from_frames(_frames(rho, [0.7, 0.8, 0.2]), 10.0) is None
    # A frame where the top punch feels nothing transmits nothing (not NaN = unknown).
    onset = onset_from_frames(_frames(rho, [1.0, 1.0, 1.0], top=[0.0, 1e-6, 1e-6]), 10.0)
    assert onset.density == 0.12
    # The same definition as the report's, which it shares its threshold with.
    t = _frames(rho, [0.2, 0.8, 0.9]).assign(stage="compression")
    assert load_bearing_from(t.assign(transmission=transmission(t))) == \
        onset_from_frames(t, 10.0).density


def test_the_onset_says_whether_its_frame_settled():
    rho = [0.1, 0.12, 0.14]
    frames = _frames(rho, [0.2, 1.7, 1.0])
    assert onset_from_frames(frames, 10.0).settled is None       # no settle test recorded
    creeping = onset_from_frames(frames.assign(settled=[False, False, True]), 10.0)
    assert creeping.density == 0.12 and creeping.settled is False
    assert onset_from_frames(frames.assign(settled=[False, True, True]), 10.0).settled
    # The summary names the seed whose onset frame crept; a settled one is not named.
    table = pd.DataFrame({"seed": [1, 2], "onset_density": [0.12, 0.12],
                          "onset_lower": [0.1, 0.1], "settled": [False, True],
                          "contacts_per_fibre": [2.0, 2.0]})
    lines = [ln for ln in onset_summary(table).splitlines() if "did not settle" in ln]
    assert len(lines) == 1 and lines[0].startswith("seeds [1]:")


def test_scan_densities():
    rho = scan_densities(0.05, 0.6)
    assert rho[0] == pytest.approx(0.055, rel=1e-12)
    np.testing.assert_allclose(rho[1:] / rho[:-1], ONSET_SPACING, rtol=1e-12)
    # It ends within one spacing below 8x the generation density.
    assert 0.4 / ONSET_SPACING < rho[-1] <= 0.4
    assert scan_densities(0.05, 0.2)[-1] <= 0.2          # capped by the densest allowed
    with pytest.raises(InputError, match="generation_density"):
        scan_densities(0.3, 0.35)
    # From a later start: the same spacing and end, the loose frames left out.
    later = scan_densities(0.05, 0.6, min_density=0.15)
    assert later[0] == 0.15 and 0.4 / ONSET_SPACING < later[-1] <= 0.4
    np.testing.assert_allclose(later[1:] / later[:-1], ONSET_SPACING, rtol=1e-12)
    with pytest.raises(InputError, match=r"^min_density must be below 0.336"):
        scan_densities(0.05, 0.6, min_density=0.35)


def test_a_scan_from_a_later_density_squeezes_the_same_wad_there_in_one_ramp():
    """min_density: the scan's first frame, and ρ0 of its scene, is there; the frames
    before it are not made; below the default start or with no second frame, it is
    refused by name."""
    scene = Scene.preset("smoke")
    g = scene.generation
    full = scene.onset_scan()
    later = scene.onset_scan(min_density=2 * ONSET_START_FACTOR * g.generation_density)
    assert later.generation.reference_density == pytest.approx(
        2 * ONSET_START_FACTOR * g.generation_density, rel=1e-12)
    assert later.generation.generation_density == g.generation_density   # the same wad
    assert later.generation.seed == g.seed
    assert later.protocol.n_compaction_frames == 0
    assert later.protocol.n_frames < full.protocol.n_frames
    with pytest.raises(InputError, match=r"^min_density must be in \["):
        scene.onset_scan(min_density=g.generation_density)


def test_combined_onset():
    table = pd.DataFrame({"onset_density": [0.1, 0.12, 0.14],
                          "onset_lower": [0.08, 0.1, 0.12]})
    c = combined_onset(table)
    assert c["mean"] == pytest.approx(0.12)
    assert c["se"] == pytest.approx(0.02 / math.sqrt(3))     # sd of 0.1, 0.12, 0.14 is 0.02
    assert (c["max"], c["lower"]) == (0.14, 0.12)
    assert math.isnan(combined_onset(table.iloc[:1])["se"])
    # A scan load-bearing from its first frame brackets nothing: its lower end is NaN.
    table.loc[2, "onset_lower"] = math.nan
    assert combined_onset(table)["lower"] == 0.1
    assert math.isnan(combined_onset(table.iloc[2:])["lower"])


# -- the scene keys ------------------------------------------------------------------------

BASE = Scene.preset("smoke").with_settings(["generation_density=0.05",
                                           "reference_density=0.12"])


def test_reference_over_onset_resolves_rho0():
    unresolved = BASE.with_settings(["reference_over_onset=1.5"])
    assert not unresolved.resolved and unresolved.generation.reference_density is None
    resolved = unresolved.with_onset(0.12)
    assert resolved.resolved
    assert resolved.generation.reference_density == pytest.approx(0.18, rel=1e-12)
    assert resolved.without_onset() == unresolved
    # scene.toml of a resolved scene reads back as the same scene (ρ0 written and implied).
    assert Scene.from_mapping(tomllib.loads(resolved.to_toml())) == resolved
    given = BASE.with_settings(["reference_over_onset=2", "onset_density=0.1"])
    assert given.generation.reference_density == pytest.approx(0.2)
    # A reference_density given later replaces the onset-relative ρ0.
    plain = given.with_settings(["reference_density=0.15"])
    assert plain.generation.reference_density == 0.15
    assert plain.generation.reference_over_onset is None


@pytest.mark.parametrize("settings, message", [
    (["reference_over_onset=0.5"], r"reference_over_onset must be in \[1, 100\]"),
    (["onset_density=0.1"], "onset_density is used only with reference_over_onset"),
    (["reference_over_onset=10", "onset_density=0.1"], "at most 0.5"),
    (["reference_over_onset=1.5", "onset_density=0.1", "reference_density=0.2"],
     "both set rho0"),
    (["reference_over_onset=1.5", "rho_max_d2=0.3"], "rho_max_d2 needs a known rho0"),
])
def test_reference_over_onset_errors(settings, message):
    with pytest.raises(InputError, match=message):
        BASE.with_settings(settings)


def test_reference_over_onset_needs_the_generation_density():
    with pytest.raises(InputError, match="needs generation_density"):
        Scene().with_settings(["reference_over_onset=1.5"])


def test_the_scan_compacts_the_same_wad():
    scene = BASE.with_settings(["reference_over_onset=1.5", "seed=4", "n_cycles=2"])
    scan = scene.onset_scan()
    g, s = scene.generation, scan.generation
    assert {k: v for k, v in s.to_dict().items() if "reference" not in k
            and k != "onset_density"} == \
        {k: v for k, v in g.to_dict().items() if "reference" not in k
         and k != "onset_density"}
    assert s.reference_density == pytest.approx(scan_densities(0.05, 1.0)[0])
    p = scan.protocol
    assert (p.n_compaction_frames, p.protocol_check, p.reference, p.n_cycles) == \
        (0, False, "unrelaxed", 0)
    assert p.compaction_ratio == pytest.approx(ONSET_SPACING ** (p.n_frames - 1), rel=1e-12)
    assert p.stall_fraction == ONSET_STALL_FRACTION
    assert p.relax_steps == scene.protocol.relax_steps


def test_the_scan_can_end_early():
    scene = BASE.with_settings(["reference_over_onset=1.5"])
    full, short = scene.onset_scan(), scene.onset_scan(max_density=0.1)

    def rho(scan):
        p = scan.protocol
        return scan.generation.reference_density * \
            p.compaction_ratio ** (np.arange(p.n_frames) / (p.n_frames - 1))
    # The same frames as the full scan's, those up to 0.1 (0.055 x 2^(k/4): k = 0-3).
    np.testing.assert_allclose(rho(short), rho(full)[:4], rtol=1e-12)
    assert rho(short)[-1] <= 0.1 < rho(full)[4]
    # Two frames at least, the onset's bracket; the message names the key and its range.
    with pytest.raises(InputError, match=r"max_density must be in \(0.0654"):
        scene.onset_scan(max_density=0.06)


def test_an_older_build_record_reads_without_onset(tmp_path):
    record = wadsim.build(BASE.with_settings(["n_frames=2", "n_compaction_frames=0"]),
                          tmp_path / "a")
    data = json.loads(record.to_json())
    data.pop("record_digest")                 # older records had neither
    assert data.pop("onset") is None
    assert BuildRecord.from_json(json.dumps(data)).onset is None


def test_the_smoke_preset_starts_at_a_multiple_of_its_onset():
    g = Scene.preset("smoke").generation
    assert g.reference_over_onset == 1.5
    assert g.reference_density == pytest.approx(1.5 * g.onset_density, rel=1e-12)


# -- on LAMMPS runs ------------------------------------------------------------------------

#: A small wad (300 d of fibre in a 12 d box): a scan of a few seconds.
TINY = Scene.preset("smoke").with_settings([
    "box_side=12.0", "total_length=300.0", "persistence_length=5.0", "punch_speed=0.02",
    "relax_steps=4000", "compaction_relax_steps=2000", "n_frames=2",
    "n_compaction_frames=0", "compaction_ratio=1.5", "generation_density=0.05",
    "reference_over_onset=1.2",
    "onset_density=0.1", "protocol_check=false"])


def test_build_runs_no_dynamics_for_a_scene_that_waits_for_its_onset(tmp_path, monkeypatch):
    # build only writes files: LAMMPS started from anywhere in the package fails this test.
    def no_lammps(*args, **kwargs):
        raise AssertionError("build started LAMMPS")

    import wadsim.lammps.runner as runner
    import wadsim.pipeline as pipeline

    monkeypatch.setattr(runner, "run_deck", no_lammps)
    monkeypatch.setattr(pipeline, "run_deck", no_lammps)
    unresolved = TINY.without_onset()
    out = tmp_path / "run"
    pending = wadsim.build(unresolved, out)
    assert isinstance(pending, OnsetPending) and pending.scan_dir == out / "onset"
    scan = RunDir(out / "onset")
    assert scan.scene() == unresolved.onset_scan() and not scan.has_run()
    # The folder waits: no build record, and scene.toml is the scene as given, read back.
    assert not RunDir(out).is_built()
    assert pending_scene(RunDir(out)) == unresolved
    # Built again before the scan has run: the same wait, the scan left as it was.
    digest = scan.record().inputs_digest
    assert isinstance(wadsim.build(unresolved, out), OnsetPending)
    assert RunDir(out / "onset").record().inputs_digest == digest
    # Another scene's scan is not taken for this one's.
    with pytest.raises(InputError, match="onset scan of another scene"):
        wadsim.build(unresolved.with_settings(["seed=8"]), out)


@pytest.mark.lammps
@pytest.mark.slow
def test_run_measures_the_onset_its_build_waits_for(tmp_path):
    unresolved = TINY.without_onset()
    out = tmp_path / "run"
    assert isinstance(wadsim.build(unresolved, out), OnsetPending)
    # `run -o OUT` with no scene: the scene the build waits with.
    wadsim.pipeline.run_compression(out, quiet=True, warn=False)
    scan = RunDir(out / "onset")
    assert scan.is_complete()
    onset = onset_from_frames(scan.frames(), scan.record().total_length /
                              scan.record().n_fibres)
    # The stage's artefact, and build.json's record of it.
    artefact = json.loads((out / "onset" / "onset.json").read_text())["onset"]
    assert artefact["density"] == pytest.approx(onset.density, rel=1e-12)
    record = RunDir(out).record()
    assert record.onset["source"] == "scan of this wad"
    assert record.onset["density"] == pytest.approx(onset.density, rel=1e-12)
    assert record.reference_density == pytest.approx(1.2 * onset.density, rel=1e-12)
    built = RunDir(out).scene()
    assert built.generation.onset_density == pytest.approx(onset.density, rel=1e-12)
    # The scan compacted this very wad.
    np.testing.assert_array_equal(RunDir(out).wad().positions, scan.wad().positions)
    # Running the folder with the scene it was built from is running the same scene.
    wadsim.pipeline.run_compression(out, unresolved, quiet=True, warn=False)
    # --force removes the scan with the run.
    wadsim.build(TINY, out, force=True)
    assert not (out / "onset").exists()
    assert RunDir(out).record().onset == {"density": 0.1, "source": "given"}


@pytest.mark.lammps
@pytest.mark.slow
def test_the_onset_scan_agrees_with_the_full_run(smoke_run, tmp_path):
    """The scan of the smoke wad against the transmission curve of the smoke preset's own
    run (its compaction frames, held for 10,000 steps, then its frames from ρ0): they are
    different protocols (frames, holds, punch travel), so they agree to within one frame
    spacing of the coarser of the two, the full run's, or the onset is not a property of
    the wad."""
    scene = RunDir(smoke_run).scene()
    # The scan ends at 0.25, above the full run's onset (0.13-0.15) by more than two of
    # its frame spacings: its denser frames cost the most, and leaving them out could
    # only lower the onset if one of them lost load again, which the comparison with the
    # full run's frames (to 0.39) would show.
    table = measure_onset(scene, tmp_path / "scan", max_density=0.25)
    scan = float(table["onset_density"].iloc[0])
    frames = RunDir(smoke_run).frames()
    frames = frames.assign(transmission=transmission(frames))
    full = load_bearing_from(frames)
    rho = frames["rho_d2"].to_numpy()
    spacing = float(np.max(rho[1:] / rho[:-1]))
    assert full is not None and np.isfinite(scan)
    assert abs(math.log(scan / full)) <= math.log(spacing) + 1e-12, (scan, full, spacing)
    # The preset's reference, 1.5 x the onset measured over five seeds, bears load.
    ref = frames[frames["stage"] == "reference"]
    assert float(ref["transmission"].iloc[0]) >= 0.5
    assert (tmp_path / "scan" / "onset.csv").is_file()


def test_the_outlook_compares_contacts_per_fibre_with_the_onsets_measured():
    from wadsim.protocol.onset import MEASURED_ONSET_CONTACTS, load_bearing_outlook

    lo, hi = MEASURED_ONSET_CONTACTS
    # The paper's rho0 with fibres of 237 d: 0.5π·2.93e-3·237 = 1.09 contacts per fibre.
    text = load_bearing_outlook(2.93e-3, 237.0)
    assert text.startswith("1.09 contacts per fibre") and "not expected to carry load" in text
    # ... which these fibres reach at hi/(π/2·237).
    assert f"{hi / (math.pi / 2 * 237.0):.3g}" in text
    assert "expected to carry load there" in load_bearing_outlook(
        1.01 * hi / (math.pi / 2 * 16.0), 16.0)
    assert "near the onset" in load_bearing_outlook(0.5 * (lo + hi) / (math.pi / 2 * 16.0),
                                                     16.0)


@pytest.mark.slow
def test_build_of_the_paper_preset_says_its_reference_is_a_pile(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "wadsim", "build", "--preset", "paper",
                           "-o", str(tmp_path / "paper")], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    record = RunDir(tmp_path / "paper").record()
    n = contacts_per_fibre(2.93e-3, record.total_length / record.n_fibres)
    assert f"reference: {n:.3g} contacts per fibre at rho0" in proc.stdout
    assert "not expected to carry load there" in proc.stdout


def test_onset_refuses_a_max_density_below_two_frames(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "wadsim", "onset", "--preset", "smoke",
                           "--max-density", "0.01", "-o", str(tmp_path / "scan")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("wadsim: error: max_density must be in (")
    assert not (tmp_path / "scan").exists()
