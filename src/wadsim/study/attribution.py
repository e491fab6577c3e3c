"""What sets the l_c slope: conditions side by side, the realization as the unit.

A *condition* is a name and the run folders of one case (one scene but the seed): the
committed L_p = 25 d study's unrelaxed runs, the same with fibres cut at 31 d, and so on.
For each, :func:`wadsim.study.inference.case_inference` fits every realization alone
with both estimators of l_c (the paper's mean interior segment, and the Poisson maximum
likelihood L/(2N)) and the stress exponent, and the groups that could move them go beside.

One more estimator is computed here, from theory: **censoring alone**. If the contacts
along every fibre were a Poisson process at the measured L/(2N) spacing, the paper's
estimator would read :func:`wadsim.analysis.segments.poisson_interior_mean` on the wad's
own fibre lengths. Its slope, against the Poisson ML slope, is how far the fibre ends
alone move the paper's slope; against the paper's measured slope, what censoring does not
explain.

Effects are each condition's exponent minus the baseline's (paired by seed where the two
share wads, Welch where not, :func:`wadsim.study.inference.case_comparisons`). The
extrapolation in l_c(ρ0) (:func:`extrapolate`) is a stated model: slope = s∞ + a·d/l_c(ρ0)
over the conditions given as a scale series, weighted by the realization intervals.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..analysis.realizations import paired_difference, realization_fits, t_interval
from ..analysis.scaling import CONFIDENCE
from ..analysis.segments import poisson_interior_mean
from ..errors import InputError
from .inference import (INFERENCE_COLUMNS, REALIZATION_COLUMNS, case_comparisons,
                        case_inference, realization_tables, run_fibre_lengths, same_wads)
from .report import load_cases, write_output_set

CENSORING_ESTIMATOR = "censoring theory"
ATTRIBUTION_CSV = "attribution.csv"
ATTRIBUTION_REALIZATIONS_CSV = "attribution_realizations.csv"
ATTRIBUTION_EFFECTS_CSV = "attribution_effects.csv"
EXTRAPOLATION_CSV = "attribution_extrapolation.csv"
ATTRIBUTION_FIGURE = "fig_attribution"
ESTIMATORS_CSV = "attribution_estimators.csv"
FRAMES_CSV = "attribution_frames.csv"
FRAME_EFFECTS_CSV = "attribution_frame_effects.csv"
#: What a frame of a condition is compared on with the same frame of the baseline's run
#: of the same wad: the stress, both estimators of l_c, and how long each was held.
FRAME_VALUES = {"S": "S_over_Ef", "lc": "lc_over_d", "lc_count": "lc_count_over_d"}
FRAME_COLUMNS = ("condition", "baseline", "seed", "frame", "rho_d2", "rho_over_rho0",
                 *(f"{k}_ratio" for k in FRAME_VALUES), "hold_steps", "baseline_hold_steps")
FRAME_EFFECT_COLUMNS = ("condition", "baseline", "frame", "rho_over_rho0", "quantity",
                        "n_pairs", "ratio", "lo", "hi")
UNPAIRED_FRAMES_CSV = "attribution_unpaired_frames.csv"
#: What a frame of a condition on other wads is compared on with the baseline's frame at
#: the same ρ/ρ0: the seeds' means of each (other wads, so there is nothing to pair).
UNPAIRED_FRAME_VALUES = {**FRAME_VALUES, "load_contacts": "n_load_contacts",
                         "hold_steps": "hold_steps"}
UNPAIRED_FRAME_COLUMNS = ("condition", "baseline", "frame", "rho_over_rho0", "quantity",
                       "n_condition", "n_baseline", "condition_mean", "baseline_mean",
                       "ratio", "ratio_seed_min", "ratio_seed_max")
#: Two frames stand at the same ρ/ρ0 where their logarithms agree within this: conditions
#: built on the same grid agree to the rounding of a declared ratio (4.9141 for 7^(9/11)
#: moves the log by 1e-5), far below a frame's spacing (ln 1.19 = 0.17).
UNPAIRED_FRAME_TOLERANCE = 1e-3
#: Estimator differences within each condition, paired by realization (the same frames):
#: what censoring does to the slope (theory, and measured), and what it leaves.
ESTIMATOR_CONTRASTS = (("paper", "poisson ML"), (CENSORING_ESTIMATOR, "poisson ML"),
                       ("paper", CENSORING_ESTIMATOR))
ESTIMATOR_COLUMNS = ("condition", "estimator", "minus", "n_pairs", "difference", "lo",
                     "hi", "p")
EXTRAPOLATION_COLUMNS = ("estimator", "n_conditions", "slope_at_infinite_lc0", "lo", "hi",
                         "coefficient_d_over_lc0", "model")


#: The fewest frames a condition keeps in ``rho_over_rho0_range``: a slope and its
#: curvature term need three.
MIN_FRAMES = 3
#: A frame at a range's end counts as inside it within this relative rounding, so that a
#: compaction ratio written to four digits keeps the frame it names.
RANGE_ROUNDING = 1e-9


def load_condition(name: str, runs: list[str | os.PathLike],
                   rho_over_rho0_range: tuple[float, float] | None = None):
    """The one case that ``runs`` make, labelled ``name``; with ``rho_over_rho0_range``
    (lo, hi), only its frames at lo ≤ ρ/ρ0 ≤ hi."""
    cases = load_cases(runs)
    if len(cases) != 1:
        raise InputError(f"condition {name!r}: its runs form {len(cases)} cases "
                         f"({'; '.join(c.label for c in cases)}): a condition is one case "
                         "(runs that differ in the seed only)")
    case = replace(cases[0], label=name)
    if rho_over_rho0_range is None:
        return case
    lo, hi = rho_over_rho0_range
    ratio = case.table["rho_d2"] / case.rho0
    inside = (ratio >= lo * (1 - RANGE_ROUNDING)) & (ratio <= hi * (1 + RANGE_ROUNDING))
    kept = case.table[inside]
    if kept["frame"].nunique() < MIN_FRAMES:
        raise InputError(f"condition {name!r}: {kept['frame'].nunique()} frame(s) at "
                         f"rho/rho0 in [{lo:g}, {hi:g}]; rho_over_rho0_range must keep at "
                         f"least {MIN_FRAMES}")
    return replace(case, table=kept.reset_index(drop=True))


def censoring_fits(case) -> pd.DataFrame:
    """Per realization, the slope of the paper's estimator that censoring alone predicts:
    :func:`poisson_interior_mean` at the frame's Poisson ML spacing on the wad's fibre
    lengths (realizations.csv rows; empty where a wad cannot be had)."""
    rows = []
    for run, seed, t in zip(case.runs, case.seeds, realization_tables(case)):
        lengths = run_fibre_lengths(run)
        if lengths is None or "lc_count_over_d" not in t:
            return pd.DataFrame(columns=list(REALIZATION_COLUMNS))
        spacing = t["lc_count_over_d"].to_numpy(dtype=float)
        ok = np.isfinite(spacing) & (spacing > 0) & np.isfinite(t["lc_over_d"].to_numpy(float))
        predicted = [poisson_interior_mean(1.0 / s, lengths) for s in spacing[ok]]
        rows.append(pd.DataFrame({"realization": seed, "rho_d2": t["rho_d2"][ok],
                                  "value": predicted}))
    if not rows:
        return pd.DataFrame(columns=list(REALIZATION_COLUMNS))
    fits = realization_fits(pd.concat(rows, ignore_index=True))
    run_of = dict(zip(case.seeds, map(str, case.runs)))
    return fits.assign(case=case.label, run=fits["realization"].map(run_of),
                       seed=fits["realization"], quantity="lc",
                       estimator=CENSORING_ESTIMATOR, exponent=fits["slope"]) \
        .reindex(columns=list(REALIZATION_COLUMNS))


def _censoring_row(case, fits: pd.DataFrame, template: pd.Series) -> dict:
    ci = t_interval(fits["exponent"])
    return {**{k: template.get(k, np.nan) for k in INFERENCE_COLUMNS},
            "estimator": CENSORING_ESTIMATOR, "exponent_mean": ci["mean"],
            "exponent_lo": ci["lo"], "exponent_hi": ci["hi"], "exponent_sd": ci["sd"],
            "n_realizations": ci["n"], "residual_lag1": float(fits["residual_lag1"].mean()),
            **{k: np.nan for k in ("exponent_pooled", "exponent_pooled_lo",
                                   "exponent_pooled_hi", "curvature", "curvature_lo",
                                   "curvature_hi", "curvature_p", "davies_p",
                                   "breakpoint_rho_d2", "slope_before", "slope_after",
                                   "bic_line", "bic_quadratic", "bic_broken")},
            "breakpoint_supported": False}


def estimator_contrasts(realizations: pd.DataFrame,
                        confidence: float = CONFIDENCE) -> pd.DataFrame:
    """attribution_estimators.csv: within each condition, the l_c slope of one estimator
    minus another's (:data:`ESTIMATOR_CONTRASTS`), paired by realization."""
    rows = []
    lc = realizations[realizations["quantity"] == "lc"]
    for condition, group in lc.groupby("case", sort=False):
        by = {e: g.set_index("seed")["exponent"] for e, g in group.groupby("estimator")}
        for a, b in ESTIMATOR_CONTRASTS:
            if a in by and b in by:
                d = paired_difference(by[b], by[a], confidence)
                rows.append({"condition": condition, "estimator": a, "minus": b,
                             **{k: d[k] for k in ("n_pairs", "difference", "lo", "hi",
                                                  "p")}})
    return pd.DataFrame(rows, columns=list(ESTIMATOR_COLUMNS))


