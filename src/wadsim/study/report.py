"""``wadsim report``: the paper's study from run folders — cases, fits, figures.

Run folders are grouped into *cases* by their reference state and ρ0 (runs of one case
differ by seed only: they are realizations). For each case the frames from ρ0 on are
combined as mean ± standard error (:func:`wadsim.analysis.scaling.combine_realizations`), the
local slope of log l_c vs log ρ is split into regimes of constant slope, and over each
regime l_c is fitted as a power law of ρ and ΔS = S − S(ρ0) as K·(ρ^n − ρ0^n) with n free,
n = 2 and n = 3 (van Wyk). Output: ``fits.csv``, ``curves.csv`` (the combined curves the
figures show), Fig. 2 (l_c vs ρ) and Fig. 4 (S vs ρ) as PNG and PDF, and a text summary.
"""

from __future__ import annotations

import json
import math
import os
import warnings
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..analysis.cycles import CYCLE_COLUMNS, CYCLE_STAGES, cycles_table
from ..analysis.scaling import (SLOPE_WINDOW, combine_realizations, detect_regimes,
                                fit_power_law, fit_stress, local_slopes)
from ..errors import FileFormatError, InputError
from ..fileio import atomic_write_text, file_digest
from ..fibres.parameters import derived_defaults
from ..protocol.frames import LOAD_BEARING_TRANSMISSION, load_bearing_from, transmission
from ..rundir import RESULTS_CSV, THRESHOLDS_CSV, RunDir
from .inference import (GROUP_COLUMNS, case_comparisons, case_groups, case_inference)

FITS_CSV = "fits.csv"
CYCLES_CSV = "cycles.csv"
CURVES_CSV = "curves.csv"
#: The mechanism's columns of results.csv the report combines and draws (Fig. M).
MECHANISM_COLUMNS = ("nonaffinity", "nonaffinity_load", "orientation_zz", "orientation_max",
                     "formation_rate_d2", "random_contact_rate_d2", "lc_regime_rate_d2")
#: One row per run folder the report used: its case, seed and provenance.
RUNS_CSV = "runs.csv"
SUMMARY_TXT = "summary.txt"
#: The pooled fits (frames weighted by the realizations' standard error), then the
#: groups that could move them (:func:`wadsim.study.inference.case_groups`).
FIT_COLUMNS = ("case", "quantity", "regime", "model", "rho_lo", "rho_hi", "n_points",
               "slope", "slope_lo", "slope_hi", "prefactor", "n", "n_lo", "n_hi", "K",
               "K_err", "chi2_red", "rms_residual", *GROUP_COLUMNS)
#: The realization as the unit (:mod:`wadsim.study.inference`): per case and estimator,
#: each realization's fits, their local slopes, and the cases compared.
INFERENCE_CSV = "inference.csv"
REALIZATIONS_CSV = "realizations.csv"
LOCAL_SLOPES_CSV = "local_slopes.csv"
PAIRED_CSV = "paired.csv"
#: Every file of one report and its SHA-256, written last (see write_output_set).
REPORT_MANIFEST = "report.sha256.json"
#: The l_c slope for each load-bearing threshold (the analysis' sensitivity table) and for
#: all crossings: how much the claim depends on which contacts count as carrying load.
THRESHOLD_FITS_CSV = "threshold_fits.csv"
THRESHOLD_FIT_COLUMNS = ("case", "network", "threshold", "rho_lo", "rho_hi", "n_points",
                         "slope", "slope_lo", "slope_hi", "load_fraction_lo",
                         "load_fraction_hi")
#: The stress models each regime is fitted with (fits.csv ``model``), and the columns of
#: :func:`wadsim.analysis.scaling.fit_stress` a stress row keeps.
STRESS_MODELS = (("n free", None), ("n = 2", 2.0), ("n = 3 (van Wyk)", 3.0))
STRESS_FIT_KEYS = ("n_points", "n", "n_lo", "n_hi", "K", "K_err", "chi2_red", "rms_residual")
#: Scene keys only a relaxed reference uses (an unrelaxed run's deck is the same whatever
#: they are): unrelaxed runs that differ in them are one case, and its label leaves them out.
RELAXED_ONLY_KEYS = ("relax_iterations",)
#: What the paper claims, for the summary: l_c slope by regime and the matching n.
PAPER_CLAIMS = {"unrelaxed": "slope −1/2 (n = 2) at all strains",
                "relaxed": "slope −1 (n = 3), then −1/2 (n = 2)"}


@dataclass
class Case:
    """The realizations of one case and their combined table."""

    label: str
    reference: str
    rho0: float
    runs: list[Path]
    table: pd.DataFrame
    provenance: list[dict] = field(default_factory=list)   # one per run, in order
    onset: float | None = None    # the load-bearing onset ρ0 was set from, if it was
    #: Each run's frames from the start frame on, cycles included (``paths``), and its
    #: unload–reload cycles (:func:`wadsim.analysis.cycles.cycles_table`, with ``run``).
    paths: list[pd.DataFrame] = field(default_factory=list)
    cycles: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(
        columns=["run", *CYCLE_COLUMNS]))
    #: The monotonic loading's frames after ρ0, those of them that did not settle in
    #: every realization, and whether ``table`` keeps these (``include_unsettled``).
    frames_after_rho0: int = 0
    unsettled: int = 0
    unsettled_included: bool = False
    #: Each run's sensitivity table (thresholds.csv) over its monotonic loading, with the
    #: frame's stage, ρ and crossing count; empty where a run has none.
    thresholds: list[pd.DataFrame] = field(default_factory=list)
    #: Each run's seed, in the order of ``runs``, and the case's flat scene (the first
    #: run's; the others differ in the seed only).
    seeds: list[int] = field(default_factory=list)
    scene: dict = field(default_factory=dict)
    #: The figures' name for it: the reference state and ρ0, and only as many of the
    #: keys that tell the cases apart as it takes (``label`` names them all).
    legend: str = ""

    def __post_init__(self) -> None:
        self.legend = self.legend or self.label


