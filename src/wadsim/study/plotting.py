"""Plots. Each function takes ``ax=None`` (a new figure is made) and returns the axes."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..fibres.wad import Wad

_AXES = {"x": 0, "y": 1, "z": 2}


def plot_wad(wad: Wad, ax=None, projection: str = "xz", max_fibres: int | None = None,
             linewidth: float = 0.6):
    """Draw the fibres' bead chains projected on a plane (``"xz"``, ``"yz"`` or ``"xy"``).

    Each fibre is one line in its own colour; the box outline is drawn in black.
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    if len(projection) != 2 or any(c not in _AXES for c in projection):
        raise InputError(f"projection must be two of x, y, z (e.g. 'xz'), got {projection!r}")
    i, j = _AXES[projection[0]], _AXES[projection[1]]
    if ax is None:
        aspect = wad.box[j] / max(wad.box[i], 1e-9)
        _, ax = plt.subplots(figsize=(5, float(np.clip(5 * aspect, 2, 12))))
    fibres = wad.fibres()[:max_fibres]
    segments = [f[:, [i, j]] for f in fibres]
    colours = plt.get_cmap("viridis")(np.linspace(0, 1, max(len(segments), 1)))
    ax.add_collection(LineCollection(segments, colors=colours, linewidths=linewidth))
    w, h = wad.box[i], wad.box[j]
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="black", linewidth=1.0)
    ax.set_xlim(-0.02 * w, 1.02 * w)
    ax.set_ylim(-0.02 * h, 1.02 * h)
    ax.set_aspect("equal")
    ax.set_xlabel(f"{projection[0]} / d")
    ax.set_ylabel(f"{projection[1]} / d")
    ax.set_title(f"{wad.n_fibres} fibres, {wad.n_beads} beads, ρ·d² = {wad.density:.3g}")
    return ax


def plot_stress(results, ax=None, label: str | None = None, settled_only: bool = False):
    """S/E_f from both punches against ρ·d² (log–log) from a results table
    (:func:`wadsim.analysis.analyze`, ``results.csv``). Unsettled frames are hollow; frames
    whose bottom punch feels no load are marked at the foot of the axis; ρ0 is a light
    solid line."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 4))
    loaded = results[results["S_top_over_Ef"] > 0]
    if settled_only:
        loaded = loaded[loaded["settled"]]
    line, = ax.plot(loaded["rho_d2"], loaded["S_top_over_Ef"], "-",
                    label=label or "top punch")
    colour = line.get_color()
    bottom = loaded["S_bottom_over_Ef"]
    ax.plot(loaded["rho_d2"], bottom.where(bottom > 0), "--", color=colour,
            label=None if label else "bottom punch")
    unloaded = loaded[bottom <= 0]
    if len(unloaded):     # off a log axis: marked at its foot instead of left out unseen
        ax.plot(unloaded["rho_d2"], np.full(len(unloaded), 0.02), "v", color=colour,
                mfc="none", transform=ax.get_xaxis_transform(),
                label=None if label else "bottom punch: no load")
    _settled_markers(ax, loaded, "S_top_over_Ef", colour, legend=label is None)
    return _log_log(ax, "$S/E_f$", rho0=_reference_density(results))


def _settled_markers(ax, table, column: str, colour, legend: bool = True) -> None:
    """Filled markers at settled frames, hollow ones (named in the legend, once an axes)
    at frames that did not settle."""
    settled = table["settled"].to_numpy(dtype=bool)
    ax.plot(table["rho_d2"][settled], table[column][settled], "o", color=colour)
    named = ax.__dict__.setdefault("_wadsim_unsettled_named", [False])
    show = legend and (~settled).any() and not named[0]
    ax.plot(table["rho_d2"][~settled], table[column][~settled], "o", mfc="none",
            color=colour, label="frame not settled" if show else None)
    named[0] = named[0] or show


def plot_segment_length(results, ax=None, label: str | None = None, geometric: bool = True,
                        guides: bool = True):
    """l_c/d between load-bearing contacts (and, dashed, between all geometric contacts)
    against ρ·d², log–log, with guide lines of slope −1 (ρ·d·l_c = const) and −1/2
    (ρ·l_c² = const) through the first point. Frames without segments are skipped;
    unsettled frames are hollow."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 4))
    shown = results[np.isfinite(results["lc_over_d"].to_numpy(dtype=float))]
    line, = ax.plot(shown["rho_d2"], shown["lc_over_d"], "-",
                    label=label or "load-bearing contacts")
    colour = line.get_color()
    _settled_markers(ax, shown, "lc_over_d", colour, legend=label is None)
    if geometric:
        ax.plot(results["rho_d2"], results["lc_geom_over_d"], ":", color=colour,
                label=None if label else "all contacts")
    if guides and len(shown) >= 2:
        _slope_guides(ax, shown["rho_d2"].iloc[0], shown["lc_over_d"].iloc[0],
                      shown["rho_d2"].max())
    return _log_log(ax, "$l_c/d$", rho0=_reference_density(results))