def frame_contrasts(cases, baseline) -> pd.DataFrame:
    """attribution_frames.csv: every frame of every condition that shares its wads with
    ``baseline`` (the same seed and generation), against the baseline's frame of the
    same wad at the same density (to 1e-9): the ratios of S and of both l_c estimators,
    and both holds. A density either run lacks, or did not keep as settled, is left out.

    Where two conditions differ only in how long a frame is held, the ratio is what the
    shorter hold's first passage misses, frame by frame, on one wad (the settling error),
    which the slopes alone would average away."""
    # Every table brings the same columns (NaN where a run lacks one), so that the merge
    # suffixes each of them and a column only one side has cannot pass as the other's.
    columns = ["frame", "rho_d2", "hold_steps", *FRAME_VALUES.values()]

    def keyed(t: pd.DataFrame) -> pd.DataFrame:
        return t.reindex(columns=columns).assign(
            rho_key=np.round(np.log(t["rho_d2"].to_numpy(float)), 9))

    rows = []
    base_by_seed = dict(zip(baseline.seeds, realization_tables(baseline)))
    for case in cases:
        if case is baseline or not same_wads(case, baseline):
            continue
        for seed, t in zip(case.seeds, realization_tables(case)):
            if seed not in base_by_seed:
                continue
            both = keyed(t).merge(keyed(base_by_seed[seed]), on="rho_key",
                                  suffixes=("", "_base"), validate="one_to_one")
            with np.errstate(divide="ignore", invalid="ignore"):
                ratios = {f"{k}_ratio": both[c].to_numpy(float)
                          / both[f"{c}_base"].to_numpy(float)
                          for k, c in FRAME_VALUES.items()}
            rows.append(pd.DataFrame({
                "condition": case.label, "baseline": baseline.label, "seed": seed,
                "frame": both["frame"], "rho_d2": both["rho_d2"],
                "rho_over_rho0": both["rho_d2"] / case.rho0, **ratios,
                "hold_steps": both["hold_steps"],
                "baseline_hold_steps": both["hold_steps_base"]}))
    if not rows:
        return pd.DataFrame(columns=list(FRAME_COLUMNS))
    return pd.concat(rows, ignore_index=True).reindex(columns=list(FRAME_COLUMNS))


