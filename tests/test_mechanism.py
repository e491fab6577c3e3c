"""Nonaffinity, orientation and contact kinetics from exact cases (wadsim.analysis.mechanism)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from wadsim.analysis.mechanism import (affine_displacement, bond_tangents, bonds_in_segments,
                                       match_crossings, material_points,
                                       nonaffine_displacements, nonaffinity,
                                       orientation_summary, orientation_tensor,
                                       random_contact_spacing, reference_rates)
from wadsim.fibres.geometry import woodpile

RNG = np.random.default_rng(5)


def _beads(n=2000, side=20.0, height=30.0):
    return RNG.uniform([0, 0, 0], [side, side, height], size=(n, 3))


def test_an_affinely_compressed_wad_has_no_nonaffinity():
    before = _beads()
    after = before.copy()
    after[:, 2] *= 24.0 / 30.0                   # the punch gap from 30 d to 24 d
    assert nonaffinity(before, after, 30.0, 24.0) == pytest.approx(0.0, abs=1e-28)


def test_a_known_added_displacement_gives_its_known_nonaffinity():
    # u − u_aff = a uniform sideways shift s: the measure is s² / ⟨(z·(h1/h0 − 1))²⟩.
    before = _beads()
    after = before + affine_displacement(before[:, 2], 30.0, 27.0) + [0.05, 0.0, 0.0]
    imposed = np.mean((before[:, 2] * (27.0 / 30.0 - 1)) ** 2)
    assert nonaffinity(before, after, 30.0, 27.0) == pytest.approx(0.05**2 / imposed,
                                                                  rel=1e-12)
    # Over a subset, the same law on the subset's beads.
    low = before[:, 2] < 10
    imposed_low = np.mean((before[low, 2] * (27.0 / 30.0 - 1)) ** 2)
    assert nonaffinity(before, after, 30.0, 27.0, mask=low) == pytest.approx(
        0.05**2 / imposed_low, rel=1e-12)
    # No compression, nothing to normalise by.
    assert np.isnan(nonaffinity(before, after, 30.0, 30.0))
    # Per bead: every bead carries the same shift, so each has the frame's value.
    per_bead = nonaffine_displacements(before, after, 30.0, 27.0)
    np.testing.assert_allclose(per_bead, 0.05**2 / imposed, rtol=1e-12)
    assert np.isnan(nonaffine_displacements(before, after, 30.0, 30.0)).all()


def test_isotropic_bonds_have_an_orientation_tensor_of_a_third():
    # Freely jointed chains (isotropic unit steps): ⟨t⊗t⟩ = I/3; each diagonal entry has
    # the variance of t_z², 1/5 − 1/9 = 4/45, over n bonds: 4 standard errors allowed.
    n = 20000
    steps = RNG.normal(size=(n, 3))
    steps /= np.linalg.norm(steps, axis=1, keepdims=True)
    positions = np.cumsum(steps, axis=0)
    tangents, _ = bond_tangents(positions, np.zeros(n, np.int64))
    tensor = orientation_tensor(tangents)
    assert np.trace(tensor) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(np.diag(tensor), 1 / 3, atol=4 * np.sqrt(4 / 45 / n))
    zz, top = orientation_summary(tensor)
    assert zz == pytest.approx(1 / 3, abs=4 * np.sqrt(4 / 45 / n))


def test_a_woodpile_has_its_exact_orientation():
    # Layers along x and along y, as many bonds each: diag(1/2, 1/2, 0) exactly.
    fibres = woodpile(side=12.0, span=4.0, n_layers=4, spacing=0.5)
    positions = np.concatenate(fibres)
    fibre_id = np.concatenate([np.full(len(f), k) for k, f in enumerate(fibres)])
    tangents, _ = bond_tangents(positions, fibre_id)
    np.testing.assert_allclose(orientation_tensor(tangents), np.diag([0.5, 0.5, 0.0]),
                               atol=1e-15)
    assert orientation_summary(orientation_tensor(tangents)) == pytest.approx((0.0, 0.5))


def _crossings(rows):
    return pd.DataFrame(rows, columns=["fibre_a", "fibre_b", "s_a_over_d", "s_b_over_d"])


def test_contacts_of_a_rigidly_moved_frame_are_all_kept():
    # Moving the wad rigidly moves no contact along a fibre: every crossing is kept.
    before = _crossings([(0, 1, 5.0, 10.0), (0, 1, 30.0, 2.0), (1, 2, 7.0, 7.0),
                         (3, 3, 1.0, 20.0)])
    assert match_crossings(before, before.copy(), tolerance=1.0) == (4, 0, 0)
    # Crossings that slide within the tolerance are kept; one lost, one formed elsewhere.
    after = _crossings([(0, 1, 5.4, 9.7), (0, 1, 30.0, 2.0), (1, 2, 9.5, 7.0),
                        (3, 3, 1.0, 20.0)])
    assert match_crossings(before, after, tolerance=1.0) == (3, 1, 1)
    # Two crossings of one pair near each other are matched one to one, nearest first.
    twins = _crossings([(0, 1, 5.0, 10.0), (0, 1, 5.6, 10.0)])
    assert match_crossings(twins, _crossings([(0, 1, 5.5, 10.0)]), 1.0) == (1, 0, 1)


def test_material_points_follow_the_bead_chain():
    positions = np.column_stack([np.arange(5) * 0.5, np.zeros(5), np.zeros(5)])
    positions = np.concatenate([positions, positions + [0, 3.0, 0]])
    first = np.array([0, 5, 10])
    points = material_points(positions, first, 0.5, np.array([0, 1, 1]),
                             np.array([0.75, 0.0, 2.0]))
    np.testing.assert_allclose(points, [[0.75, 0, 0], [0, 3, 0], [2.0, 3, 0]], atol=1e-15)


def test_bonds_in_load_bearing_segments():
    fibre_id = np.repeat([0, 1], 5)
    contour = np.tile(np.arange(5) * 1.0, 2)
    _, first = bond_tangents(np.column_stack([contour, fibre_id, 0 * contour]), fibre_id)
    seg = pd.DataFrame({"fibre": [0, 1], "s_start_over_d": [1.0, 0.0],
                        "s_end_over_d": [3.0, 1.0]})
    # Bond midpoints 0.5, 1.5, 2.5, 3.5 on each fibre.
    assert bonds_in_segments(first, fibre_id, contour, seg).tolist() == \
        [False, True, True, False, True, False, False, False]


def _random_rod_count(squeeze: float, n_boxes: int = 16):
    """Crossings of random rods (tests/random_rods.py): 500 rods 20 d long in a 50 d cube
    (ρ·d² 0.08), ~12,000 pairs over 16 boxes, so a standard error of ~1.1 %. Returns the
    long-fibre crossings per box (the ends' share taken off), the others' density ρ·d²,
    the wad's total length and the rods' ⟨t_z²⟩."""
    from random_rods import count_crossings, end_contacts

    rng = np.random.default_rng(1949)
    length, box, n_rods = 20.0, 50.0, 500
    counts = [count_crossings(n_rods, length, box, rng, squeeze=squeeze)
              for _ in range(n_boxes)]
    pairs = np.mean([c for c, _ in counts])
    others = (n_rods - 1) / box**3
    long_pairs = pairs - n_rods / 2 * end_contacts(others, length)
    return long_pairs, others * length, n_rods * length, np.mean([z for _, z in counts])


def test_reference_formation_rates():
    # Random contacts: N = (π/4)·d·L·ρ crossings, so dN/dρ = (π/4)·d·L at fixed L; checked
    # against a count of random rods (5 %: four standard errors). The l_c regime: N ∝ ρ^{1/2},
    # so dN/dρ = N/(2ρ), exactly.
    pairs, rho, total_length, _ = _random_rod_count(1.0)
    random_rate, lc_rate = reference_rates(total_length=total_length, n_crossings=40,
                                           rho_d2=0.2)
    assert random_rate * rho == pytest.approx(pairs, rel=0.05)
    assert lc_rate == 40 / (2 * 0.2)


def test_random_contact_spacing_has_its_exact_limits():
    # Isotropic rods: ⟨|sin γ|⟩ = π/4, so ρ·d·l = 2/π; rods in planes: 2/π, so π/4.
    assert random_contact_spacing(1 / 3) == pytest.approx(2 / np.pi, abs=1e-5)
    assert random_contact_spacing(0.0) == pytest.approx(np.pi / 4, abs=1e-5)
    values = [random_contact_spacing(zz) for zz in (0.3, 0.2, 0.1, 0.05)]
    assert values == sorted(values)         # flatter fibres cross less often
    # Flattened rods counted (z squeezed to 0.2: ⟨t_z²⟩ ≈ 0.055): ρ·d·l = ρ·d·L/(2N).
    pairs, rho, total_length, zz = _random_rod_count(0.2)
    assert random_contact_spacing(zz) == pytest.approx(rho * total_length / (2 * pairs),
                                                       rel=0.05)
    with pytest.raises(ValueError, match="orientation_zz"):
        random_contact_spacing(0.5)


def test_random_contact_spacing_agrees_with_sampled_pairs():
    """An independent estimate: isotropic vectors flattened along z by a chosen factor,
    ⟨t_z²⟩ and ⟨|sin γ|⟩ sampled over 200,000 pairs (standard error of the mean
    |sin γ| ≈ 0.25/√2e5 ≈ 6e-4, so 3e-3 relative is 4 of them)."""
    v = RNG.normal(size=(400_000, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    v *= [1.0, 1.0, 0.4]
    v /= np.linalg.norm(v, axis=1)[:, None]
    zz = float(np.mean(v[:, 2] ** 2))
    sin_gamma = np.linalg.norm(np.cross(v[:200_000], v[200_000:]), axis=1).mean()
    assert random_contact_spacing(zz) == pytest.approx(1 / (2 * sin_gamma), rel=3e-3)


def test_contact_spacing_script_on_a_committed_run(tmp_path):
    """scripts/contact_spacing.py on the committed L_p = 25 d run: its columns follow from
    results.csv and random_contact_spacing; runs of two cases are refused in one line."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).parent.parent
    script = root / "scripts" / "contact_spacing.py"
    run = root / "docs" / "study_fair25" / "unrelaxed_rho0" / "seed1"
    proc = subprocess.run([sys.executable, str(script), str(run), "-o",
                           str(tmp_path / "s.csv")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    table = pd.read_csv(tmp_path / "s.csv")
    results = pd.read_csv(run / "results.csv")
    assert len(table) == results["stage"].isin(["reference", "compression"]).sum()
    first = table.iloc[0]
    assert first["rho_lgeom_d"] == pytest.approx(results["rho_d2"].iloc[0] *
                                                 results["lc_geom_over_d"].iloc[0])
    assert first["crossing_excess"] == pytest.approx(
        random_contact_spacing(results["orientation_zz"].iloc[0]) / first["rho_lgeom_d"])
    assert (table["load_share"] <= 1).all()
    # The count-based spacing: the fibres' total length over twice the crossings.
    from wadsim.rundir import RunDir

    assert first["rho_lcount_d"] == pytest.approx(
        results["rho_d2"].iloc[0] * RunDir(run).record().total_length /
        (2 * results["n_geom_contacts"].iloc[0]))
    # An archive keeps no crossings.csv: no repeat share to give.
    assert table["repeat_share"].isna().all()
    # The affine baseline of the reference frame, computed here independently.
    from wadsim.analysis.mechanism import affine_crossings
    from wadsim.builder import built_wad

    n_affine, _ = affine_crossings(built_wad(RunDir(run)), results["rho_d2"].iloc[0])
    assert first["crossings_over_affine"] == pytest.approx(
        results["n_geom_contacts"].iloc[0] / n_affine)
    other = root / "docs" / "study_fair" / "bd" / "unrelaxed_rho0" / "seed1"
    proc = subprocess.run([sys.executable, str(script), str(run), str(other)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "do not share their frames' densities" in proc.stderr


def test_contact_spacing_counts_the_crossings_that_repeat_a_pair(tmp_path):
    """Frame 0: two crossings of fibres 1-2, one of 1-3 and a self-contact of 4: 4
    crossings, 3 pairs, a repeat share of 1/4. Frame 1: two distinct pairs, none.
    Frames without crossings in the table: NaN."""
    import importlib.util
    import shutil
    from pathlib import Path

    root = Path(__file__).parent.parent
    spec = importlib.util.spec_from_file_location(
        "contact_spacing", root / "scripts" / "contact_spacing.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    run = tmp_path / "run"
    shutil.copytree(root / "docs" / "study_fair25" / "unrelaxed_rho0" / "seed1", run)
    pd.DataFrame({"frame": [0, 0, 0, 0, 1, 1], "fibre_a": [1, 1, 1, 4, 1, 2],
                  "fibre_b": [2, 2, 3, 4, 2, 3]}).to_csv(run / "crossings.csv", index=False)
    table = module.spacing_table(run)
    assert table["repeat_share"].iloc[0] == pytest.approx(0.25)
    assert table["repeat_share"].iloc[1] == 0.0
    assert table["repeat_share"].iloc[2:].isna().all()


def _u_over_a_line():
    """Fibre A straight along x at z = 2; fibre U above it at z = 4, a U of three straight
    legs (exact unit bonds, square corners) whose two legs along y pass over A at x = 10
    and x = 20. Box 30 × 30 × 6."""
    from wadsim.fibres.wad import Wad

    line = np.c_[np.arange(31.0), np.full(31, 5.0), np.full(31, 2.0)]
    leg_up = np.c_[np.full(10, 10.0), np.arange(10.0), np.full(10, 4.0)]
    across = np.c_[np.arange(10.0, 20.0), np.full(10, 10.0), np.full(10, 4.0)]
    leg_down = np.c_[np.full(11, 20.0), np.arange(10.0, -1.0, -1.0), np.full(11, 4.0)]
    return Wad.from_fibres([line, np.r_[leg_up, across, leg_down]], [30.0, 30.0, 6.0], 1.0)


def test_affine_crossings_of_a_u_over_a_line():
    from wadsim.analysis.mechanism import affine_crossings

    wad = _u_over_a_line()
    # Squashed to 0.4 of the height the fibres are 0.8 d apart: U rests on A at its two
    # legs, two crossings of one pair. At 0.6 (1.2 d apart) they do not touch.
    assert affine_crossings(wad, wad.density / 0.4) == (2, 1)
    assert affine_crossings(wad, wad.density / 0.6) == (0, 0)
    with pytest.raises(ValueError, match="rho_d2 must be at least"):
        affine_crossings(wad, wad.density / 2)


def test_an_archived_run_gives_back_the_wad_it_was_built_from(tmp_path):
    """built_wad regenerates an archive's wad from its scene and checks it against the
    build's data-file digest (the committed L_p = 25 d run), and refuses another one."""
    import shutil
    from pathlib import Path

    from wadsim.builder import built_wad
    from wadsim.errors import FileFormatError
    from wadsim.rundir import RunDir

    archive = Path(__file__).parent.parent / "docs" / "study_fair25" / "unrelaxed_rho0" / \
        "seed1"
    wad = built_wad(RunDir(archive))
    record = RunDir(archive).record()
    assert (wad.n_fibres, wad.n_beads) == (record.n_fibres, record.n_beads)
    other = tmp_path / "other"
    shutil.copytree(archive, other)
    toml = (other / "scene.toml").read_text()
    (other / "scene.toml").write_text(toml.replace("seed = 1", "seed = 2"))
    with pytest.raises(FileFormatError, match="not the one"):
        built_wad(RunDir(other))
