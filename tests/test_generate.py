"""The wad generator: statistics, excluded volume, walls, reproducibility, files."""

from __future__ import annotations

import numpy as np
import pytest

from wadsim.fibres import wlc
from wadsim.errors import FileFormatError, InputError, PlacementError
from wadsim.fibres.generate import generate_wad
from wadsim.fibres.parameters import GenerationParameters
from wadsim.fibres.wad import Wad


@pytest.fixture(scope="module")
def dense_wad() -> Wad:
    # Dense enough (φ ≈ 4 %) that excluded volume redraws many steps, small enough for an
    # O(N²) brute-force check.
    return generate_wad(persistence_length=5, total_length=1500, bead_spacing=0.5,
                        reference_density=0.2, generation_density=0.05, seed=3)


def brute_force_violations(wad: Wad, exclusion: float) -> int:
    pos, fid, s = wad.positions, wad.fibre_id, wad.contour
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    same = fid[:, None] == fid[None, :]
    near_on_contour = np.abs(s[:, None] - s[None, :]) <= exclusion + 1e-9
    checked = ~(same & near_on_contour)
    return int(np.count_nonzero(np.triu(checked & (d < 1.0 - 1e-9), k=1)))


def test_no_overlaps_by_brute_force(dense_wad):
    assert dense_wad.stats["redrawn_steps"] > 100  # the constraint was really exercised
    assert brute_force_violations(dense_wad, dense_wad.parameters.self_exclusion_length) == 0


def test_beads_inside_box_with_clearance(dense_wad):
    lo = 0.5 - 1e-12
    hi = dense_wad.box - 0.5 + 1e-12
    assert np.all(dense_wad.positions >= lo) and np.all(dense_wad.positions <= hi)


def test_every_fibre_starts_on_a_lateral_wall(dense_wad):
    first = dense_wad.positions[dense_wad.fibre_offsets()[:-1]]
    side = dense_wad.box[0]
    on_wall = np.isclose(first[:, :2], 0.5, atol=1e-12) | \
        np.isclose(first[:, :2], side - 0.5, atol=1e-12)
    assert np.all(on_wall.any(axis=1))


def test_bonds_have_exactly_the_bead_spacing(dense_wad):
    bonds = np.linalg.norm(np.diff(dense_wad.positions, axis=0), axis=1)
    within = np.diff(dense_wad.fibre_id) == 0
    np.testing.assert_allclose(bonds[within], 0.5, rtol=1e-9)
    np.testing.assert_allclose(np.diff(dense_wad.contour)[within], 0.5, rtol=1e-12)


def test_total_length_is_hit(dense_wad):
    # The last fibre is cut to the target; beads quantise it to one bead spacing.
    assert 1500 - 0.5 < dense_wad.total_length <= 1500 + 1e-9
    assert dense_wad.density == pytest.approx(dense_wad.total_length / dense_wad.volume)


def test_step_length_other_than_bead_spacing_keeps_exact_bonds():
    wad = generate_wad(persistence_length=10, total_length=400, bead_spacing=0.5,
                       step_length=1.7, seed=2)
    bonds = np.linalg.norm(np.diff(wad.positions, axis=0), axis=1)[np.diff(wad.fibre_id) == 0]
    np.testing.assert_allclose(bonds, 0.5, rtol=1e-9)
    # Beads lie on the centreline polyline: distance to its nearest segment is ~0.
    for f, beads in enumerate(wad.fibres()[:5]):
        verts = wad.centreline[wad.centreline_fibre == f]
        a, b = verts[:-1], verts[1:]
        ab = b - a
        t = np.clip(np.einsum("nij,ij->ni", beads[:, None, :] - a[None], ab) /
                    np.einsum("ij,ij->i", ab, ab), 0, 1)
        dist = np.linalg.norm(a[None] + t[..., None] * ab[None] - beads[:, None, :], axis=-1)
        assert dist.min(axis=1).max() < 1e-9


@pytest.mark.parametrize("lp, spacing, total_lp", [
    (5.0, 0.5, 3000), (20.0, 0.5, 3000),
    pytest.param(100.0, 1.0, 1500, marks=pytest.mark.slow)])