def _slope_guides(ax, rho0: float, lc0: float, rho1: float) -> None:
    """Guide lines of slope −1 (ρ·d·l_c = const) and −1/2 (ρ·l_c² = const) through
    (ρ0, l_c0), drawn up to ρ1."""
    rho = np.array([rho0, rho1])
    for slope, style in ((-1.0, (0, (4, 2))), (-0.5, (0, (1, 2)))):
        ax.plot(rho, lc0 * (rho / rho0) ** slope, color="grey", linewidth=0.8,
                linestyle=style, label=f"slope {slope:g}")


def _reference_density(results) -> float | None:
    """ρ·d² of a results table's reference frame (None without one)."""
    ref = results[results["stage"] == "reference"] if "stage" in results else results[:0]
    return float(ref["rho_d2"].iloc[0]) if len(ref) else None


def _log_log(ax, ylabel: str, xlabel: str = r"$\rho d^2$", fontsize=None,
             rho0: float | None = None):
    if rho0 is not None:
        # Solid and light: the slope guides are the dashed and dotted grey lines.
        ax.axvline(rho0, color="0.75", linewidth=1.5, linestyle="-", zorder=0,
                   label=r"$\rho_0$")
    ax.set_xscale("log")
    # Marks (axvline) are in axes coordinates along y: only the data's lines count.
    ys = [np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines()
          if line.get_transform() == ax.transData]
    if any((np.isfinite(y) & (y > 0)).any() for y in ys):
        ax.set_yscale("log")
    else:
        # A log axis with nothing positive on it cannot be drawn: say so instead (a
        # report whose frames all failed to settle, ΔS of ρ0 alone).
        ax.text(0.5, 0.5, "no positive value to draw\n(no frame past rho0 kept)",
                transform=ax.transAxes, ha="center", va="center", color="0.4")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    for axis in (ax.xaxis, ax.yaxis):
        _readable_log_ticks(axis)
    # A study's legend (cases, fits, marks) would cover its data: beside the axes.
    many = len(ax.get_legend_handles_labels()[1]) > 6
    ax.legend(fontsize=fontsize, **({"loc": "upper left", "bbox_to_anchor": (1.02, 1.0)}
                                    if many else {}))
    return ax


