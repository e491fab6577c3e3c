"""A study's cases with the realization as the unit, and the groups that could move a slope.

For each case of a report (:class:`wadsim.study.report.Case`) and each estimator of l_c:

- **the paper's** (``lc_over_d``): the mean interior segment between load-bearing contacts,
  dangling ends dropped. A gap longer than its fibre can never be seen, so on fibres not
  much longer than l_c it is biased low (:func:`wadsim.analysis.segments.
  poisson_interior_mean` gives by how much for Poisson contacts);
- **Poisson maximum likelihood** (``lc_count_over_d``): total fibre length over the
  number of load-bearing contact points, L/(2N), which counts the dangling ends and the
  fibres without contacts as the exposure they are, and so is not censored
  (:func:`wadsim.analysis.segments.poisson_spacing`);

it fits every realization on its own, gives their mean with a Student-t interval beside
the pooled fit (errors clustered by realization), tests one power law for curvature and
for a breakpoint, and gives local slopes with between-realization intervals
(:mod:`wadsim.analysis.realizations`). The stress exponent n is fitted per realization
too. Cases are compared as paired differences where they share wads (the same seed and
generation), as Welch differences where they do not.

The groups (:func:`case_groups`) are what a slope may depend on besides the physics:
l_c(ρ0), fibre length over it, L_p, b, the drive, ρ0 over the onset, the volume fraction
range. They go beside every fit.
"""

from __future__ import annotations

import functools
import itertools
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from ..analysis.cycles import CYCLE_STAGES
from ..analysis.realizations import (breakpoint_test, clustered_fit, paired_difference,
                                     realization_fits, realization_local_slopes,
                                     single_realization_difference, t_interval)
from ..analysis.scaling import CONFIDENCE, SLOPE_WINDOW, fit_stress
from ..builder import built_wad
from ..errors import WadsimError
from ..fibres.parameters import WAD_KEYS
from ..rundir import RunDir

#: (quantity, estimator, results.csv column) of every l_c estimator the study reports.
LC_ESTIMATORS = (("lc", "paper", "lc_over_d"), ("lc", "poisson ML", "lc_count_over_d"))
#: The stress exponent, fitted per realization as ΔS = K·(ρ^n − ρ0^n) with n free.
STRESS_ESTIMATOR = ("S", "n free", "S_over_Ef")

GROUP_COLUMNS = ("lc0_over_d", "lc0_network", "fibre_length_mean_over_d",
                 "fibre_length_mean_over_lc0", "fibre_length_median_over_lc0",
                 "fibres_shorter_than_lc0", "persistence_length_over_d",
                 "bead_spacing_over_d", "max_fibre_length_over_d", "compaction_drive",
                 "compression_drive", "rho0_over_onset", "phi_lo", "phi_hi")
INFERENCE_COLUMNS = ("case", "quantity", "estimator", "rho_lo", "rho_hi", "n_realizations",
                     "n_frames", "exponent_pooled", "exponent_pooled_lo",
                     "exponent_pooled_hi", "exponent_mean", "exponent_lo", "exponent_hi",
                     "exponent_sd", "residual_lag1", "curvature", "curvature_lo",
                     "curvature_hi", "curvature_p", "davies_p", "breakpoint_supported",
                     "breakpoint_rho_d2", "slope_before", "slope_after", "bic_line",
                     "bic_quadratic", "bic_broken", "n2_fits_better", *GROUP_COLUMNS)
REALIZATION_COLUMNS = ("case", "run", "seed", "quantity", "estimator", "exponent",
                       "n_points", "residual_lag1", "misfit_n2", "misfit_n3")
LOCAL_SLOPE_COLUMNS = ("case", "estimator", "rho_d2", "slope", "slope_lo", "slope_hi",
                       "slope_sd", "n_realizations")
PAIRED_COLUMNS = ("case_a", "case_b", "quantity", "estimator", "paired", "n_a", "n_b",
                  "difference", "lo", "hi", "p", "test")