def test_generated_fibres_have_the_target_persistence_length(lp, spacing, total_lp):
    wad = generate_wad(persistence_length=lp, bead_spacing=spacing, total_length=total_lp * lp,
                       box_side=20 * lp, reference_density=1e-3, generation_density=1e-7,
                       max_fibre_length=5 * lp, seed=1)
    chains = wad.fibres()
    max_lag = int(0.5 * lp / spacing)  # fit where C(s) > 0.6: noise grows as C decays

    def fit(sample):
        return wlc.fit_persistence_length(wlc.tangent_correlation(sample, max_lag), spacing)

    estimate = fit(chains)
    rng = np.random.default_rng(0)
    boots = [fit([chains[i] for i in rng.integers(0, len(chains), len(chains))])
             for _ in range(30)]
    standard_error = np.std(boots) / lp
    # The 5 % bound is meaningful only if sampling noise is well below it: the
    # bootstrap over fibres puts 1 σ under 1.7 %, so 5 % is ≥ 3 σ.
    assert standard_error < 0.017
    assert estimate / lp == pytest.approx(1.0, abs=0.05)


def test_same_seed_same_wad_different_seed_different_wad():
    a = generate_wad(persistence_length=8, total_length=600, seed=42)
    b = generate_wad(persistence_length=8, total_length=600, seed=42)
    c = generate_wad(persistence_length=8, total_length=600, seed=43)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.fibre_id, b.fibre_id)
    assert a.positions.tobytes() == b.positions.tobytes()
    assert not (a.n_beads == c.n_beads and np.array_equal(a.positions, c.positions))


def test_save_load_roundtrip(tmp_path, dense_wad):
    path = dense_wad.save(tmp_path / "wad.npz")
    back = Wad.load(path)
    for name in ("positions", "fibre_id", "contour", "box", "centreline", "centreline_fibre"):
        assert np.array_equal(getattr(back, name), getattr(dense_wad, name))
    assert back.parameters == dense_wad.parameters
    assert back.stats == dense_wad.stats
    assert [p.name for p in tmp_path.iterdir()] == ["wad.npz"]


def test_truncated_or_foreign_file_is_a_one_line_error(tmp_path, dense_wad):
    path = dense_wad.save(tmp_path / "wad.npz")
    cut = tmp_path / "cut.npz"
    cut.write_bytes(path.read_bytes()[: 2000])
    with pytest.raises(FileFormatError, match="cut.npz"):
        Wad.load(cut)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(FileFormatError, match="other.npz"):
        Wad.load(other)
    with pytest.raises(FileFormatError, match="missing.npz"):
        Wad.load(tmp_path / "missing.npz")


def test_wad_shapes_are_checked():
    with pytest.raises(InputError, match=r"positions must have shape \(N, 3\)"):
        Wad(positions=np.zeros((4, 2)), fibre_id=np.zeros(4), contour=np.zeros(4),
            box=np.ones(3), bead_spacing=0.5, centreline=np.zeros((0, 3)),
            centreline_fibre=np.zeros(0))
    with pytest.raises(InputError, match=r"fibre_id must have shape \(4\)"):
        Wad(positions=np.zeros((4, 3)), fibre_id=np.zeros(3), contour=np.zeros(4),
            box=np.ones(3), bead_spacing=0.5, centreline=np.zeros((0, 3)),
            centreline_fibre=np.zeros(0))


@pytest.mark.parametrize("kwargs, match", [
    ({"persistence_length": 0.5}, r"persistence_length must be in \[1, 100000\] d, got 0.5"),
    ({"bead_spacing": 1.5}, r"bead_spacing must be in \[0.3, 1\] d .*, got 1.5"),
    ({"bead_spacing": 0.25}, r"bead_spacing must be in \[0.3, 1\] d .*, got 0.25"),
    ({"box_side": 2}, r"box_side must be in \[4, "),
    ({"generation_density": 0.01}, r"generation_density must be in \(0, 0.00293\) d"),
    ({"reference_density": -1}, r"reference_density must be in \(0, 0.5\]"),
    ({"step_length": 40, "persistence_length": 50}, r"step_length must be in \[0.05, 25\]"),
    ({"seed": -1}, "seed must be an integer >= 0"),
    ({"seed": 1.5}, "seed must be an integer >= 0"),
    ({"max_attempts": 0}, r"max_attempts must be an integer in \[1, 10000\]"),
    ({"persistence_length": "long"}, "persistence_length must be a number"),
    ({"generation_density": 0.00293},         # below ρ0, open: the wad must be compressed
     r"generation_density must be in \(0, 0.00293\) d\^-2, i.e. \(0, reference_density\), "
     r"got 0.00293"),
])
def test_bad_parameters_name_the_parameter_and_range(kwargs, match):
    with pytest.raises(InputError, match=match):
        GenerationParameters(**kwargs)


