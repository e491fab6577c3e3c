"""Wads without hairpins: the walk turns smoothly at the top and bottom planes, ends only
at a lateral wall, and keeps its worm-like statistics (issue: wads without hairpins).

Independent checks: the bend bound from the von Mises–Fisher law integrated numerically,
the tangent correlation fitted on the generated beads, the fibre lengths against free
walks written here from the paper's protocol (start on a lateral wall, walk until one).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, optimize, stats

from wadsim.fibres.generate import BEND_TAIL, generate_wad
from wadsim.fibres.geometry import bend_angles
from wadsim.fibres.shape import wad_shape
from wadsim.fibres.wlc import Bender, UniformStream, concentration_for_step
from wadsim.scene import Scene


def _generation(preset: str, *settings: str):
    return Scene.preset(preset).with_settings(list(settings)).generation


@pytest.fixture(scope="module")
def paper_wad():
    return generate_wad(_generation("paper"))     # 150,000 beads, a few seconds


def _bend_bound_deg(g, n_steps: float) -> float:
    """The bend whose tail probability is BEND_TAIL over all the wad's steps: p(cos θ) ∝
    exp(κ cos θ) integrated numerically (log-scaled so that large κ does not overflow)."""
    kappa = concentration_for_step(g.step_length, g.persistence_length)

    def tail(c):       # P(cos θ < c)
        value, _ = integrate.quad(lambda x: math.exp(kappa * (x - 1)), -1, c,
                                  epsabs=0, epsrel=1e-12, points=[c - 5 / kappa])
        total, _ = integrate.quad(lambda x: math.exp(kappa * (x - 1)), -1, 1,
                                  epsabs=0, epsrel=1e-12, points=[1 - 5 / kappa])
        return value / total

    target = BEND_TAIL / n_steps
    c = optimize.brentq(lambda c: math.log(tail(c)) - math.log(target), -1 + 1e-12, 1 - 1e-12)
    return math.degrees(math.acos(c))


@pytest.mark.parametrize("preset, settings", [("smoke", ()), ("smoke", ("seed=7",)),
                                              ("paper", ())])
def test_no_bend_exceeds_what_the_chains_own_law_makes(preset, settings, paper_wad):
    # The wads: 22 bends above 90° (up to 170°) at the planes of the paper wad,
    # a 152° fold in the smoke wad of seed 7. Now every bend stays within the angle the
    # bending law exceeds with probability 1e-3 over the whole wad.
    g = _generation(preset, *settings)
    wad = paper_wad if preset == "paper" else generate_wad(g)
    bound = _bend_bound_deg(g, g.total_length / g.step_length)
    bends = np.degrees(np.concatenate([np.pi - bend_angles(f) for f in wad.fibres()
                                       if len(f) >= 3]))
    assert bends.max() <= bound + 1e-9
    assert wad_shape(wad, g.persistence_length).max_bend_deg == pytest.approx(bends.max())
    # The bound is far from a hairpin: 36° at the paper's κ, 107° in the smoke box.
    assert bound < (50 if preset == "paper" else 115)


@pytest.mark.parametrize("seed", [1, 7])
def test_no_pair_of_beads_two_bonds_apart_closer_than_d_at_b_d(seed):
    # At b = d a straight chain has its 1-3 beads 2d apart; a fold brings them within d.
    wad = generate_wad(_generation("smoke", f"seed={seed}"))
    shape = wad_shape(wad, 10.0)
    assert shape.min_13_distance_over_d >= 1.0
    assert shape.closest_pair_over_d >= 1.0 - 1e-9      # nothing the model lets touch


def test_the_paper_wad_starts_without_contacts(paper_wad):
    assert wad_shape(paper_wad, 50.0).closest_pair_over_d >= 1.0 - 1e-9


def test_fibres_end_at_a_lateral_wall_never_at_a_plane(paper_wad):
    # The paper wad ended 90 of 422 fibres against a punch ("stuck"); fibres now
    # end at a lateral wall, except the last one, cut to the total length.
    stats_ = paper_wad.stats
    assert stats_["fibres_at_wall"] == stats_["fibres"] - 1
    assert stats_["fibres_at_max_length"] == 1
    # Each fibre's centreline (the walk) ends on a lateral wall's plane (bead centres d/2
    # inside); the last bead sits within one bead spacing of it.
    last = np.flatnonzero(np.diff(paper_wad.centreline_fibre))
    ends = paper_wad.centreline[last]
    side = paper_wad.box[0]
    at_wall = np.isclose(ends[:, :2], 0.5, atol=1e-9) | \
        np.isclose(ends[:, :2], side - 0.5, atol=1e-9)
    assert at_wall.any(axis=1).all()
    assert stats_["backtracks"] > 0          # the planes were met and turned from


def _fitted_lp(wads, lp: float, b: float) -> float:
    from wadsim.fibres.wlc import fit_persistence_length, tangent_correlation

    fibres = [f for w in wads for f in w.fibres()]
    return fit_persistence_length(tangent_correlation(fibres, int(0.5 * lp / b)), b)


def test_the_paper_wad_has_the_persistence_length_asked_for(paper_wad):
    # Tangent correlation ⟨t(s)·t(0)⟩ fitted as exp(−s/L_p) over s ≤ L_p/2 (beyond, the
    # fibres that stay long in the box are the bent ones): within 5 % of L_p = 50 d.
    assert _fitted_lp([paper_wad], 50.0, 0.5) == pytest.approx(50.0, rel=0.05)


def test_the_smoke_box_has_its_persistence_length_where_the_planes_are_far():
    # A box 2 L_p wide: twenty wads pooled (the standard error of one is ~5 %). With
    # planes 20 L_p apart the fit is within 5 % of 10 d; at the smoke preset's own height
    # (4 L_p) the slab bends every fibre that meets it and the fit gives 9.2 d, a
    # confinement the walk is right to show (README, "Generating a wad").
    wads = [generate_wad(_generation("smoke", f"seed={s}", "generation_density=0.01"))
            for s in range(1, 21)]
    assert wads[0].box[2] == pytest.approx(200.0, rel=0.01)
    assert _fitted_lp(wads, 10.0, 1.0) == pytest.approx(10.0, rel=0.05)


def _free_lengths(n: int, side: float, step: float, lp: float, seed: int) -> np.ndarray:
    """Contour lengths of n free worm-like walks in an L × L column without planes or other
    fibres: start at a uniform point on a random lateral wall, direction uniform over the
    inward hemisphere, walk until the first lateral wall (bead centres d/2 inside)."""
    u = UniformStream(seed)
    bend = Bender(step, lp, u)
    lo, hi = 0.5, side - 0.5
    lengths = np.empty(n)
    for k in range(n):
        wall, along = int(4 * u()) % 4, lo + (hi - lo) * u()
        c = u()
        sn, phi = math.sqrt(1 - c * c), 2 * math.pi * u()
        across, tz = sn * math.cos(phi), sn * math.sin(phi)
        x, y, t = [(lo, along, (c, across, tz)), (hi, along, (-c, across, tz)),
                   (along, lo, (across, c, tz)), (along, hi, (across, -c, tz))][wall]
        s = 0.0
        while True:
            t = bend(t)
            nx, ny = x + step * t[0], y + step * t[1]
            if lo <= nx <= hi and lo <= ny <= hi:
                x, y, s = nx, ny, s + step
                continue
            frac = min([(lo - a) / (e - a) for a, e in ((x, nx), (y, ny)) if e < lo] +
                       [(hi - a) / (e - a) for a, e in ((x, nx), (y, ny)) if e > hi])
            lengths[k] = s + frac * step
            break
    return lengths


def test_fibre_lengths_are_those_of_free_walks_between_lateral_walls(paper_wad):
    g = _generation("paper")
    free = _free_lengths(3000, g.box_side, g.step_length, g.persistence_length, seed=99)
    lengths = paper_wad.fibre_lengths()[:-1]          # the last fibre is cut to the total
    # Two-sample Kolmogorov–Smirnov: the planes (and the sparse other fibres) leave the
    # distribution of the paper's protocol; p above 1 % (measured 0.31).
    assert stats.ks_2samp(lengths, free).pvalue > 0.01