#: How :func:`case_comparisons` compared two cases (its ``test`` column).
PAIRED_TEST, WELCH_TEST, SINGLE_TEST = "paired t", "Welch", "single realization"


def realization_tables(case) -> list[pd.DataFrame]:
    """Each realization's monotonic loading on the frames the case keeps (those that
    settled in every realization, :func:`wadsim.study.report.load_cases`)."""
    frames = set(case.table["frame"])
    return [p[~p["stage"].isin(CYCLE_STAGES) & p["frame"].isin(frames)]
            .reset_index(drop=True) for p in case.paths]


def _points(case, column: str, tables: list[pd.DataFrame]) -> pd.DataFrame:
    """(realization, ρ, value) of ``column`` on the frames where every realization has a
    positive value, so that every realization's fit covers the same range."""
    good = None
    for t in tables:
        v = t[column].to_numpy(dtype=float)
        ok = set(t["frame"][np.isfinite(v) & (v > 0)])
        good = ok if good is None else good & ok
    rows = [t[t["frame"].isin(good or set())].assign(realization=seed)
            for seed, t in zip(case.seeds, tables)]
    p = pd.concat(rows, ignore_index=True) if rows else pd.DataFrame()
    return p.rename(columns={column: "value"})[["realization", "rho_d2", "value"]] \
        if len(p) else pd.DataFrame(columns=["realization", "rho_d2", "value"])


@functools.lru_cache(maxsize=64)
def _fibre_lengths(path: str) -> np.ndarray | None:
    try:
        return built_wad(RunDir(path)).fibre_lengths()
    except (WadsimError, OSError):
        return None


def run_fibre_lengths(run) -> np.ndarray | None:
    """The contour length [d] of every fibre of a run's wad (its wad.npz, or the wad
    generated again and checked against the data file's digest, for an archive); None
    where the wad cannot be had. Cached: a report reads each wad once."""
    return _fibre_lengths(str(Path(run).resolve()))


def case_groups(case, tables: list[pd.DataFrame] | None = None) -> dict:
    """The groups beside a case's fits (:data:`GROUP_COLUMNS`). l_c(ρ0) is the mean over
    realizations of the load-bearing l_c at ρ0, or of all crossings' where ρ0 carries no
    load (a relaxed reference), ``lc0_network`` says which. Fibre lengths are pooled over
    the realizations' wads (read, or generated again and checked, for an archive); NaN
    where a wad cannot be had."""
    tables = realization_tables(case) if tables is None else tables
    scene = case.scene
    first = [t.iloc[0] for t in tables]
    lc0 = np.array([r["lc_over_d"] for r in first], dtype=float)
    network = "load"
    if not np.all(np.isfinite(lc0)):
        lc0, network = np.array([r["lc_geom_over_d"] for r in first], dtype=float), "geometric"
    lc0 = float(np.mean(lc0))
    per_run = [run_fibre_lengths(run) for run in case.runs]
    lengths = np.array([]) if any(x is None for x in per_run) else np.concatenate(per_run)
    phi = np.concatenate([t["phi"].to_numpy(dtype=float) for t in tables]) \
        if all("phi" in t for t in tables) else np.array([])
    phi = phi[np.isfinite(phi)]
    onset = case.onset
    have = len(lengths) > 0 and np.isfinite(lc0)
    return {"lc0_over_d": lc0, "lc0_network": network,
            "fibre_length_mean_over_d": float(lengths.mean()) if len(lengths) else np.nan,
            "fibre_length_mean_over_lc0": float(lengths.mean() / lc0) if have else np.nan,
            "fibre_length_median_over_lc0": float(np.median(lengths) / lc0) if have
            else np.nan,
            "fibres_shorter_than_lc0": float(np.mean(lengths < lc0)) if have else np.nan,
            "persistence_length_over_d": float(scene["persistence_length"]),
            "bead_spacing_over_d": float(scene["bead_spacing"]),
            "max_fibre_length_over_d": np.nan if scene.get("max_fibre_length") is None
            else float(scene["max_fibre_length"]),
            "compaction_drive": scene.get("compaction_drive", "punch"),
            "compression_drive": scene.get("compression_drive", "punch"),
            "rho0_over_onset": np.nan if onset is None else float(case.rho0 / onset),
            "phi_lo": float(phi.min()) if len(phi) else np.nan,
            "phi_hi": float(phi.max()) if len(phi) else np.nan}


