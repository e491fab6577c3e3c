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
    # The lines reach the image: against the same figure without them, the pixels that
    # differ are about the projected contour length in pixels (a line is ~1 px wide);
    # crossings and lines along each other share pixels, hence half of it.
    import matplotlib.image

    ax.figure.savefig(tmp_path / "wad.png")
    ax.collections[0].remove()
    ax.figure.savefig(tmp_path / "empty.png")
    drawn, empty = (matplotlib.image.imread(tmp_path / n) for n in ("wad.png", "empty.png"))
    changed = np.any(drawn != empty, axis=-1).sum()
    to_pixels = ax.transData.transform
    projected_px = sum(np.linalg.norm(np.diff(to_pixels(f[:, [0, 2]]), axis=0), axis=1).sum()
                       for f in wad.fibres())
    assert changed > 0.5 * projected_px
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


def test_study_figures_draw_the_fitted_laws_over_their_regimes():
    """Given a fits table, Fig. 2 draws C·ρ^m and Fig. 4 S(ρ0) + K·(ρ^n − ρ0^n) over each
    regime's density range (not over "all"), from the table's parameters."""
    import pandas as pd

    from wadsim.study.plotting import plot_study_lc, plot_study_stress
    from wadsim.study.report import Case

    rho = np.array([0.1, 0.15, 0.2, 0.3])
    table = pd.DataFrame({"rho_d2": rho, "settled": 1.0, "lc_over_d": 2.0 * rho ** -0.5,
                          "lc_over_d_err": 0.0, "S_over_Ef": 1e-6 + 3e-3 * (rho**3 - 0.1**3),
                          "S_over_Ef_err": 0.0})
    case = Case("c", "unrelaxed", 0.1, [], table)
    fits = pd.DataFrame([
        {"case": "c", "quantity": "lc", "model": "power law", "regime": "1",
         "rho_lo": 0.1, "rho_hi": 0.3, "prefactor": 2.0, "slope": -0.5},
        {"case": "c", "quantity": "lc", "model": "power law", "regime": "all",
         "rho_lo": 0.1, "rho_hi": 0.3, "prefactor": 9.0, "slope": -3.0},
        {"case": "c", "quantity": "S", "model": "n free", "regime": "1",
         "rho_lo": 0.15, "rho_hi": 0.3, "K": 3e-3, "n": 3.0}])

    def fitted(ax):
        return [line for line in ax.lines if str(line.get_label()).startswith("fit")]

    (lc_line,) = fitted(plot_study_lc([case], guides=False, fits=fits))
    x = np.asarray(lc_line.get_xdata())
    assert x.min() == pytest.approx(0.1) and x.max() == pytest.approx(0.3)
    np.testing.assert_allclose(lc_line.get_ydata(), 2.0 * x ** -0.5, rtol=1e-12)
    (s_line,) = fitted(plot_study_stress([case], fits=fits))
    x = np.asarray(s_line.get_xdata())
    assert x.min() == pytest.approx(0.15)
    np.testing.assert_allclose(s_line.get_ydata(), 1e-6 + 3e-3 * (x**3 - 0.1**3), rtol=1e-12)
    assert fitted(plot_study_stress([case])) == []          # no table, no fit drawn


def test_delta_stress_figure_draws_what_the_law_fits():
    """Fig. 4's ΔS variant: S − S(ρ0) from the frame after ρ0, error bars with the
    reference frame's error in quadrature, the fit drawn as K·(ρ^n − ρ0^n); ρ0 and the
    onset it was set from are marked at their densities."""
    import pandas as pd

    from wadsim.study.plotting import plot_study_stress
    from wadsim.study.report import Case

    rho = np.array([0.1, 0.15, 0.2, 0.3])
    s = 1e-6 + 3e-3 * (rho**3 - 0.1**3)
    table = pd.DataFrame({"rho_d2": rho, "settled": 1.0, "S_over_Ef": s,
                          "S_over_Ef_err": [3e-7, 4e-7, 4e-7, 4e-7]})
    case = Case("c", "unrelaxed", 0.1, [], table, onset=0.07)
    fits = pd.DataFrame([{"case": "c", "quantity": "S", "model": "n free", "regime": "1",
                          "rho_lo": 0.15, "rho_hi": 0.3, "K": 3e-3, "n": 3.0}])
    ax = plot_study_stress([case], fits=fits, delta=True)
    data = ax.lines[0]
    np.testing.assert_allclose(np.asarray(data.get_xdata(), float), rho[1:])
    np.testing.assert_allclose(np.asarray(data.get_ydata(), float), s[1:] - s[0], rtol=1e-12)
    (fit,) = [ln for ln in ax.lines if str(ln.get_label()).startswith("fit")]
    x = np.asarray(fit.get_xdata())
    np.testing.assert_allclose(fit.get_ydata(), 3e-3 * (x**3 - 0.1**3), rtol=1e-12)
    # The error bar of the second frame: hypot(4e-7, 3e-7) = 5e-7 around ΔS.
    (bar,) = ax.containers[0].lines[2]
    segment = bar.get_segments()[0]
    assert segment[1][1] - segment[0][1] == pytest.approx(2 * 5e-7, rel=1e-9)
    marks = {ln.get_label(): ln.get_xdata()[0] for ln in ax.lines
             if str(ln.get_label()).startswith(("$\\rho_0$", "load-bearing onset"))}
    assert sorted(marks.values()) == [0.07, 0.1]