#: Columns of results.csv the report reads.
_NEEDED_COLUMNS = ("stage", "rho_d2", "S_over_Ef", "S_top_over_Ef", "S_bottom_over_Ef",
                   "settled", "lc_over_d", "lc_geom_over_d", *MECHANISM_COLUMNS)


def _read_run(out: Path) -> tuple[dict, pd.DataFrame, dict]:
    """A run's flat scene, results table and provenance (from its build record, with the
    onset its ρ0 was set from as ``onset_density``, or None)."""
    run_dir = RunDir(out)
    run_dir.check_inputs(archived=True)     # the report needs the tables, not the wad
    run_dir.check_tables()                  # and those of one analysis, whole
    table = run_dir.read_table(RESULTS_CSV)
    missing = set(_NEEDED_COLUMNS) - set(table.columns)
    if missing:
        raise FileFormatError(f"{run_dir.table(RESULTS_CSV)} lacks columns {sorted(missing)}: "
                              f"analyse the run again (`python -m wadsim analyze {out}`)")
    record = run_dir.record()
    onset = (record.onset or {}).get("density")
    scene = run_dir.scene()
    # Keys a scene derives when they are left unset count by the value the run used, so
    # that a run that left one unset and a run that gave the same value are one case.
    flat = {**scene.to_flat(), "bond_damping": scene.resolved_model().bond_damping}
    return flat, table, {**asdict(record.provenance),
                                              "onset_density": onset,
                                              "area_d2": record.side ** 2}


def _read_thresholds(out: Path, loading: pd.DataFrame) -> pd.DataFrame | None:
    """The run's thresholds.csv on the frames of ``loading`` (its monotonic loading's
    results rows), with their stage, ρ and ``load_fraction``, the share of all crossings
    above the threshold; None if the run has none (older or synthetic runs)."""
    run_dir = RunDir(out)
    if not run_dir.table(THRESHOLDS_CSV).is_file():
        return None
    table = run_dir.read_table(THRESHOLDS_CSV)
    geom = loading["n_geom_contacts"] if "n_geom_contacts" in loading else np.nan
    frames = loading[["frame", "stage", "rho_d2"]].assign(n_geom=geom)
    merged = table.merge(frames, on="frame", how="inner")
    with np.errstate(divide="ignore", invalid="ignore"):
        merged["load_fraction"] = merged["n_load_contacts"] / merged["n_geom"]
    return merged.drop(columns="n_geom")


def load_cases(outs: list[str | os.PathLike], *, include_unsettled: bool = False,
               load_bearing_only: bool = False) -> list[Case]:
    """Group run folders into cases (same scene but the seed) and combine each. The
    combined table has ``settled`` (the fraction of realizations whose frame settled).
    It keeps the first frame (ρ0, the zero of ΔS) and the frames that settled in every
    realization: an unsettled frame's punch force still carries drag and inertia (up to
    2.6× the balanced stress near the onset, docs/results.md), so it is not a state of the
    network.
    ``include_unsettled`` keeps them too (drawn hollow). ``Case.unsettled`` counts the
    frames that did not settle, left out or not. ``load_bearing_only`` keeps
    the first frame and the frames from the case's load-bearing density on
    (:func:`load_bearing_from`); below it the first frame keeps its S (the zero of ΔS)
    but not its l_c, which is a pile's."""
    seen: dict[Path, Path] = {}
    for out in map(Path, outs):
        if out.resolve() in seen:
            raise InputError(f"{out} is given twice (as {seen[out.resolve()]}): a folder is "
                             "one realization")
        seen[out.resolve()] = out
    groups: dict[tuple, list[tuple[Path, dict, pd.DataFrame, dict]]] = {}
    for out in seen.values():
        scene, table, provenance = _read_run(out)
        # An unrelaxed run's deck does not depend on the keys only relaxation uses.
        key = tuple(sorted((k, v) for k, v in scene.items() if k != "seed" and not (
            scene["reference"] == "unrelaxed" and k in RELAXED_ONLY_KEYS)))
        groups.setdefault(key, []).append((out, scene, table, provenance))
    for members in groups.values():
        by_seed: dict[int, Path] = {}
        for out, scene, *_ in members:
            if scene["seed"] in by_seed:
                raise InputError(f"{by_seed[scene['seed']]} and {out} are the same scene and "
                                 f"seed {scene['seed']}: the same realization twice")
            by_seed[scene["seed"]] = out
    labels = _case_labels([members[0][1] for members in groups.values()])
    legends = _legend_labels([members[0][1] for members in groups.values()])
    cases = []
    for members, label, legend in zip(groups.values(), labels, legends):
        scene = members[0][1]
        reference, rho0 = scene["reference"], float(scene["reference_density"])
        start = "relaxed" if reference == "relaxed" else "reference"
        tables, paths, cycles = [], [], []
        for out, _, table, provenance in members:
            stages = table["stage"].to_numpy()
            if start not in stages:
                raise FileFormatError(f"{out / RESULTS_CSV} has no '{start}' frame")
            path = table.iloc[int(np.flatnonzero(stages == start)[0]):].reset_index(drop=True)
            paths.append(path)
            if "cycle" in path:      # results written before cycles existed have none
                cycles.append(cycles_table(path, provenance["area_d2"]).assign(run=str(out)))
            # The fits and Figs. 2 and 4 are of the monotonic loading.
            tables.append(path[~path["stage"].isin(CYCLE_STAGES)].reset_index(drop=True))
        sensitivity = [_read_thresholds(m[0], t) for m, t in zip(members, tables)]
        sensitivity = [] if any(x is None for x in sensitivity) else sensitivity
        tables = [t.assign(transmission=transmission(t), settled=t["settled"].astype(float))
                  for t in tables]
        combined = combine_realizations(tables, ["lc_over_d", "lc_geom_over_d", "S_over_Ef",
                                                 "transmission", "settled",
                                                 *MECHANISM_COLUMNS])
        combined = with_protocol_uncertainty(combined, tables)
        keep = np.ones(len(combined), bool)
        after_rho0 = len(combined) - 1
        unsettled = int((combined["settled"].to_numpy()[1:] < 1.0).sum())
        if not include_unsettled:
            keep &= combined["settled"].to_numpy() == 1.0
        if load_bearing_only:
            onset = load_bearing_from(combined)
            if onset is None:
                raise InputError(f"load_bearing_only: {label} has no frames from which on it "
                                 "is load-bearing (or its results have no punch stresses)")
            keep &= combined["rho_d2"].to_numpy() >= onset
            if combined["rho_d2"].iloc[0] < onset:
                lc = [c for c in combined if c.startswith(("lc_", "n_lc_"))]
                combined.loc[0, lc] = np.nan
        keep[0] = True
        combined = combined[keep].reset_index(drop=True)
        onsets = [m[3]["onset_density"] for m in members]
        onset = None if None in onsets else float(np.mean(onsets))
        cycles = pd.concat(cycles, ignore_index=True)[["run", *CYCLE_COLUMNS]] if cycles \
            else pd.DataFrame(columns=["run", *CYCLE_COLUMNS])
        cases.append(Case(label, reference, rho0, [m[0] for m in members], combined,
                          [m[3] for m in members], onset, paths, cycles, after_rho0,
                          unsettled, include_unsettled, sensitivity,
                          [int(m[1]["seed"]) for m in members], scene, legend))
    return sorted(cases, key=lambda c: (c.reference != "unrelaxed", c.rho0))