def test_unknown_parameter_is_rejected():
    with pytest.raises(InputError, match="unknown generation parameter"):
        GenerationParameters.from_dict({"persistance_length": 5})


def test_defaults_follow_the_paper():
    p = GenerationParameters(persistence_length=40)
    assert p.box_side == 200 and p.total_length == 60000
    assert p.self_exclusion_length == 3 * p.bead_spacing
    assert p.generation_density == pytest.approx(0.5 * 2.93e-3)
    assert p.height == pytest.approx(60000 / (0.5 * 2.93e-3 * 200**2))


def test_impossible_density_says_which_parameter_to_change():
    # Backtracking and restarts fill a box to volume fraction 0.31 (generation_density
    # 0.4); at 0.49 (φ = 0.385) worm-like fibres of L_p = 5 d no longer fit.
    with pytest.raises(PlacementError, match="lower generation_density"):
        generate_wad(persistence_length=5, total_length=3000, reference_density=0.5,
                     generation_density=0.49, seed=1)


@pytest.mark.parametrize("b", [0.3, 0.7, 1.0])
def test_the_self_exclusion_skips_exactly_the_beads_it_names(b):
    # Regression: at b = 0.3 d the contour distance 4b − b came out as 0.9000000000000001,
    # above the self-exclusion 3b, so each fibre's 4th bead was checked against its 1st
    # (0.9 d apart on a straight chain) and every fibre got stuck after 1.2 d. On a
    # straight chain of spacing b the beads up to 3b back must be skipped whatever the
    # rounding of their contour positions, and the one 4b back, if closer than d, not.
    from wadsim.fibres.generate import _CellList

    cells = _CellList((20.0, 20.0, 20.0), exclusion=3 * b)
    s = 0.0
    for k in range(4):
        cells.add(5.0 + k * b, 5.0, 5.0, fibre=0, s=s)
        s += b                                    # contour positions summed, as the walk does
    assert cells.is_free(5.0 + 4 * b, 5.0, 5.0, fibre=0, s=s)     # 3b back at most: skipped
    fifth = 5.0 + 4 * b
    cells.add(fifth, 5.0, 5.0, fibre=0, s=s)
    s += b
    # A bead folded back onto the first one, 5b along the contour: a real self-overlap.
    assert not cells.is_free(5.0 + 0.5 * b, 5.0, 5.0, fibre=0, s=s)
    # Another fibre is never skipped.
    assert not cells.is_free(5.0 + 4 * b, 5.0, 5.0, fibre=1, s=0.0)


def test_fibres_grow_at_the_finest_bead_spacing():
    # Without the regression the median fibre would be 1.2 d long; a worm-like chain of
    # L_p = 10 d in a 12 d box reaches a wall after a few d to tens of d.
    wad = generate_wad(persistence_length=10, box_side=12, total_length=300,
                       bead_spacing=0.3, reference_density=0.1, seed=1)
    assert np.median(wad.fibre_lengths()) > 4 * 1.2


@pytest.mark.parametrize("b", [0.5, 2 / 3, 1.0])
def test_woodpile_spans_are_loaded_midway_between_their_supports(b):
    from wadsim.fibres.geometry import woodpile
    from wadsim.fibres.wad import Wad

    side, span = 36.0, 12.0
    fibres = woodpile(side, span, 4, b)
    wad = Wad.from_fibres(fibres, box=[side, side, 4.0], bead_spacing=b)  # checks bonds
    assert len(fibres) == 4 * 3
    # The same fibre length at every spacing, so variants record the same densities.
    assert wad.total_length == pytest.approx(12 * (side - 2))
    pos = wad.positions
    assert pos[:, :2].min() >= 0.5 and pos[:, :2].max() <= side - 0.5     # inside the walls
    across = [f[0, 1] if np.ptp(f[:, 0]) > 0 else f[0, 0] for f in fibres]
    lay = [np.array(across[3 * k:3 * k + 3]) for k in range(4)]
    for k in (1, 2):
        # Supports (layer below) and loads (layer above) alternate half a span apart.
        np.testing.assert_allclose(np.abs(lay[k + 1] - lay[k - 1]), span / 2)
    starts = np.array([min(f[0, 0], f[0, 1]) for f in fibres]) - 0.5
    registry = np.sort((starts / b) % 1.0)
    # Crossings sample the bead registry: no gap of a quarter period is left unsampled.
    assert np.diff(np.r_[registry, registry[0] + 1]).max() < 0.25