def frame_effects(frames: pd.DataFrame, confidence: float = CONFIDENCE) -> pd.DataFrame:
    """attribution_frame_effects.csv: at each frame of each condition, the ratios of
    :func:`frame_contrasts` over the wads both share, as a geometric mean with its
    Student-t interval over realizations (taken on the log of the ratio, where a
    multiplicative effect is additive and ratios above and below 1 weigh alike).

    A tidy table: one row per condition, frame and quantity (``S``, ``lc``,
    ``lc_count``); with one pair the interval is NaN, as for every realization interval.
    Where the condition is the baseline's wads held longer, this is the first-passage
    error of the baseline's protocol, frame by frame, with the scatter of the wads."""
    rows = []
    for (condition, base, frame), group in frames.groupby(
            ["condition", "baseline", "frame"], sort=False):
        for quantity in FRAME_VALUES:
            with np.errstate(divide="ignore", invalid="ignore"):
                log_ratio = np.log(group[f"{quantity}_ratio"].to_numpy(float))
            t = t_interval(log_ratio, confidence)
            rows.append({"condition": condition, "baseline": base, "frame": frame,
                         "rho_over_rho0": float(group["rho_over_rho0"].mean()),
                         "quantity": quantity, "n_pairs": t["n"],
                         "ratio": float(np.exp(t["mean"])), "lo": float(np.exp(t["lo"])),
                         "hi": float(np.exp(t["hi"]))})
    return pd.DataFrame(rows, columns=list(FRAME_EFFECT_COLUMNS))