#: Per-frame protocol uncertainties of results.csv (``protocol_check``) and the value each
#: belongs to.
PROTOCOL_UNCERTAINTIES = {"S_over_Ef": "S_protocol_uncertainty_over_Ef",
                          "lc_over_d": "lc_protocol_uncertainty_over_d"}


def with_protocol_uncertainty(combined: pd.DataFrame,
                              tables: list[pd.DataFrame]) -> pd.DataFrame:
    """Fold the runs' protocol uncertainty into the combined curves' error bars.

    For S and l_c, where the realizations carry a protocol uncertainty u (half the
    difference between two relaxation methods, :func:`wadsim.analysis.results_table`):
    ``<value>_se`` keeps the standard error over realizations, ``<value>_err`` becomes
    √(se² + ū²) with ū the realizations' mean u (a systematic error of the protocol,
    which averaging over seeds does not reduce), and ``<value>_protocol_exceeds_scatter``
    flags the frames where ū exceeds the realizations' standard deviation: there the
    protocol, not the sample, limits what the frame says. Unchanged without a check."""
    out = combined.copy()
    for value, column in PROTOCOL_UNCERTAINTIES.items():
        if not all(column in t for t in tables):
            continue
        u = np.column_stack([t[column].to_numpy(dtype=float) for t in tables])
        if not np.isfinite(u).any():
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)      # all-NaN frames
            mean_u = np.nanmean(u, axis=1)
        se = out[f"{value}_err"].to_numpy(dtype=float)
        sd = se * np.sqrt(out[f"n_{value}"].to_numpy(dtype=float))
        out[f"{value}_se"] = se
        out[column] = mean_u
        out[f"{value}_err"] = np.where(np.isfinite(mean_u),
                                       np.sqrt(np.nan_to_num(se) ** 2 + mean_u ** 2), se)
        out[f"{value}_protocol_exceeds_scatter"] = np.isfinite(mean_u) & \
            ~(mean_u <= np.nan_to_num(sd, nan=0.0))
    return out


def _short(value) -> str:
    """A key's value as a legend shows it: floats to 4 significant digits (a measured
    onset has 15), strings and the rest as TOML would write them."""
    if isinstance(value, float):
        return f"{value:.4g}"
    return repr(value)


def _case_labels(scenes: list[dict]) -> list[str]:
    """A label per case: its reference state and ρ0, then every other scene key in which
    the cases differ (the seed aside, and values that only follow ρ0 as their defaults
    do), so that no two cases share a label."""
    def derived(s: dict, key: str) -> bool:    # follows L_p, b and ρ0 as by default
        values = derived_defaults(s["persistence_length"], s["bead_spacing"],
                                  s["reference_density"])
        return key in values and math.isclose(s[key], values[key], rel_tol=1e-12)

    keys = sorted(k for k in scenes[0] if k not in ("seed", "reference", "reference_density")
                  and len({repr(s.get(k)) for s in scenes}) > 1
                  and not all(derived(s, k) for s in scenes))

    def label(s: dict, short: bool) -> str:
        return ", ".join([f"{s['reference']}, rho0·d² = {float(s['reference_density']):.3g}"]
                         + [f"{k} = {_short(s[k])}" for k in keys if not short
                            or s["reference"] == "relaxed" or k not in RELAXED_ONLY_KEYS])

    short = [label(s, True) for s in scenes]
    return short if len(set(short)) == len(short) else [label(s, False) for s in scenes]


