import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from wadsim.fibres.generate import generate_wad  # noqa: E402
from wadsim.study.plotting import plot_wad  # noqa: E402


def test_plot_wad_draws_one_line_per_fibre(tmp_path):
    wad = generate_wad(persistence_length=5, total_length=300, seed=1)
    ax = plot_wad(wad, projection="xz")
    segments = ax.collections[0].get_segments()
    assert len(segments) == wad.n_fibres
    np.testing.assert_array_equal(segments[0], wad.fibres()[0][:, [0, 2]])
    ax.figure.savefig(tmp_path / "wad.png")
    assert (tmp_path / "wad.png").stat().st_size > 1000
    with pytest.raises(ValueError, match="projection"):
        plot_wad(wad, projection="xw")