def unpaired_frames(cases, baseline) -> pd.DataFrame:
    """attribution_unpaired_frames.csv: every frame of each condition on other wads than
    the ``baseline``'s (another scale, bead spacing or fibre length: :func:`frame_contrasts`
    pairs the rest) against the baseline's frame at the same ρ/ρ0 (the same stage of the
    same protocol), on the seeds' means: S, both l_c estimators, the load-bearing contacts
    and the hold, as the condition's mean, the baseline's, their ratio, and the range of
    the ratio over the condition's seeds (each seed against the baseline's mean).

    Nothing pairs; what a frame table adds to the slopes is where along the compression
    the conditions part (a slope difference from the densest frames alone reads the same
    as one spread over the range). A ρ/ρ0 either side lacks is left out."""
    def per_frame(case) -> pd.DataFrame:
        long = pd.concat([t.reindex(columns=["frame", "rho_d2", *UNPAIRED_FRAME_VALUES.values()])
                          .assign(seed=seed)
                          for seed, t in zip(case.seeds, realization_tables(case))])
        log_ratio = np.log(long["rho_d2"].to_numpy(float) / case.rho0)
        return long.assign(log_ratio=log_ratio)

    base = per_frame(baseline)
    base_mean = base.groupby("frame").mean(numeric_only=True)
    n_base = base.groupby("frame")["seed"].nunique()
    base_log = base_mean["log_ratio"].to_numpy(float)
    rows = []
    for case in cases:
        if case is baseline or same_wads(case, baseline):
            continue
        mine = per_frame(case)
        for _, group in mine.groupby("frame", sort=True):
            gap = np.abs(base_log - group["log_ratio"].mean())
            if not len(gap) or gap.min() > UNPAIRED_FRAME_TOLERANCE:
                continue
            key = base_mean.index[int(np.argmin(gap))]
            for quantity, column in UNPAIRED_FRAME_VALUES.items():
                b = float(base_mean.loc[key, column])
                values = group[column].to_numpy(float)
                with np.errstate(divide="ignore", invalid="ignore"):
                    seeds = values / b
                rows.append({"condition": case.label, "baseline": baseline.label,
                             "frame": int(group["frame"].iloc[0]),
                             "rho_over_rho0": float((group["rho_d2"] / case.rho0).mean()),
                             "quantity": quantity,
                             "n_condition": int(group["seed"].nunique()),
                             "n_baseline": int(n_base.loc[key]),
                             "condition_mean": float(values.mean()), "baseline_mean": b,
                             "ratio": float(values.mean() / b) if b else np.nan,
                             "ratio_seed_min": float(np.min(seeds)),
                             "ratio_seed_max": float(np.max(seeds))})
    return pd.DataFrame(rows, columns=list(UNPAIRED_FRAME_COLUMNS))