def _stress_per_realization(case, tables) -> pd.DataFrame:
    """n free, and the misfits of n = 2 and n = 3, fitted on each realization alone."""
    rows = []
    for run, seed, t in zip(case.runs, case.seeds, tables):
        rho, s = t["rho_d2"].to_numpy(dtype=float), t["S_over_Ef"].to_numpy(dtype=float)
        ds, rho0 = s - s[0], float(rho[0])
        # Relative weights, as the pooled fits have (a constant relative error of S,
        # wadsim.study.report._err): unweighted, the densest frames alone would set n.
        weight = np.abs(s)
        free = fit_stress(rho, ds, weight, rho0=rho0)
        misfit = {n: fit_stress(rho, ds, weight, rho0=rho0, n=n)["rms_residual"]
                  for n in (2.0, 3.0)}
        rows.append({"case": case.label, "run": str(run), "seed": seed, "quantity": "S",
                     "estimator": STRESS_ESTIMATOR[1], "exponent": free["n"],
                     "n_points": free["n_points"], "residual_lag1": np.nan,
                     "misfit_n2": misfit[2.0], "misfit_n3": misfit[3.0]})
    return pd.DataFrame(rows, columns=list(REALIZATION_COLUMNS))


def case_inference(case, groups: dict | None = None, detected_regimes: int | None = None) \
        -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """(inference rows, per-realization rows, local-slope rows) of one case; see the
    module. ``groups`` (:func:`case_groups`, computed if not given) go beside every row;
    ``detected_regimes`` is the report's own regime count (fits.csv), kept beside the
    breakpoint test so that a reader sees where the two agree."""
    tables = realization_tables(case)
    groups = case_groups(case, tables) if groups is None else groups
    inference, per_run, local = [], [], []
    for quantity, estimator, column in LC_ESTIMATORS:
        if not all(column in t for t in tables):    # results written before it existed
            continue
        points = _points(case, column, tables)
        fits = realization_fits(points)
        ci = t_interval(fits["slope"])
        pooled = clustered_fit(points)
        broken = breakpoint_test(points)
        rho = points["rho_d2"].to_numpy(dtype=float)
        inference.append({
            "case": case.label, "quantity": quantity, "estimator": estimator,
            "rho_lo": float(rho.min()) if len(rho) else np.nan,
            "rho_hi": float(rho.max()) if len(rho) else np.nan,
            "n_realizations": ci["n"], "n_frames": int(points["rho_d2"].nunique()),
            "exponent_pooled": pooled["slope"], "exponent_pooled_lo": pooled["slope_lo"],
            "exponent_pooled_hi": pooled["slope_hi"], "exponent_mean": ci["mean"],
            "exponent_lo": ci["lo"], "exponent_hi": ci["hi"], "exponent_sd": ci["sd"],
            "residual_lag1": float(fits["residual_lag1"].mean()) if len(fits) else np.nan,
            **{k: pooled[k] for k in ("curvature", "curvature_lo", "curvature_hi",
                                      "curvature_p")},
            "davies_p": broken["davies_p"], "breakpoint_supported": broken["supported"],
            **{k: broken[k] for k in ("breakpoint_rho_d2", "slope_before", "slope_after",
                                      "bic_line", "bic_quadratic", "bic_broken")},
            **groups})
        run_of = dict(zip(case.seeds, map(str, case.runs)))
        per_run.append(fits.assign(case=case.label, run=fits["realization"].map(run_of),
                                   seed=fits["realization"], quantity=quantity,
                                   estimator=estimator, exponent=fits["slope"])
                       .reindex(columns=list(REALIZATION_COLUMNS)))
        local.append(realization_local_slopes(points, SLOPE_WINDOW)
                     .assign(case=case.label, estimator=estimator)
                     .reindex(columns=list(LOCAL_SLOPE_COLUMNS)))
    stress = _stress_per_realization(case, tables)
    ci = t_interval(stress["exponent"])
    rho = np.concatenate([t["rho_d2"].to_numpy(dtype=float) for t in tables])
    inference.append({"case": case.label, "quantity": "S", "estimator": STRESS_ESTIMATOR[1],
                      "rho_lo": float(rho.min()), "rho_hi": float(rho.max()),
                      "n_realizations": ci["n"], "n_frames": len(tables[0]),
                      "exponent_mean": ci["mean"], "exponent_lo": ci["lo"],
                      "exponent_hi": ci["hi"], "exponent_sd": ci["sd"],
                      "n2_fits_better": int((stress["misfit_n2"] < stress["misfit_n3"]).sum()),
                      **groups})
    per_run.append(stress)
    out = pd.DataFrame(inference).reindex(columns=list(INFERENCE_COLUMNS))
    out["detected_regimes"] = detected_regimes
    return (out, pd.concat(per_run, ignore_index=True),
            pd.concat(local, ignore_index=True))