def _results(rho, settled):
    import pandas as pd

    rho = np.asarray(rho, float)
    return pd.DataFrame({"rho_d2": rho, "stage": ["reference"] + ["compression"] * (len(rho) - 1),
                         "settled": settled, "S_top_over_Ef": 1e-6 * (rho / rho[0]) ** 2,
                         "S_bottom_over_Ef": 1e-6 * (rho / rho[0]) ** 2,
                         "lc_over_d": 5.0 * (rho / rho[0]) ** -0.6,
                         "lc_geom_over_d": 4.8 * (rho / rho[0]) ** -0.6})


def test_rho0_is_drawn_apart_from_the_slope_guides_and_hollow_is_named():
    from wadsim.study.plotting import plot_segment_length

    ax = plot_segment_length(_results([0.2, 0.25, 0.3, 0.4], [False, True, True, True]))
    styles = {line.get_label(): (line.get_linestyle(), line.get_color())
              for line in ax.lines if not line.get_label().startswith("_")}
    guides = {styles["slope -1"], styles["slope -0.5"]}
    # ρ0 is neither guide's style: a reader cannot take one for the other.
    assert styles[r"$\rho_0$"] not in guides and styles[r"$\rho_0$"][0] == "-"
    labels = ax.get_legend().get_texts()
    assert "frame not settled" in [t.get_text() for t in labels]


@pytest.mark.parametrize("rho", [[0.05, 0.1, 0.2, 0.4], [0.2, 0.25, 0.3, 0.4]])
def test_log_ticks_over_less_than_two_decades_are_plain_and_not_crowded(rho):
    from matplotlib.ticker import NullFormatter

    from wadsim.study.plotting import plot_stress

    ax = plot_stress(_results(rho, True))
    ax.figure.canvas.draw()
    lo, hi = ax.get_xlim()
    shown = [(t.get_position()[0], t.get_text()) for t in ax.get_xticklabels()
             if t.get_text() and lo <= t.get_position()[0] <= hi]
    # Two to five labels, each a plain number (no 10^k) that is its own position.
    assert 2 <= len(shown) <= 5, shown
    assert all(float(text) == pytest.approx(x) for x, text in shown)
    # In display space, no two labels within a label's width of each other.
    boxes = sorted((t.get_window_extent() for t in ax.get_xticklabels() if t.get_text()
                    and lo <= t.get_position()[0] <= hi), key=lambda b: b.x0)
    assert all(a.x1 < b.x0 for a, b in zip(boxes, boxes[1:]))
    assert isinstance(ax.xaxis.get_minor_formatter(), NullFormatter)


def test_case_labels_keep_four_digits_of_a_measured_value():
    from wadsim.study.report import _case_labels

    base = {"seed": 1, "reference": "unrelaxed", "reference_density": 0.2775,
            "persistence_length": 10.0, "bead_spacing": 1.0}
    labels = _case_labels([{**base, "onset_density": 0.184997211355817},
                           {**base, "onset_density": 0.1308}])
    assert labels[0].endswith("onset_density = 0.185") and len(labels[0]) < 60


def test_legends_name_a_case_by_as_few_keys_as_tell_the_cases_apart():
    from wadsim.study.report import _case_labels, _legend_labels

    base = {"seed": 1, "reference_density": 0.0281, "persistence_length": 25.0,
            "bead_spacing": 1.0, "compaction_ratio": 7.0}
    # The paper's three cases: reference and ρ0 tell them apart; the keys that follow
    # from them (compaction ratio, relaxation's own keys) stay in the tables' labels.
    cases = [{**base, "reference": "unrelaxed"},
             {**base, "reference": "relaxed", "relax_iterations": 2},
             {**base, "reference": "relaxed", "relax_iterations": 2,
              "reference_density": 0.0562, "compaction_ratio": 3.5}]
    assert _legend_labels(cases) == ["unrelaxed, rho0·d² = 0.0281",
                                     "relaxed, rho0·d² = 0.0281", "relaxed, rho0·d² = 0.0562"]
    assert any("compaction_ratio" in label for label in _case_labels(cases))
    # Cases that differ in one key alone are named by it.
    mu = [{**base, "reference": "unrelaxed", "friction": f} for f in (0.1, 0.3)]
    assert _legend_labels(mu) == ["unrelaxed, rho0·d² = 0.0281, friction = 0.1",
                                  "unrelaxed, rho0·d² = 0.0281, friction = 0.3"]