def _legend_labels(scenes: list[dict]) -> list[str]:
    """The shortest unique names: the reference state and ρ0, then the differing keys one
    at a time, those that tell the most cases apart first, until no two names agree."""
    full = _case_labels(scenes)
    parts = [label.split(", ") for label in full]
    head = 2                                    # "<reference>", "rho0·d² = ..."
    names = [", ".join(p[:head]) for p in parts]
    extra = sorted({q for p in parts for q in p[head:]},
                   key=lambda q: -sum(q in p for p in parts))
    for key in extra:
        if len(set(names)) == len(names):
            break
        keyname = key.split(" = ")[0]
        names = [n + "".join(f", {q}" for q in p[head:] if q.split(" = ")[0] == keyname)
                 for n, p in zip(names, parts)]
    return names if len(set(names)) == len(names) else full


def curves(cases: list[Case]) -> pd.DataFrame:
    """The combined curves of all cases, one row per case and frame (``curves.csv``)."""
    return pd.concat([c.table.assign(case=c.label, realizations=len(c.runs))
                      for c in cases], ignore_index=True)


def _err(table: pd.DataFrame, column: str):
    """Errors to weight the fits by: the case's median relative standard error, applied
    to every frame. Per-frame standard errors of three realizations are too noisy to
    weight by (for n = 3, 1/s² has no finite mean: a frame whose three values happen to
    agree would dominate the fit). None with a single realization."""
    value = table[column].to_numpy(dtype=float)
    err = table[f"{column}_err"].to_numpy(dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(err / value)
    rel = rel[np.isfinite(rel) & (rel > 0)]
    if len(rel) == 0:
        return None
    return np.nanmedian(rel) * np.abs(value)


def case_fits(case: Case, groups: dict | None = None) -> pd.DataFrame:
    """fits.csv rows of one case: l_c power law and stress fits over each regime, and
    over the whole range (regime "all"), with the case's ``groups``
    (:func:`wadsim.study.inference.case_groups`; NaN if not given)."""
    t = case.table
    rho = t["rho_d2"].to_numpy()
    lc = t["lc_over_d"].to_numpy()
    rows = []
    ok = np.flatnonzero(np.isfinite(lc) & (lc > 0))
    lc_all_err = _err(t, "lc_over_d")
    slopes = local_slopes(rho[ok], lc[ok], None if lc_all_err is None else lc_all_err[ok],
                          window=SLOPE_WINDOW)

    def fitted(idx):
        return fit_power_law(rho[idx], lc[idx],
                             None if lc_all_err is None else lc_all_err[idx])

    # Each frame goes to the regime of the window centred on it (the ends to the first
    # and last regime), so that regimes do not share frames across a crossover.
    found = detect_regimes(slopes) if len(slopes) else []
    half = SLOPE_WINDOW // 2
    pieces = [ok[(0 if k == 0 else a + half):
                 (len(ok) if k == len(found) - 1 else b + half + 1)]
              for k, (a, b) in enumerate(found)]
    # Neighbouring regimes whose power-law slopes (fitted on all their frames, so better
    # determined than the local slopes) are not significantly different are one: their
    # difference lies within the combined half-widths of the two 95 % intervals (Student
    # t, so a regime of three frames is not split off on an ill-determined error).
    k = 0
    while k < len(pieces) - 1:
        fa, fb = fitted(pieces[k]), fitted(pieces[k + 1])
        half_a = (fa["slope_hi"] - fa["slope_lo"]) / 2
        half_b = (fb["slope_hi"] - fb["slope_lo"]) / 2
        if not abs(fa["slope"] - fb["slope"]) > np.hypot(half_a, half_b):
            pieces[k] = np.union1d(pieces[k], pieces.pop(k + 1))
            k = max(k - 1, 0)
        else:
            k += 1
    # Without any load-bearing frame the l_c fits are NaN; the stress still gets fitted.
    spans = [("all", ok if len(ok) else np.arange(len(rho)))] + \
        [(str(k + 1), idx) for k, idx in enumerate(pieces)]
    s = t["S_over_Ef"].to_numpy()
    delta_s = s - s[0]
    s_err = _err(t, "S_over_Ef")
    for regime, idx in spans:
        base = {"case": case.label, "regime": regime, "rho_lo": float(rho[idx].min()),
                "rho_hi": float(rho[idx].max())}
        fit = fitted(idx)
        rows.append({**base, "quantity": "lc", "model": "power law",
                     **{k: fit[k] for k in ("n_points", "slope", "slope_lo", "slope_hi",
                                            "prefactor")}})
        # The stress fit needs ρ0 itself (ΔS = 0 there) and the regime's frames.
        sel = np.union1d([0], idx)
        for model, n in STRESS_MODELS:
            fs = fit_stress(rho[sel], delta_s[sel], None if s_err is None else s_err[sel],
                            rho0=float(rho[0]), n=n)
            rows.append({**base, "quantity": "S", "model": model,
                         **{k: fs[k] for k in STRESS_FIT_KEYS}})
    return pd.DataFrame([{**row, **(groups or {})} for row in rows]) \
        .reindex(columns=list(FIT_COLUMNS))


def threshold_fits(case: Case) -> pd.DataFrame:
    """threshold_fits.csv rows of one case: l_c as a power law of ρ over the frames the
    case's fits use (regime "all"), once for every threshold of the analysis' sensitivity
    table (network "load") and once for all crossings (network "geometric", threshold
    NaN), weighted as the fits are; with the range of the load-bearing share of the
    crossings over those frames. Empty where the runs have no sensitivity table."""
    t = case.table
    lc = t["lc_over_d"].to_numpy(dtype=float)
    frames = t["frame"].to_numpy()[np.isfinite(lc) & (lc > 0)]
    rows = []

    def row(network, threshold, table, column, fraction=None):
        sel = table[table["frame"].isin(frames)].reset_index(drop=True)
        err = _err(sel, column)
        fit = fit_power_law(sel["rho_d2"], sel[column], err)
        frac = sel[fraction].to_numpy(dtype=float) if fraction else np.array([np.nan])
        rows.append({"case": case.label, "network": network, "threshold": threshold,
                     "rho_lo": float(sel["rho_d2"].min()),
                     "rho_hi": float(sel["rho_d2"].max()),
                     **{k: fit[k] for k in ("n_points", "slope", "slope_lo", "slope_hi")},
                     "load_fraction_lo": float(np.nanmin(frac)) if np.isfinite(frac).any()
                     else np.nan,
                     "load_fraction_hi": float(np.nanmax(frac)) if np.isfinite(frac).any()
                     else np.nan})

    if len(frames) == 0:
        return pd.DataFrame(columns=list(THRESHOLD_FIT_COLUMNS))
    row("geometric", np.nan, t, "lc_geom_over_d")
    if case.thresholds:
        for threshold in sorted(set(case.thresholds[0]["threshold"])):
            per_run = [x[x["threshold"] == threshold].sort_values("frame")
                       .reset_index(drop=True) for x in case.thresholds]
            row("load", float(threshold),
                combine_realizations(per_run, ["lc_over_d", "load_fraction"]),
                "lc_over_d", "load_fraction")
    return pd.DataFrame(rows).reindex(columns=list(THRESHOLD_FIT_COLUMNS))


def experiment_fits(path: str | os.PathLike, ranges: list[tuple[float, float]]) \
        -> tuple[pd.DataFrame, pd.DataFrame]:
    """Read user data (columns ``rho_over_rho0``, ``S``, optional ``S_err``; the paper's
    Fig. 5 normalisation) and fit ΔS = K·((ρ/ρ0)^n − 1) with n free over each range of
    ρ/ρ0 (the whole data if none). Returns (data, fits rows)."""
    path = Path(path)
    try:
        data = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise FileFormatError(f"cannot read experiment file {path}: {exc}") from exc
    missing = {"rho_over_rho0", "S"} - set(data.columns)
    if missing:
        raise FileFormatError(f"experiment file {path} lacks columns {sorted(missing)} "
                              "(needs rho_over_rho0, S and optionally S_err)")
    x = data["rho_over_rho0"].to_numpy(dtype=float)
    s = data["S"].to_numpy(dtype=float)
    err = data["S_err"].to_numpy(dtype=float) if "S_err" in data else None
    rows = []
    for lo, hi in ranges or [(float(np.nanmin(x)), float(np.nanmax(x)))]:
        if not 0 < lo < hi:
            raise InputError(f"experiment range must satisfy 0 < lo < hi, got {lo}, {hi}")
        sel = (x >= lo) & (x <= hi)
        # ρ0 of the fit is the range's first point: ΔS from there.
        x0 = float(x[sel].min()) if sel.any() else lo
        s0 = float(s[sel][np.argmin(x[sel])]) if sel.any() else 0.0
        fs = fit_stress(x[sel], s[sel] - s0, None if err is None else err[sel], rho0=x0)
        rows.append({"case": f"experiment {path.name}", "quantity": "S", "regime": "user",
                     "model": "n free", "rho_lo": lo, "rho_hi": hi,
                     **{k: fs[k] for k in STRESS_FIT_KEYS}})
    return data, pd.DataFrame(rows).reindex(columns=list(FIT_COLUMNS))


def _interval(value, lo, hi) -> str:
    return f"{value:.3g}" + ("" if not np.isfinite(lo) else f" [{lo:.3g}, {hi:.3g}]")


def _inference_lines(rows: pd.DataFrame) -> list[str]:
    """The summary's lines of one case's inference.csv rows (realizations as the unit)."""
    lines = []
    k = int(rows["n_realizations"].max())
    unit = (f"each of the {k} realizations fitted alone, mean [95 % t over realizations]"
            if k > 1 else "one realization: its own fit, no interval between wads")
    lines.append(f"  {unit}:")
    for r in rows.itertuples():
        if r.quantity == "S":
            better = f"; n = 2 fits better than n = 3 in {int(r.n2_fits_better)} of {k}"
            lines.append(f"    stress n {_interval(r.exponent_mean, r.exponent_lo, r.exponent_hi)}"
                         + better)
            continue
        pooled = _interval(r.exponent_pooled, r.exponent_pooled_lo, r.exponent_pooled_hi)
        pooled = f"pooled, errors clustered by realization: {pooled}; " if k > 1 else ""
        lines.append(
            f"    l_c slope, {r.estimator} estimator: "
            f"{_interval(r.exponent_mean, r.exponent_lo, r.exponent_hi)} ({pooled}"
            f"residuals' lag-1 autocorrelation {r.residual_lag1:.2f})")
        if not np.isfinite(r.curvature):
            continue
        bend = (f"curvature {_interval(r.curvature, r.curvature_lo, r.curvature_hi)}, "
                f"p = {r.curvature_p:.2g}")
        if r.breakpoint_supported:
            brk = (f"a breakpoint at rho·d² {r.breakpoint_rho_d2:.3g} (Davies p = "
                   f"{r.davies_p:.2g}, and it beats the bend by BIC): slopes "
                   f"{r.slope_before:.3g} then {r.slope_after:.3g}")
        else:
            brk = (f"no breakpoint supported (Davies p = {r.davies_p:.2g}; BIC broken "
                   f"line - bend {r.bic_broken - r.bic_quadratic:+.1f})")
        detected = int(r.detected_regimes) if np.isfinite(r.detected_regimes) else 0
        agree = (detected > 1) == bool(r.breakpoint_supported)
        lines.append(f"      one power law? {bend}; {brk}; the regime detector found "
                     f"{detected} regime(s): {'agrees' if agree else 'disagrees'}"
                     if r.estimator == "paper" else f"      one power law? {bend}; {brk}")
    g = rows.iloc[0]
    shorter = "" if not np.isfinite(g.fibres_shorter_than_lc0) else \
        (f", fibres {g.fibre_length_mean_over_d:.3g} d on average = "
         f"{g.fibre_length_mean_over_lc0:.3g} l_c(rho0) (median "
         f"{g.fibre_length_median_over_lc0:.3g}; {g.fibres_shorter_than_lc0:.0%} shorter "
         "than l_c(rho0))")
    cut = "" if not np.isfinite(g.max_fibre_length_over_d) else \
        f", max_fibre_length {g.max_fibre_length_over_d:g} d"
    onset = "" if not np.isfinite(g.rho0_over_onset) else \
        f", rho0 = {g.rho0_over_onset:.3g} x onset"
    lines.append(f"  groups: l_c(rho0) {g.lc0_over_d:.3g} d ({g.lc0_network}){shorter}"
                 f"{cut}, L_p {g.persistence_length_over_d:g} d, b {g.bead_spacing_over_d:g} d, "
                 f"drive {g.compaction_drive} to rho0 then {g.compression_drive}{onset}, "
                 f"volume fraction {g.phi_lo:.3g}-{g.phi_hi:.3g}")
    return lines


def _comparison_lines(paired: pd.DataFrame) -> list[str]:
    if paired is None or not len(paired):
        return []
    lines = ["comparisons of the cases (b - a, realizations as the unit; paired by seed "
             "where the cases share wads, Welch where not, the single-case t where one "
             "of two on other wads has one realization):"]
    for r in paired.itertuples():
        what = "l_c slope" if r.quantity == "lc" else "stress n"
        test = r.test if isinstance(r.test, str) else ""      # NaN where read from a CSV
        how = "paired" if r.paired else (test or "Welch")
        p = "" if not np.isfinite(r.p) else f", p = {r.p:.2g}"
        lines.append(f"  {what} ({r.estimator}), [{r.case_b}] - [{r.case_a}]: "
                     f"{_interval(r.difference, r.lo, r.hi)} ({how}, "
                     f"{min(r.n_a, r.n_b)} realizations{p})")
    return lines


def summary(cases: list[Case], fits: pd.DataFrame,
            sensitivity: pd.DataFrame | None = None, inference: pd.DataFrame | None = None,
            paired: pd.DataFrame | None = None) -> str:
    lines = []
    for case in cases:
        one = len(case.runs) == 1
        lines.append(f"{case.label}: " + ("one realization, " if one else
                                          f"{len(case.runs)} realizations, ")
                     + f"{case.frames_after_rho0 - case.unsettled} of "
                     f"{case.frames_after_rho0} frames after rho0 settled"
                     + ("" if one else " in every realization") + "; paper: "
                     f"{PAPER_CLAIMS.get(case.reference, '')}")
        if case.unsettled:
            lines.append(f"  the {case.unsettled} unsettled frame(s) are "
                         + ("included in the fits and drawn hollow" if case.unsettled_included
                            else "left out of the fits and figures (include_unsettled, "
                                 "--include-unsettled, keeps them)"))
        for value, what in (("S_over_Ef", "S"), ("lc_over_d", "l_c")):
            flag = case.table.get(f"{value}_protocol_exceeds_scatter")
            if flag is not None:
                lines.append(f"  protocol check: the {what} of {int(flag.sum())} of "
                             f"{len(case.table)} frames differs between relaxation methods "
                             + ("(one realization: no scatter between wads to compare "
                                "with)" if one else "by more than between realizations"))
        for cycle, group in case.cycles.groupby("cycle"):
            mean = group.mean(numeric_only=True)
            set_runs = int(group["rho_set_d2"].notna().sum())
            unloaded = (group["S_unloaded_over_Ef"] / group["S_max_over_Ef"]).mean()
            setting = (f"set at rho·d² {mean['rho_set_d2']:.4g} ({set_runs} of {len(group)} "
                       "runs)" if set_runs else
                       f"still pressing at the end of unloading ({unloaded:.1%} of S_max)")
            settled = int(group["all_settled"].astype(bool).sum())
            lines.append(
                f"  cycle {cycle} ({settled} of {len(group)} loops with every frame "
                f"settled): dissipated {mean['dissipated_energy_over_Efd3']:.3g} "
                f"E_f·d³ (loss factor {mean['loss_factor']:.3g}), {setting}; closure "
                f"{mean['closure']:+.1%} (S back at rho_max over S before; a loop that does "
                "not close holds a change of stored energy)")
        if case.onset is not None:
            lines.append(f"  rho0·d² {case.rho0:.4g} = {case.rho0 / case.onset:.3g} x the "
                         f"measured load-bearing onset {case.onset:.4g}")
        rho = load_bearing_from(case.table)
        lines.append(f"  load-bearing (bottom punch >= {LOAD_BEARING_TRANSMISSION:g} of "
                     "the top one's force) " + ("at no frame up to the last" if rho is None
                                                else f"from rho·d² {rho:.3g} on"))
        spans = {}
        for regime, group in fits[fits["case"] == case.label].groupby("regime", sort=False):
            lc = group[group["quantity"] == "lc"].iloc[0]
            span = (lc["rho_lo"], lc["rho_hi"], lc["n_points"])
            if regime != "all" and spans.get("all") == span:
                lines.append(f"  regime {regime}: the whole range (the regime detector "
                             "found one regime)")
                continue
            spans[regime] = span
            stress = group[group["quantity"] == "S"].set_index("model")
            free = stress.loc["n free"]
            lines.append(
                f"  regime {regime}: rho·d² {lc['rho_lo']:.3g}-{lc['rho_hi']:.3g}, "
                f"l_c slope {lc['slope']:.3g} [{lc['slope_lo']:.3g}, {lc['slope_hi']:.3g}], "
                f"stress n {free['n']:.3g} [{free['n_lo']:.3g}, {free['n_hi']:.3g}]; "
                + _law_comparison(stress))
        rows = sensitivity[sensitivity["case"] == case.label] if sensitivity is not None \
            else pd.DataFrame()
        load = rows[rows["network"] == "load"] if len(rows) else rows
        if len(load):
            lines.append("  l_c slope (all frames) by load threshold, x the mean crossing "
                         "force (share of the crossings counted): " + ", ".join(
                             f"{r.threshold:g}: {r.slope:.3g} ({r.load_fraction_lo:.0%}-"
                             f"{r.load_fraction_hi:.0%})" for r in load.itertuples()))
        geometric = rows[rows["network"] == "geometric"] if len(rows) else rows
        if len(geometric):
            g = geometric.iloc[0]
            lines.append(f"  all crossings (geometric): l_c slope {g['slope']:.3g} "
                         f"[{g['slope_lo']:.3g}, {g['slope_hi']:.3g}]")
        if inference is not None:
            rows = inference[inference["case"] == case.label]
            if len(rows):
                lines.extend(_inference_lines(rows))
    lines.extend(_comparison_lines(paired))
    return "\n".join(lines)


def _law_comparison(stress: pd.DataFrame) -> str:
    """How well the paper's two stress laws fit, for the summary: χ²_red where the frames
    have errors, else the misfit over max ΔS (one realization), which ranks but does not
    test."""
    fixed = stress.loc[[model for model, n in STRESS_MODELS if n is not None]]
    if fixed["chi2_red"].notna().all():
        a, b = fixed["chi2_red"]
        return f"chi2_red n = 2: {a:.3g}, n = 3: {b:.3g}"
    a, b = fixed["rms_residual"]
    return f"RMS misfit (of max dS, no errors to test by) n = 2: {a:.2%}, n = 3: {b:.2%}"


def report(outs: list[str | os.PathLike], figdir: str | os.PathLike, *,
           experiment: str | os.PathLike | None = None,
           experiment_ranges: list[tuple[float, float]] | None = None,
           include_unsettled: bool = False, load_bearing_only: bool = False) -> pd.DataFrame:
    """Fits, figures and summary of the runs ``outs``; writes ``figdir/fits.csv``,
    ``curves.csv``, ``runs.csv`` (the runs used and their provenance),
    ``threshold_fits.csv`` (:func:`threshold_fits`), ``summary.txt``,
    ``fig2_lc.{png,pdf}``, ``fig4_stress.{png,pdf}``, ``fig4_delta_stress.{png,pdf}``
    (ΔS = S − S(ρ0), what the stress law fits), ``figm_mechanism.{png,pdf}``
    (nonaffinity, orientation and contact formation against ρ), for runs with
    unload–reload cycles ``cycles.csv`` (dissipated energy and set density of every
    cycle) and ``figc_cycles`` (the S(ρ) loops), and, with ``experiment``,
    ``fig5_experiment``; returns the fits table. Fits and Figs. 2 and 4 use the
    monotonic loading only, and only its frames that settled in every realization
    (``include_unsettled`` keeps the others); ``load_bearing_only`` only those from the
    load-bearing density on (see :func:`load_cases`)."""
    from .plotting import (plot_experiment, plot_study_cycles, plot_study_lc,
                           plot_study_mechanism, plot_study_stress)

    if isinstance(outs, (str, os.PathLike)):
        raise InputError(f"report takes a list of run folders, got one path {str(outs)!r}: "
                         f"give [{str(outs)!r}]")
    if not outs:
        raise InputError("report needs at least one run folder")
    if experiment_ranges and experiment is None:
        raise InputError("experiment_ranges (--experiment-range) need an experiment file "
                         "(--experiment) to fit")
    figdir = Path(figdir)
    # Everything that can fail on input first: the runs, the experiment and its ranges.
    cases = load_cases(outs, include_unsettled=include_unsettled,
                       load_bearing_only=load_bearing_only)
    groups = {c.label: case_groups(c) for c in cases}
    fits = pd.concat([case_fits(c, groups[c.label]) for c in cases], ignore_index=True)
    inference, realizations, local = (pd.concat(parts, ignore_index=True) for parts in zip(
        *[case_inference(c, groups[c.label], _detected_regimes(fits, c)) for c in cases]))
    paired = case_comparisons(cases, realizations)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)   # concat of empty frames
        sensitivity = pd.concat([threshold_fits(c) for c in cases], ignore_index=True)
    figures = [("fig2_lc", lambda: plot_study_lc(cases, fits=fits)),
               ("fig4_stress", lambda: plot_study_stress(cases, fits=fits)),
               ("fig4_delta_stress", lambda: plot_study_stress(cases, fits=fits,
                                                               delta=True)),
               ("figm_mechanism", lambda: plot_study_mechanism(cases)[0])]
    cycles = pd.concat([c.cycles.assign(case=c.label) for c in cases if len(c.cycles)],
                       ignore_index=True) if any(len(c.cycles) for c in cases) else None
    if cycles is not None:
        figures.append(("figc_cycles", lambda: plot_study_cycles(cases)))
    if experiment is not None:
        data, rows = experiment_fits(experiment, experiment_ranges or [])
        fits = pd.concat([fits, rows], ignore_index=True)
        figures.append(("fig5_experiment", lambda: plot_experiment(data, cases)))
    tables = {FITS_CSV: fits.to_csv(index=False),
              CURVES_CSV: curves(cases).to_csv(index=False),
              RUNS_CSV: runs_table(cases).to_csv(index=False),
              THRESHOLD_FITS_CSV: sensitivity.to_csv(index=False),
              INFERENCE_CSV: inference.to_csv(index=False),
              REALIZATIONS_CSV: realizations.to_csv(index=False),
              LOCAL_SLOPES_CSV: local.to_csv(index=False),
              PAIRED_CSV: paired.to_csv(index=False),
              SUMMARY_TXT: summary(cases, fits, sensitivity, inference, paired) + "\n"}
    if cycles is not None:
        tables[CYCLES_CSV] = cycles[["case", "run", *CYCLE_COLUMNS]].to_csv(index=False)
    write_output_set(figdir, tables, figures)
    return fits


