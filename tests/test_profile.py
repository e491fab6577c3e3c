"""Slab densities and the centre's height (wadsim.analysis.profile) against counts made
by hand."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from wadsim.analysis.profile import centre_height, profile_table, slab_densities


def test_a_homogeneous_wad_has_its_mean_density_in_every_slab():
    # 10,000 beads evenly spaced in z over a 20 d gap, b = 0.5 d, box 10 d: ρ·d² =
    # 10,000·0.5/(100·20) = 2.5 in each slab, and the centre at half the gap.
    z = (np.arange(10_000) + 0.5) * 20.0 / 10_000
    rho = slab_densities(z, gap=20.0, side=10.0, length_per_bead=0.5, n_slabs=8)
    np.testing.assert_allclose(rho, 2.5, rtol=1e-12)
    assert centre_height(z, 20.0) == pytest.approx(0.5)


def test_a_layer_under_the_punch_shows_in_the_top_slab():
    # 900 beads in the top tenth of the gap, 100 in the rest: the top slab holds 9/10 of
    # the fibre in 1/10 of the volume, 9x the mean; each other slab 100/9 beads' worth.
    rng = np.random.default_rng(1)
    z = np.concatenate([rng.uniform(9.0, 10.0, 900), (np.arange(100) + 0.5) * 0.09])
    rho = slab_densities(z, gap=10.0, side=4.0, length_per_bead=1.0, n_slabs=10)
    mean = 1000 / (16 * 10.0)
    assert rho[-1] / mean == pytest.approx(9.0)
    assert rho.mean() == pytest.approx(mean)
    assert centre_height(z, 10.0) > 0.85
    frames = pd.DataFrame({"frame": [3], "rho_d2": [mean], "h_over_d": [10.0]})
    table = profile_table(frames, [z], side=4.0, length_per_bead=1.0, n_slabs=10)
    assert len(table) == 10 and table["slab"].tolist() == list(range(10))
    np.testing.assert_allclose(table["rho_slab_over_mean"], rho / mean)
    np.testing.assert_allclose(table["z_over_h"], (np.arange(10) + 0.5) / 10)


def test_beads_touching_a_punch_count_in_its_slab():
    # Centres exactly at the punches (clipped, as a bead pressed into a punch may be).
    rho = slab_densities([0.0, 10.0, 10.2], gap=10.0, side=1.0, length_per_bead=1.0,
                         n_slabs=2)
    np.testing.assert_allclose(rho, [1 / 5, 2 / 5])