def _readable_log_ticks(axis) -> None:
    """Ticks a reader can read on a log axis: over less than ~1.5 decades (where the
    default labels every minor tick, 2·10⁻¹ 3·10⁻¹ 4·10⁻¹ ... crowded together) labels at
    1, 2 and 5 times a power of ten as plain numbers; over more, the decades alone."""
    from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

    if axis.get_scale() != "log":
        return
    lo, hi = sorted(abs(v) for v in axis.get_view_interval())
    if not (lo > 0 and np.isfinite(hi)):
        return
    if np.log10(hi / lo) < 1.5:
        decades = 10.0 ** np.arange(np.floor(np.log10(lo)), np.ceil(np.log10(hi)) + 1)
        series = np.outer(decades, [1.0, 2.0, 5.0]).ravel()
        inside = int(((series >= lo) & (series <= hi)).sum())
        # Less than about half a decade holds one or two of 1-2-5: linear steps then.
        axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)) if inside >= 3
                               else MaxNLocator(nbins=4, steps=[1, 2, 2.5, 5, 10]))
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def plot_network(positions, fibre_id, crossings, ax=None, projection: str = "xz",
                 load_only: bool = True, cmap: str = "plasma", linewidth: float = 0.4):
    """One frame: fibres in light grey, crossings as dots coloured by contact force
    (log scale), projected on a plane. ``crossings`` is one frame of
    ``crossings.csv`` (``load_only``: only its load-bearing rows)."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LogNorm

    if len(projection) != 2 or any(c not in _AXES for c in projection):
        raise InputError(f"projection must be two of x, y, z (e.g. 'xz'), got {projection!r}")
    i, j = _AXES[projection[0]], _AXES[projection[1]]
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 5))
    positions = np.asarray(positions)
    cut = np.flatnonzero(np.diff(fibre_id) != 0) + 1
    chains = [c[:, [i, j]] for c in np.split(positions, cut)]
    ax.add_collection(LineCollection(chains, colors="0.8", linewidths=linewidth))
    shown = crossings[crossings["load_bearing"].astype(bool)] if load_only else crossings
    shown = shown[shown["force_over_Efd2"] > 0].sort_values("force_over_Efd2")
    if len(shown):
        dots = ax.scatter(shown[f"{'xyz'[i]}_over_d"], shown[f"{'xyz'[j]}_over_d"],
                          c=shown["force_over_Efd2"], s=12,
                          cmap=cmap, norm=LogNorm(), zorder=3)
        ax.figure.colorbar(dots, ax=ax, label="contact force / (E_f·d²)")
    ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_xlabel(f"{projection[0]} / d")
    ax.set_ylabel(f"{projection[1]} / d")
    ax.set_title(f"{len(shown)} {'load-bearing ' if load_only else ''}crossings")
    return ax


_MARKERS = ("o", "^", "*", "s", "D", "v")


def plot_study_lc(cases, ax=None, guides: bool = True, fits=None):
    """The paper's Fig. 2: l_c/d (load-bearing contacts) against ρ·d², log–log, one
    curve per case (:class:`wadsim.study.report.Case`), error bars = standard error over
    realizations (with the protocol uncertainty in quadrature where the runs carry one),
    hollow where a frame did not settle in every realization; guide lines of slope −1
    and −1/2; with ``fits`` (the report's fits table), each case's fitted power law
    l_c = C·ρ^m over each of its regimes (thin, the case's colour)."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 4.5))
    anchor = None
    for k, case in enumerate(cases):
        t = case.table[np.isfinite(case.table["lc_over_d"].to_numpy(dtype=float))]
        err = t["lc_over_d_err"].where(np.isfinite(t["lc_over_d_err"]), 0)
        bars = ax.errorbar(t["rho_d2"], t["lc_over_d"], yerr=err, marker=_MARKERS[k % 6],
                           linestyle="-", capsize=2,
                           label=f"{case.legend} ({_runs(case)})")
        _unsettled_hollow(ax, t, "lc_over_d", _MARKERS[k % 6], bars)
        for fit in _regime_fits(fits, case.label, "lc", "power law"):
            rho = np.geomspace(fit["rho_lo"], fit["rho_hi"], 20)
            ax.plot(rho, fit["prefactor"] * rho ** fit["slope"], linewidth=2.5, alpha=0.35,
                    color=bars.lines[0].get_color(),
                    label=f"fit, regime {fit['regime']}: slope {fit['slope']:.2f}")
        _mark_reference(ax, case, bars.lines[0].get_color())
        if anchor is None and len(t):
            anchor = (t["rho_d2"].iloc[0], t["lc_over_d"].iloc[0], t["rho_d2"].max())
    if guides and anchor is not None:
        _slope_guides(ax, *anchor)
    return _log_log(ax, "$l_c/d$", fontsize=7)


def plot_study_stress(cases, ax=None, fits=None, delta: bool = False):
    """The paper's Fig. 4: S/E_f against ρ·d², log–log, one curve per case, error bars
    = standard error over realizations (with the protocol uncertainty in quadrature where
    the runs carry one), hollow where a frame did not settle in every realization; with
    ``fits``, each case's fit S = S(ρ0) + K·(ρ^n − ρ0^n), n free, over each regime.
    ``delta`` draws ΔS = S − S(ρ0), the quantity the law fits (its error bars add the
    reference frame's in quadrature), from the first frame past ρ0. Each case's ρ0 and,
    where ρ0 was set from it, its load-bearing onset are marked."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 4.5))
    for k, case in enumerate(cases):
        rho0, s0 = (float(case.table[c].iloc[0]) for c in ("rho_d2", "S_over_Ef"))
        t = case.table.assign(S_over_Ef_err=case.table["S_over_Ef_err"].where(
            np.isfinite(case.table["S_over_Ef_err"]), 0))
        if delta:
            err0 = float(t["S_over_Ef_err"].iloc[0])
            t = t.iloc[1:].assign(S_over_Ef=t["S_over_Ef"].iloc[1:] - s0,
                                  S_over_Ef_err=np.hypot(t["S_over_Ef_err"].iloc[1:], err0))
        t = t[t["S_over_Ef"] > 0]
        bars = ax.errorbar(t["rho_d2"], t["S_over_Ef"], yerr=t["S_over_Ef_err"],
                           marker=_MARKERS[k % 6], linestyle="-", capsize=2,
                           label=f"{case.legend} ({_runs(case)})")
        _unsettled_hollow(ax, t, "S_over_Ef", _MARKERS[k % 6], bars)
        _mark_reference(ax, case, bars.lines[0].get_color())
        for fit in _regime_fits(fits, case.label, "S", "n free"):
            rho = np.geomspace(fit["rho_lo"], fit["rho_hi"], 20)
            stress = (0.0 if delta else s0) + fit["K"] * (rho ** fit["n"] - rho0 ** fit["n"])
            keep = stress > 0
            ax.plot(rho[keep], stress[keep], linewidth=2.5, alpha=0.35,
                    color=bars.lines[0].get_color(),
                    label=f"fit, regime {fit['regime']}: n = {fit['n']:.2f}")
    return _log_log(ax, r"$(S - S(\rho_0))/E_f$" if delta else "$S/E_f$", fontsize=7)


def plot_study_cycles(cases, ax=None):
    """S/E_f (top punch) against ρ·d² along every run's whole path, unload–reload cycles
    included: loading solid, unloading dashed, reloading dotted, one colour per case,
    hollow where a frame did not settle. A loop that encloses area dissipated energy
    (``cycles.csv`` gives it, from the loop in S and the punch gap)."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 4.5))
    styles = {"unload": "--", "reload": ":"}
    for k, case in enumerate(cases):
        colour = f"C{k % 10}"
        for n, path in enumerate(case.paths):
            # Each branch is drawn from the frame before it, so that the path is unbroken.
            branch = np.where(path["stage"].isin(list(styles)), path["stage"], "loading")
            starts = np.flatnonzero(np.r_[True, branch[1:] != branch[:-1]])
            for a, b in zip(starts, [*starts[1:], len(path)]):
                part = path.iloc[max(a - 1, 0):b]
                ax.plot(part["rho_d2"], part["S_top_over_Ef"], color=colour,
                        linestyle=styles.get(branch[a], "-"), linewidth=1.2,
                        label=case.legend if n == 0 and a == 0 else None)
            settled = path["settled"].astype(bool).to_numpy()
            ax.scatter(path["rho_d2"], path["S_top_over_Ef"], s=14,
                       facecolors=np.where(settled, colour, "none"), edgecolors=colour)
    ax.plot([], [], color="0.4", linestyle="--", label="unloading")
    ax.plot([], [], color="0.4", linestyle=":", label="reloading")
    ax.set_xlabel(r"$\rho d^2$")
    ax.set_ylabel(r"$S_\mathrm{top}/E_f$")
    ax.legend(fontsize=7)
    return ax


def _runs(case) -> str:
    return f"{len(case.runs)} run" + ("" if len(case.runs) == 1 else "s")


def _mark_reference(ax, case, colour) -> None:
    """Vertical lines at the case's ρ0 (solid, light) and at the load-bearing onset it was
    set from (dash-dotted), if it was, in the case's colour; a density already marked on
    ``ax`` (cases that share ρ0 or onset) is not marked again."""
    marked = ax.__dict__.setdefault("_wadsim_marked", set())
    onset = getattr(case, "onset", None)
    for rho, style, label in ((case.rho0, "-", rf"$\rho_0$ = {case.rho0:.3g}"),
                              (onset, "-.", f"load-bearing onset {onset or 0:.3g}")):
        if rho is None or (style, round(rho, 12)) in marked:
            continue
        marked.add((style, round(rho, 12)))
        ax.axvline(rho, color=colour, linewidth=1.2 if style == "-" else 0.8,
                   alpha=0.45 if style == "-" else 1.0, linestyle=style, label=label)


def _regime_fits(fits, case: str, quantity: str, model: str) -> list[dict]:
    """The rows of the report's fits table for one case's regimes (not "all"), quantity
    and model, with finite parameters; none without a table."""
    if fits is None:
        return []
    rows = fits[(fits["case"] == case) & (fits["quantity"] == quantity)
                & (fits["model"] == model) & (fits["regime"] != "all")]
    needed = ["prefactor", "slope"] if quantity == "lc" else ["K", "n"]
    rows = rows[np.isfinite(rows[needed].to_numpy(dtype=float)).all(axis=1)]
    return rows.to_dict("records")


def _unsettled_hollow(ax, table, column: str, marker: str, bars,
                      markersize: float | None = None) -> None:
    """Draw hollow the frames that did not settle in every realization (``settled`` is
    the fraction that did), as the single-run plots do."""
    if "settled" not in table:
        return
    open_ = table[table["settled"].to_numpy(dtype=float) < 1.0]
    ax.plot(open_["rho_d2"], open_[column], marker, linestyle="none", mfc="white",
            color=bars.lines[0].get_color(), zorder=3, markersize=markersize)


def plot_experiment(data, cases=(), ax=None):
    """The paper's Fig. 5 normalisation: stress against ρ/ρ0, user data (columns
    ``rho_over_rho0``, ``S``) and each simulated case, each normalised by its largest
    stress so that shapes compare."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 4.5))
    s = data["S"].to_numpy(dtype=float)
    ax.plot(data["rho_over_rho0"], s / np.nanmax(s), "ks", label="experiment")
    for k, case in enumerate(cases):
        t = case.table[case.table["S_over_Ef"] > 0]
        ax.plot(t["rho_d2"] / case.rho0, t["S_over_Ef"] / t["S_over_Ef"].max(),
                marker=_MARKERS[k % 6], linestyle="-", label=case.legend)
    return _log_log(ax, r"$S/S_\mathrm{max}$", xlabel=r"$\rho/\rho_0$", fontsize=7)


def plot_study_mechanism(cases, axes=None):
    """The mechanism against ρ·d², one curve per case, error bars = standard error over
    realizations, on Fig. 2's axis: nonaffinity of the beads (solid) and of the
    load-bearing crossings (dashed); the orientation tensor's zz component and largest
    eigenvalue (dashed; 1/3 for isotropic fibre); and the rate of formation of
    load-bearing crossings per unit density increase with its two references, random
    contacts (dotted, grey: a rate set by d) and the paper's l_c-controlled regime
    (dash-dotted). Hollow where a frame did not settle in every realization. Returns the
    three axes."""
    import matplotlib.pyplot as plt

    if axes is None:
        fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax_n, ax_o, ax_r = axes

    def draw(ax, t, column, style, label, colour=None):
        err = t[f"{column}_err"].where(np.isfinite(t[f"{column}_err"]), 0)
        shown = t[column] > 0
        bars = ax.errorbar(t["rho_d2"][shown], t[column][shown], yerr=err[shown],
                           linestyle=style, marker="o", markersize=3, capsize=2,
                           color=colour, label=label)
        _unsettled_hollow(ax, t[shown], column, "o", bars, markersize=3)
        return bars

    for k, case in enumerate(cases):
        t = case.table
        line = draw(ax_n, t, "nonaffinity", "-", case.legend)
        colour = line.lines[0].get_color()
        draw(ax_n, t, "nonaffinity_load", "--", None, colour)
        draw(ax_o, t, "orientation_zz", "-", case.legend, colour)
        draw(ax_o, t, "orientation_max", "--", None, colour)
        draw(ax_r, t, "formation_rate_d2", "-", case.legend, colour)
        ax_r.plot(t["rho_d2"], t["lc_regime_rate_d2"], "-.", color=colour, linewidth=0.8)
        if k == 0:
            ax_r.plot(t["rho_d2"], t["random_contact_rate_d2"], ":", color="grey",
                      label="random contacts")
    ax_o.axhline(1 / 3, color="grey", linewidth=0.8, linestyle=":", label="isotropic")
    _log_log(ax_n, "nonaffinity (beads —, load-bearing --)", fontsize=6)
    _log_log(ax_o, r"$\langle t_z t_z \rangle$ (—), largest eigenvalue (--)", fontsize=6)
    ax_o.set_yscale("linear")
    _log_log(ax_r, r"load-bearing crossings formed per $\Delta\rho d^2$", fontsize=6)
    return axes


#: How each l_c estimator is drawn in the attribution figure.
_ESTIMATOR_STYLE = {"paper": ("o", "tab:blue"), "poisson ML": ("s", "tab:orange"),
                    "censoring theory": ("^", "tab:green")}


def plot_attribution(table, axes=None, lc_at: str = r"\rho_0"):
    """The l_c slope of every condition (``attribution.csv``) against l_c(ρ0)/d (left)
    and against the mean fibre length over l_c(ρ0) (right), one marker per estimator,
    with the realizations' 95 % t intervals; the paper's −1/2 and −1 dashed. ``lc_at``
    (TeX) names the density of the groups' l_c, where the fits start above ρ0. Returns
    the left axes (its figure holds both)."""
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(9, 3.8), sharey=True)
    lc = table[table["quantity"] == "lc"]
    for ax, column, label in ((axes[0], "lc0_over_d", rf"$l_c({lc_at})/d$"),
                              (axes[1], "fibre_length_mean_over_lc0",
                               rf"mean fibre length / $l_c({lc_at})$")):
        x_all = lc[column].to_numpy(dtype=float)
        span = np.nanmax(x_all) - np.nanmin(x_all) if np.isfinite(x_all).any() else 0.0
        shift = 0.012 * (span or np.nanmax(np.r_[np.abs(x_all[np.isfinite(x_all)]), 1.0]))
        estimators = list(dict.fromkeys(lc["estimator"]))
        for k, (estimator, group) in enumerate(lc.groupby("estimator", sort=False)):
            marker, colour = _ESTIMATOR_STYLE.get(estimator, ("D", "tab:grey"))
            y = group["exponent_mean"].to_numpy(dtype=float)
            lo = y - group["exponent_lo"].to_numpy(dtype=float)
            hi = group["exponent_hi"].to_numpy(dtype=float) - y
            yerr = np.where(np.isfinite([lo, hi]), [lo, hi], 0.0)
            # Side by side, so that the estimators of one condition do not hide each other.
            x = group[column].to_numpy(dtype=float) + (k - (len(estimators) - 1) / 2) * shift
            ax.errorbar(x, y, yerr=yerr, fmt=marker, color=colour, capsize=3,
                        label=estimator)
        for condition, group in lc.groupby("condition", sort=False):
            ax.annotate(condition, (float(group[column].iloc[0]),
                                    float(np.nanmax(group["exponent_hi"].to_numpy(float)
                                                    .tolist() + group["exponent_mean"]
                                                    .tolist()))),
                        xytext=(0, 4), textcoords="offset points", ha="center", fontsize=7)
        for slope, text in ((-0.5, "paper: −1/2"), (-1.0, "paper: −1")):
            ax.axhline(slope, color="black", linestyle="--", linewidth=0.8)
            ax.annotate(text, (0.02, slope), xycoords=("axes fraction", "data"),
                        va="bottom", fontsize=8)
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(r"slope of log $l_c$ vs log $\rho$")
    axes[1].legend(fontsize=8, loc="lower right")
    axes[0].figure.tight_layout()
    return axes[0]