def extrapolate(table: pd.DataFrame, conditions: list[str],
                confidence: float = CONFIDENCE) -> pd.DataFrame:
    """The model slope = s∞ + a·(d/l_c(ρ0)) over the ``conditions`` of a scale series,
    for each l_c estimator: weighted least squares (``statsmodels`` WLS, weights from the
    realization intervals' half-widths) with s∞'s interval; with two conditions the line
    is exact and has no interval (NaN), which the table says."""
    import statsmodels.api as sm

    rows = []
    lc = table[(table["quantity"] == "lc") & table["case"].isin(conditions)]
    for estimator, group in lc.groupby("estimator", sort=False):
        group = group[np.isfinite(group["lc0_over_d"].to_numpy(dtype=float))
                      & np.isfinite(group["exponent_mean"].to_numpy(dtype=float))]
        x = 1.0 / group["lc0_over_d"].to_numpy(dtype=float)
        y = group["exponent_mean"].to_numpy(dtype=float)
        half = (group["exponent_hi"] - group["exponent_lo"]).to_numpy(dtype=float) / 2
        base = {"estimator": estimator, "n_conditions": len(group),
                "model": "slope = s_inf + a*d/lc0"}
        if len(group) < 2 or np.ptp(x) == 0:
            rows.append({**base, "slope_at_infinite_lc0": np.nan, "lo": np.nan,
                         "hi": np.nan, "coefficient_d_over_lc0": np.nan})
            continue
        if len(group) == 2 or not np.all(np.isfinite(half) & (half > 0)):
            a, s_inf = np.polyfit(x, y, 1)
            rows.append({**base, "slope_at_infinite_lc0": float(s_inf), "lo": np.nan,
                         "hi": np.nan, "coefficient_d_over_lc0": float(a)})
            continue
        fit = sm.WLS(y, sm.add_constant(x), weights=1.0 / half**2).fit()
        lo, hi = np.asarray(fit.conf_int(1.0 - confidence))[0]
        rows.append({**base, "slope_at_infinite_lc0": float(fit.params[0]),
                     "lo": float(lo), "hi": float(hi),
                     "coefficient_d_over_lc0": float(fit.params[1])})
    return pd.DataFrame(rows, columns=list(EXTRAPOLATION_COLUMNS))