def write_output_set(folder: Path, tables: dict[str, str], figures) -> None:
    """Draw ``figures`` ((name, callable returning an Axes) pairs, saved as PNG and PDF)
    and write ``tables`` (name -> text) in a staging folder inside ``folder``, then move
    them in together, so that a failure leaves the previous set whole rather than half
    replaced. The previous set's files that this one lacks (a report without cycles after
    one with them) are removed, so that none passes for this set's; a file the previous
    manifest does not list, unchanged, is never replaced or removed
    (:func:`check_replaceable`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    names = [f"{name}.{ext}" for name, _ in figures for ext in ("png", "pdf")] + list(tables)
    previous = check_replaceable(folder, names)
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".wadsim-report-", dir=folder) as staging:
        staging = Path(staging)
        for name, plot in figures:
            ax = plot()
            for ext in ("png", "pdf"):
                ax.figure.savefig(staging / f"{name}.{ext}", dpi=150, bbox_inches="tight")
            plt.close(ax.figure)
        for name, text in tables.items():
            (staging / name).write_text(text)
        # The old set's manifest first, the new one last: a report killed while moving
        # its files in leaves no manifest beside a mixed set.
        manifest = folder / REPORT_MANIFEST
        manifest.unlink(missing_ok=True)
        digests = {p.name: file_digest(p) for p in sorted(staging.iterdir())}
        for path in sorted(staging.iterdir()):
            os.replace(path, folder / path.name)
        for name in sorted(set(previous) - set(digests)):
            (folder / name).unlink()
        atomic_write_text(manifest, json.dumps(digests, indent=1, sort_keys=True))


def check_replaceable(folder: Path, names: list[str]) -> list[str]:
    """The files of the set already in ``folder`` that its manifest
    (:data:`REPORT_MANIFEST`) lists, unchanged; InputError if one of ``names`` is in
    ``folder`` and not among them: a set replaces its own earlier files, never a user's
    file that shares a name with one of them."""
    folder = Path(folder)
    manifest = folder / REPORT_MANIFEST
    listed = {}
    if manifest.exists():
        try:
            listed = json.loads(manifest.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            listed = None
        if not isinstance(listed, dict):
            raise InputError(f"output folder {folder} holds a {REPORT_MANIFEST} that is not "
                             "a wadsim manifest: choose another output folder, or move the "
                             "file away")
    # Plain names only: a manifest's entries are removed below, never a path outside.
    unchanged = sorted(name for name, digest in listed.items()
                       if Path(name).name == name and (folder / name).is_file()
                       and file_digest(folder / name) == digest)
    for name in names:
        if (folder / name).exists() and name not in unchanged:
            raise InputError(f"output folder {folder} already holds {name}, which no "
                             f"{REPORT_MANIFEST} there lists as written by wadsim (a file of "
                             "yours, one changed since, or the rest of an interrupted "
                             "write): choose another output folder, or move the file away")
    return unchanged


def _detected_regimes(fits: pd.DataFrame, case: Case) -> int:
    """How many regimes the report's own detector split the case's l_c into."""
    rows = fits[(fits["case"] == case.label) & (fits["quantity"] == "lc")]
    return int((rows["regime"] != "all").sum())


def runs_table(cases: list[Case]) -> pd.DataFrame:
    """``runs.csv``: every run folder a report used, its case and the provenance of its
    build (wadsim and LAMMPS versions, commit, command line, date)."""
    return pd.DataFrame([{"case": c.label, "run": str(run), **prov}
                         for c in cases for run, prov in zip(c.runs, c.provenance)])
