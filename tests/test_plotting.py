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


def test_study_figures_draw_unsettled_frames_hollow():
    """Figs. 2 and 4 and the mechanism figure: a frame that did not settle in every
    realization (settled fraction 0.5 here) gets a white-faced marker, a settled one none."""
    import pandas as pd

    from wadsim.study.plotting import plot_study_mechanism, plot_study_stress
    from wadsim.study.report import Case

    columns = ("S_over_Ef", "lc_over_d", "nonaffinity", "nonaffinity_load", "orientation_zz",
               "orientation_max", "formation_rate_d2")
    table = pd.DataFrame({"rho_d2": [0.1, 0.2], "settled": [1.0, 0.5],
                          "lc_regime_rate_d2": [10.0, 20.0],
                          "random_contact_rate_d2": [600.0, 600.0],
                          **{c: [0.3, 0.4] for c in columns},
                          **{f"{c}_err": [0.01, 0.01] for c in columns}})
    case = Case("a case", "unrelaxed", 0.1, [], table)

    def hollow_points(ax):
        return [tuple(np.asarray(line.get_xdata(), float)) for line in ax.lines
                if line.get_markerfacecolor() == "white"]

    assert hollow_points(plot_study_stress([case])) == [(0.2,)]
    for ax in plot_study_mechanism([case]):
        assert (0.2,) in hollow_points(ax) and (0.1,) not in hollow_points(ax)