def attribution(conditions: dict[str, list], out: str | os.PathLike, *,
                baseline: str | None = None, scale: list[str] | None = None,
                rho_over_rho0_range: tuple[float, float] | None = None) -> pd.DataFrame:
    """Fit every condition (``{name: run folders}``), write ``attribution.csv`` (one row
    per condition and estimator, with the groups), ``attribution_realizations.csv``,
    ``attribution_effects.csv`` (every condition against ``baseline``, or every pair),
    ``attribution_estimators.csv`` (:func:`estimator_contrasts`),
    ``attribution_frames.csv`` (:func:`frame_contrasts`, with a baseline),
    ``attribution_frame_effects.csv`` (:func:`frame_effects`, over the seeds),
    ``attribution_extrapolation.csv`` (over the ``scale`` conditions, if two or more),
    ``attribution_unpaired_frames.csv`` (:func:`unpaired_frames`, the conditions on
    other wads against the baseline frame by frame)
    and ``fig_attribution.{png,pdf}`` (the slope against l_c(ρ0) and against fibre
    length over l_c(ρ0)) as one set in ``out``; returns the table.

    ``rho_over_rho0_range`` (lo, hi) fits every condition over lo ≤ ρ/ρ0 ≤ hi only:
    conditions that compress to different ratios, or keep different frames as settled,
    are compared over the same relative range, since the log–log curve bends (the
    curvature term) and a slope depends on its range. Where lo > 1, the groups' l_c(ρ0)
    and the stress fit's ρ0 are those of the first frame kept (S − S₁ = K(ρ^n − ρ₁^n) is
    the same law)."""
    if not conditions:
        raise InputError("attribution needs at least one condition (NAME=RUN [RUN ...])")
    if baseline is not None and baseline not in conditions:
        raise InputError(f"baseline {baseline!r} is not one of the conditions "
                         f"({', '.join(conditions)})")
    unknown = [s for s in scale or [] if s not in conditions]
    if unknown:
        raise InputError(f"scale condition(s) {unknown} are not among the conditions")
    lc_at = r"\rho_0"                 # the density of the groups' l_c, for the figure
    if rho_over_rho0_range is not None:
        lo, hi = rho_over_rho0_range
        if not 1.0 <= lo < hi:
            raise InputError(f"rho_over_rho0_range must be (lo, hi) with 1 <= lo < hi "
                             f"(a range from rho0 on), got ({lo:g}, {hi:g})")
        if lo > 1.0:
            lc_at = rf"{lo:g}\,\rho_0"
    cases = [load_condition(name, runs, rho_over_rho0_range)
             for name, runs in conditions.items()]
    tables, per_run = [], []
    for case in cases:
        inference, realizations, _ = case_inference(case)
        censored = censoring_fits(case)
        if len(censored):
            template = inference[inference["estimator"] == "paper"].iloc[0]
            inference = pd.concat([inference, pd.DataFrame(
                [_censoring_row(case, censored, template)])], ignore_index=True)
            realizations = pd.concat([realizations, censored], ignore_index=True)
        tables.append(inference)
        per_run.append(realizations)
    table = pd.concat(tables, ignore_index=True).rename(columns={"case": "condition"})
    realizations = pd.concat(per_run, ignore_index=True)
    effects = case_comparisons(cases, realizations)
    if baseline is not None:
        effects = effects[(effects["case_a"] == baseline) | (effects["case_b"] == baseline)]
    extrapolation = extrapolate(table.rename(columns={"condition": "case"}), scale or [])
    contrasts = estimator_contrasts(realizations)
    frames = frame_contrasts(cases, cases[list(conditions).index(baseline)]) \
        if baseline is not None else pd.DataFrame(columns=list(FRAME_COLUMNS))
    unpaired = unpaired_frames(cases, cases[list(conditions).index(baseline)]) \
        if baseline is not None else pd.DataFrame(columns=list(UNPAIRED_FRAME_COLUMNS))
    from .plotting import plot_attribution

    write_output_set(Path(out), {
        ATTRIBUTION_CSV: table.to_csv(index=False),
        ATTRIBUTION_REALIZATIONS_CSV: realizations.rename(columns={"case": "condition"})
        .to_csv(index=False),
        ATTRIBUTION_EFFECTS_CSV: effects.rename(columns={"case_a": "condition_a",
                                                         "case_b": "condition_b"})
        .to_csv(index=False),
        ESTIMATORS_CSV: contrasts.to_csv(index=False),
        FRAMES_CSV: frames.to_csv(index=False),
        FRAME_EFFECTS_CSV: frame_effects(frames).to_csv(index=False),
        EXTRAPOLATION_CSV: extrapolation.to_csv(index=False),
        UNPAIRED_FRAMES_CSV: unpaired.to_csv(index=False)},
        [(ATTRIBUTION_FIGURE, lambda: plot_attribution(table, lc_at=lc_at))])
    return table