def same_wads(a, b) -> bool:
    """Whether two cases hold the same wads seed by seed (their wad keys agree)."""
    return all(a.scene.get(k) == b.scene.get(k) for k in WAD_KEYS)


def case_comparisons(cases, realizations: pd.DataFrame,
                     confidence: float = CONFIDENCE) -> pd.DataFrame:
    """paired.csv: every two cases, every estimator, exponent of case b minus case a over
    realizations. Paired by seed (``scipy.stats.ttest_rel``) where the cases share wads;
    a Welch interval (``scipy.stats.ttest_ind``, unequal variances) where they do not;
    where one of two cases on other wads has a single realization, the single-case t
    against the other's spread (:func:`single_realization_difference`). The ``test``
    column says which; a comparison with no interval has none there."""
    rows = []
    for a, b in itertools.combinations(cases, 2):
        paired = same_wads(a, b)
        for (quantity, estimator), _ in realizations.groupby(["quantity", "estimator"],
                                                              sort=False):
            def series(case):
                r = realizations[(realizations["case"] == case.label)
                                 & (realizations["quantity"] == quantity)
                                 & (realizations["estimator"] == estimator)]
                return r.set_index("seed")["exponent"].dropna()
            sa, sb = series(a), series(b)
            base = {"case_a": a.label, "case_b": b.label, "quantity": quantity,
                    "estimator": estimator, "paired": paired, "n_a": len(sa),
                    "n_b": len(sb)}
            if paired:
                d = paired_difference(sa, sb, confidence)
                rows.append({**base, **{k: d[k] for k in ("difference", "lo", "hi", "p")},
                             "test": PAIRED_TEST if np.isfinite(d["lo"]) else ""})
                continue
            diff = float(sb.mean() - sa.mean()) if len(sa) and len(sb) else np.nan
            lo = hi = p = np.nan
            test_name = ""
            if len(sa) > 1 and len(sb) > 1 and (np.ptp(sa) > 0 or np.ptp(sb) > 0):
                test = stats.ttest_ind(sb, sa, equal_var=False)
                ci = test.confidence_interval(confidence)
                lo, hi, p = float(ci.low), float(ci.high), float(test.pvalue)
                test_name = WELCH_TEST
            elif min(len(sa), len(sb)) == 1 and max(len(sa), len(sb)) > 1:
                # b − a either way round: the single realization's side sets the sign.
                if len(sb) == 1:
                    d = single_realization_difference(sa, float(sb.iloc[0]), confidence)
                    lo, hi = d["lo"], d["hi"]
                else:
                    d = single_realization_difference(sb, float(sa.iloc[0]), confidence)
                    lo, hi = -d["hi"], -d["lo"]
                p = d["p"]
                test_name = SINGLE_TEST if np.isfinite(p) else ""
            rows.append({**base, "difference": diff, "lo": lo, "hi": hi, "p": p,
                         "test": test_name})
    return pd.DataFrame(rows, columns=list(PAIRED_COLUMNS))
