"""Bead contacts, fibre crossings and segments on hand-placed fibres whose answer is known,
and the random contact law on phantom straight fibres."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from wadsim.analysis.contacts import crossing_labels, load_bearing, merge_crossings
from wadsim.model.beadpairs import link_distance, near_pairs
from wadsim.model.hertz import ContactLaw, crossed_fibre_force
from wadsim.analysis.segments import (contact_points, count_length, exponential_test, mean_length,
                             poisson_interior_mean, segments)

B = 0.5
LAW = ContactLaw(modulus=math.sqrt(2), poisson_ratio=0.3)


def line(start, direction, n, b=B):
    u = np.asarray(direction, float)
    return np.asarray(start, float) + np.outer(np.arange(n) * b, u / np.linalg.norm(u))


def assemble(fibres):
    """positions, fibre_id, contour (cumulative chord) of a list of bead chains."""
    pos = np.concatenate(fibres)
    fid = np.concatenate([np.full(len(f), k) for k, f in enumerate(fibres)])
    s = np.concatenate([np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(f, axis=0),
                                                                        axis=1))])
                        for f in fibres])
    return pos, fid, s


def crossings_of(fibres, b=B):
    pos, fid, s = assemble(fibres)
    pairs, contact = near_pairs(pos, fid, s, b)
    labels = crossing_labels(pairs, fid)
    forces = LAW.forces(pos, pairs.i[contact], pairs.j[contact])
    return merge_crossings(pairs, contact, forces, labels, fid, s, pos), (pos, fid, s)


def test_bead_pair_law_is_the_crossed_fibre_law():
    # The pair modulus √2·E_f with R_eff = d/4 gives F = (4/3)E*√(d/2)δ^{3/2}
    # (wadsim.model): the crossed-cylinder Hertz law, for any overlap.
    delta = np.array([1e-4, 1e-3, 0.02])
    np.testing.assert_allclose(LAW.magnitude(1 - delta), crossed_fibre_force(delta, 0.3),
                               rtol=1e-12)
    assert LAW.magnitude(np.array([1.0, 1.2]))[0] == 0 and LAW.magnitude([1.2])[0] == 0


@pytest.mark.parametrize("angle_deg", [90, 45, 20, 5, 1])
@pytest.mark.parametrize("b", [0.5, 1.0])
def test_two_straight_fibres_cross_once_at_any_angle(angle_deg, b):
    # Fibre 0 along x, fibre 1 at angle γ in a plane 0.97 d above, both with a bead at the
    # crossing point (40 d from their starts). Near-parallel fibres (γ = 1°) touch over
    # ~30 d through dozens of bead pairs: still one crossing. By symmetry the
    # force-weighted contact positions sit exactly at the crossing point.
    g = math.radians(angle_deg)
    n = int(80 / b) + 1
    a = line([-40, 0, 0], [1, 0, 0], n, b)
    c = line(np.array([0, 0, 0.97]) - 40 * np.array([math.cos(g), math.sin(g), 0]),
             [math.cos(g), math.sin(g), 0], n, b)
    table, _ = crossings_of([a, c], b)
    assert len(table) == 1
    row = table.iloc[0]
    assert (row.fibre_a, row.fibre_b) == (0, 1)
    assert row.s_a_over_d == pytest.approx(40.0, abs=1e-9)
    assert row.s_b_over_d == pytest.approx(40.0, abs=1e-9)
    assert row.z_over_d == pytest.approx(0.485, abs=1e-9)
    # Net force on the lower fibre: straight down, the sum of its bead-pair forces.
    assert row.fz_over_Efd2 < 0
    assert abs(row.fx_over_Efd2) < 1e-12 * abs(row.fz_over_Efd2) + 1e-18
    if angle_deg == 1:
        assert row.n_pairs > 20


def test_known_crossings_and_segments():
    # Fibre 0: 40 d along x. Fibres 1-3 along y, 0.98 d above it, crossing it at x = 5, 12
    # and 30 with a bead on the crossing point: segments 7 and 18 on fibre 0; dangling
    # ends 0-5 and 30-40 on fibre 0 and two on each of fibres 1-3.
    base = line([0, 0, 0], [1, 0, 0], 81)
    crossers = [line([x, -10, 0.98], [0, 1, 0], 41) for x in (5.0, 12.0, 30.0)]
    table, (pos, fid, s) = crossings_of([base, *crossers])
    assert table[["fibre_a", "fibre_b"]].values.tolist() == [[0, 1], [0, 2], [0, 3]]
    np.testing.assert_allclose(table["s_a_over_d"], [5, 12, 30], atol=1e-9)
    np.testing.assert_allclose(table["s_b_over_d"], [10, 10, 10], atol=1e-9)
    start = np.array([0.0, 0, 0, 0])
    end = np.array([40.0, 20, 20, 20])
    seg, dangling = segments(*contact_points(table), start, end)
    assert seg["fibre"].tolist() == [0, 0]
    np.testing.assert_allclose(seg["length_over_d"], [7, 18], atol=1e-9)
    assert len(dangling) == 8
    np.testing.assert_allclose(dangling.loc[dangling["fibre"] == 0, "length_over_d"], [5, 10],
                               atol=1e-9)
    assert mean_length(seg["length_over_d"]) == pytest.approx(12.5)
    assert count_length(100.0, 3) == pytest.approx(100 / 6)


def _wavy(amplitude, height, wavelength=8.0, length=24.0, b=B):
    """A fibre above the x axis at z = height + A(1 − cos(2πx/λ)), touching a straight
    fibre at its troughs, beads at exact chord b (so the troughs are not bead-aligned)."""
    from wadsim.fibres.geometry import resample_chord
    x = np.linspace(0, length, 4001)
    z = height + amplitude * (1 - np.cos(2 * np.pi * x / wavelength))
    return resample_chord(np.column_stack([x, np.zeros_like(x), z]), b)


@pytest.mark.parametrize("height, amplitude, expected", [
    # The fibres part by 2A between troughs. 2A = 0.1 d < b/√2: the troughs (where the
    # bead registry lets them touch) are one intermittent line contact. 2A = 1.6 d: they
    # part fully, and the 4 troughs (x = 0, 8, 16, 24) are 4 crossings.
    (0.95, 0.05, 1), (0.9, 0.8, 4)])
def test_intermittent_contact_merges_only_while_the_fibres_stay_close(height, amplitude,
                                                                      expected):
    base = line([-1, 0, 0], [1, 0, 0], 53)
    table, _ = crossings_of([base, _wavy(amplitude, height)])
    assert len(table) == expected
    if expected == 1:
        assert table["n_pairs"].iloc[0] > 1
    else:
        # Each trough is one crossing, at the trough along the straight fibre (to within a
        # bead spacing: the wavy fibre's beads do not sit on the troughs).
        np.testing.assert_allclose(table["s_a_over_d"] - 1.0, np.arange(0, 25, 8.0), atol=B)


def test_a_fibre_crossing_itself_is_one_self_contact():
    # Along x at z = 0, one turn of a helix of radius 5 rising 0.97 d, then along x again:
    # the fibre passes over its own start once, about 2π·5 d further along its contour.
    t = np.linspace(0, 2 * np.pi, 2000)
    helix = np.column_stack([5 * np.sin(t), 5 - 5 * np.cos(t), 0.97 * t / (2 * np.pi)])
    poly = np.concatenate([np.column_stack([np.linspace(-15, 0, 300)[:-1], np.zeros(299),
                                            np.zeros(299)]), helix,
                           np.column_stack([np.linspace(0, 15, 300)[1:], np.zeros(299),
                                            np.full(299, 0.97)])])
    from wadsim.fibres.geometry import resample_chord
    fibre = resample_chord(poly, B)
    table, (pos, fid, s) = crossings_of([fibre])
    assert len(table) == 1
    row = table.iloc[0]
    assert row.fibre_a == row.fibre_b == 0
    loop = row.s_b_over_d - row.s_a_over_d
    assert loop == pytest.approx(2 * np.pi * 5, rel=0.02)
    seg, dangling = segments(*contact_points(table), [0.0], [s[-1]])
    np.testing.assert_allclose(seg["length_over_d"], [loop])
    assert len(dangling) == 2


def test_bonded_neighbours_and_a_lone_straight_fibre_have_no_contacts():
    # At b = 0.3 the 1-4 neighbours are 0.9 d apart: excluded, as in the model.
    table, _ = crossings_of([line([0, 0, 0], [1, 1, 0], 100, 0.3)], b=0.3)
    assert len(table) == 0
    seg, dangling = segments(*contact_points(table), [0.0], [29.7])
    assert len(seg) == len(dangling) == 0
    assert math.isnan(mean_length(seg["length_over_d"]))
    assert math.isnan(count_length(100.0, 0))


def test_link_distance_bound():
    # d + b/√2: the merge distance argued in wadsim.contacts.
    assert link_distance(0.5) == pytest.approx(1 + 0.5 / math.sqrt(2))


def test_load_bearing_threshold_is_relative_to_the_mean():
    force = np.array([1.0, 2.0, 3.0, 0.01])   # mean 1.5025
    assert load_bearing(force, 0.05).tolist() == [True, True, True, False]
    assert load_bearing(force, 0.0).all()
    assert load_bearing(force, 1.0).tolist() == [False, True, True, False]
    assert load_bearing(np.zeros(0), 0.05).size == 0


def test_exponential_test_accepts_exponential_and_rejects_uniform_lengths():
    rng = np.random.default_rng(5)
    cv, p = exponential_test(rng.exponential(3.0, 2000))
    assert cv == pytest.approx(1.0, abs=0.07)   # CV of 2000 exponentials: σ ≈ 0.03
    assert p > 0.01
    cv, p = exponential_test(rng.uniform(0, 6, 2000))
    assert cv == pytest.approx(1 / math.sqrt(3), abs=0.03)
    assert p <= 0.01
    assert all(math.isnan(v) for v in exponential_test(np.ones(5)))


@pytest.mark.parametrize("rate, lengths", [(0.3, [10.0]), (0.3, [2.0, 50.0]), (2.0, [100.0])])
def test_poisson_interior_mean_against_quadrature(rate, lengths):
    num = sum(integrate.quad(lambda x, l=ell: x * (l - x) * np.exp(-rate * x), 0, ell)[0]
              for ell in lengths)
    den = sum(integrate.quad(lambda x, l=ell: (l - x) * np.exp(-rate * x), 0, ell)[0]
              for ell in lengths)
    assert poisson_interior_mean(rate, lengths) == pytest.approx(num / den, rel=1e-9)
    if rate * min(lengths) > 100:
        assert poisson_interior_mean(rate, lengths) == pytest.approx(1 / rate, rel=0.02)


def isotropic_lines(side, density, b, seed):
    """Isotropic uniform random lines through a cube of side ``side`` (uniform direction,
    uniform offset in the plane normal to it), cut to the cube, as bead chains of
    spacing b, until the fibre length reaches density·side³."""
    rng = np.random.default_rng(seed)
    centre = np.full(3, side / 2)
    radius = side * math.sqrt(3) / 2
    fibres, total = [], 0.0
    while total < density * side**3:
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        e1 = np.cross(u, [1.0, 0, 0] if abs(u[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        r, phi = radius * math.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        p = centre + r * (math.cos(phi) * e1 + math.sin(phi) * e2)
        with np.errstate(divide="ignore"):
            t1, t2 = (0 - p) / u, (side - p) / u
        lo, hi = np.max(np.minimum(t1, t2)), np.min(np.maximum(t1, t2))
        if hi - lo < 2 * b:
            continue
        fibres.append(line(p + lo * u, u, int((hi - lo) / b) + 1, b))
        total += (len(fibres[-1]) - 1) * b
    return fibres


@pytest.mark.slow
def test_random_contact_law_on_phantom_fibres():
    # Isotropic straight phantom fibres (overlaps allowed, no mechanics) of diameter d at
    # density ρ: contact points along a fibre are a Poisson process of rate
    # λ = (π/2)ρd (excluded volume 2d·l·l'·sin γ, ⟨sin γ⟩ = π/4), so ρ·d·l_c = 2/π.
    # Walls: a fibre within d of a face misses the fibres beyond it, so the rate is
    # measured on the inner cube [d, L − d]³ (crossing points and fibre length there).
    # b = 0.3 d: the bead chains find every crossing whose centrelines pass within
    # √(d² − b²) = 0.954 d, and most of the rest (bead registry), so the undercount is
    # below ~2 %. Statistics: ~6000 inner crossings, 1.3 % standard error; tolerance 5 %.
    side, rho, b = 60.0, 0.2, 0.3
    fibres = isotropic_lines(side, rho, b, seed=11)
    table, (pos, fid, s) = crossings_of(fibres, b)
    rho_actual = sum((len(f) - 1) * b for f in fibres) / side**3
    point = table[["x_over_d", "y_over_d", "z_over_d"]]
    inner = table[np.all((point > 1) & (point < side - 1), axis=1)]
    mid = 0.5 * (pos[1:] + pos[:-1])
    bond_inner = np.all((mid > 1) & (mid < side - 1), axis=1) & (fid[1:] == fid[:-1])
    inner_length = np.count_nonzero(bond_inner) * b
    lc_count = count_length(inner_length, len(inner))
    assert rho_actual * lc_count == pytest.approx(2 / np.pi, rel=0.05)
    # Segments (dangling ends excluded) on the whole fibres against the Poisson
    # expectation for these chord lengths at the measured whole-box rate.
    starts = np.array([s[fid == k][0] for k in range(len(fibres))])
    ends = np.array([s[fid == k][-1] for k in range(len(fibres))])
    seg, _ = segments(*contact_points(table), starts, ends)
    rate = 2 * len(table) / np.sum(ends - starts)
    expected = poisson_interior_mean(rate, ends - starts)
    assert mean_length(seg["length_over_d"]) == pytest.approx(expected, rel=0.05)
