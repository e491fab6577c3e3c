"""Inference with the realization as the unit: pure functions on long tables of points.

The frames of one run are successive states of one wad: their residuals about a fitted law
are correlated (lag-1 autocorrelation up to +0.73 in the committed L_p = 25 d runs), so a
fit that pools the frames of a few wads as independent points understates its error. Here
each realization is fitted on its own and the realizations are the sample:

- :func:`realization_fits`: the log–log slope of each realization, with the lag-1
  autocorrelation of its residuals.
- :func:`t_interval`: mean and Student-t interval over realizations
  (``scipy.stats.ttest_1samp``).
- :func:`paired_difference`: two cases compared over the realizations (wads) they share
  (``scipy.stats.ttest_rel``).
- :func:`single_realization_difference`: one realization of a case against the mean of
  another case's realizations on other wads (the single-case t of Crawford and Howell).
- :func:`clustered_fit`: the pooled fit beside it, with errors clustered by realization,
  and a curvature term as a lack-of-fit test of one power law (``statsmodels`` OLS,
  cluster-robust covariance, t with G − 1 degrees of freedom).
- :func:`breakpoint_test`: one breakpoint against one line (Davies' test, from
  ``piecewise-regression``), and the broken line's BIC against the quadratic's: a smooth
  bend also fails Davies' null of one line, so a breakpoint is supported only where the
  test rejects one line *and* the broken line beats the bend.
- :func:`realization_local_slopes`: local slopes with between-realization intervals.

A table of points has columns ``realization``, ``rho_d2`` and ``value`` (l_c/d or ΔS/E_f),
one row per realization and frame.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from scipy import stats

from ..errors import InputError
from .scaling import CONFIDENCE, local_slopes

#: Davies' test rejects one line below this p-value (with :data:`CONFIDENCE`).
ALPHA = 1.0 - CONFIDENCE
POINT_COLUMNS = ("realization", "rho_d2", "value")
#: Bootstrap restarts of the breakpoint search (piecewise-regression's default is 100;
#: on the committed studies' curves 20 and 100 find the same breakpoint, at a fifth of
#: the time).
BOOTSTRAP_RESTARTS = 20
#: A breakpoint needs this many frames (distinct densities) on either side of it.
MIN_FRAMES_PER_SIDE = 3


def _check(points: pd.DataFrame) -> pd.DataFrame:
    missing = set(POINT_COLUMNS) - set(points.columns)
    if missing:
        raise InputError(f"points lack columns {sorted(missing)} (need {POINT_COLUMNS})")
    p = points[list(POINT_COLUMNS)].astype({"rho_d2": float, "value": float})
    ok = np.isfinite(p["rho_d2"]) & np.isfinite(p["value"]) & (p["rho_d2"] > 0) & \
        (p["value"] > 0)
    return p[ok].sort_values(["realization", "rho_d2"], kind="stable")


def lag1_autocorrelation(residuals) -> float:
    """Lag-1 autocorrelation of a sequence (NaN below 3 values): how far successive
    frames' residuals are from independent (0 for white noise)."""
    r = np.asarray(residuals, dtype=float)
    if len(r) < 3 or not np.any(r - r.mean()):
        return float("nan")
    r = r - r.mean()
    return float(np.sum(r[1:] * r[:-1]) / np.sum(r * r))


def _identical(values: np.ndarray) -> bool:
    """Whether the values are one value to rounding: then there is no spread to test
    against, and scipy would warn of catastrophic cancellation."""
    return bool(np.ptp(values) <= 1e-12 * max(abs(float(np.mean(values))), 1.0))


def t_interval(values, confidence: float = CONFIDENCE) -> dict:
    """Mean over realizations with its Student-t interval (n − 1 degrees of freedom):
    ``mean``, ``lo``, ``hi``, ``sd``, ``n``; the interval is NaN for one value."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = len(v)
    if n == 0:
        return {"mean": np.nan, "lo": np.nan, "hi": np.nan, "sd": np.nan, "n": 0}
    if n == 1:
        return {"mean": float(v[0]), "lo": np.nan, "hi": np.nan, "sd": np.nan, "n": 1}
    # Identical values (to rounding): a zero-width interval, not a NaN or a warning.
    if _identical(v):
        return {"mean": float(v[0]), "lo": float(v[0]), "hi": float(v[0]), "sd": 0.0,
                "n": n}
    ci = stats.ttest_1samp(v, 0.0).confidence_interval(confidence)
    return {"mean": float(v.mean()), "lo": float(ci.low), "hi": float(ci.high),
            "sd": float(v.std(ddof=1)), "n": n}


def realization_fits(points: pd.DataFrame) -> pd.DataFrame:
    """value = C·ρ^m fitted in log–log on each realization alone (ordinary least squares,
    ``scipy.stats.linregress``). Columns: ``realization``, ``slope``, ``prefactor``,
    ``n_points``, ``residual_lag1`` (:func:`lag1_autocorrelation`); NaN below 2 points."""
    rows = []
    for key, group in _check(points).groupby("realization", sort=True):
        x, y = np.log(group["rho_d2"].to_numpy()), np.log(group["value"].to_numpy())
        if len(x) < 2 or np.ptp(x) == 0:
            rows.append({"realization": key, "slope": np.nan, "prefactor": np.nan,
                         "n_points": len(x), "residual_lag1": np.nan})
            continue
        fit = stats.linregress(x, y)
        rows.append({"realization": key, "slope": float(fit.slope),
                     "prefactor": float(np.exp(fit.intercept)), "n_points": len(x),
                     "residual_lag1": lag1_autocorrelation(y - fit.intercept - fit.slope * x)})
    return pd.DataFrame(rows, columns=["realization", "slope", "prefactor", "n_points",
                                       "residual_lag1"])


def paired_difference(a: pd.Series, b: pd.Series, confidence: float = CONFIDENCE) -> dict:
    """Case b minus case a over the realizations both have (the indexes, e.g. seeds: the
    same wad in both cases), as a paired t interval (``scipy.stats.ttest_rel``):
    ``n_pairs``, ``difference``, ``lo``, ``hi``, ``p`` (two-sided, against no difference).
    Pairing removes what the wads share, which an unpaired comparison counts twice."""
    both = pd.concat([a.rename("a"), b.rename("b")], axis=1, join="inner").dropna()
    n = len(both)
    nan = {"n_pairs": n, "difference": np.nan, "lo": np.nan, "hi": np.nan, "p": np.nan}
    if n == 0:
        return nan
    diff = both["b"] - both["a"]
    # Identical differences (to rounding, as where one estimator is another's multiple).
    if n == 1 or _identical(diff.to_numpy()):
        return {**nan, "difference": float(diff.mean())}
    test = stats.ttest_rel(both["b"], both["a"])
    ci = test.confidence_interval(confidence)
    return {"n_pairs": n, "difference": float(diff.mean()), "lo": float(ci.low),
            "hi": float(ci.high), "p": float(test.pvalue)}


def single_realization_difference(sample, value: float,
                                  confidence: float = CONFIDENCE) -> dict:
    """One realization's ``value`` minus the mean of ``sample`` (another case's
    realizations, on other wads), with the single-case t interval of Crawford and Howell
    (1998, Clin. Neuropsychol. 12, 482): taking the single realization to scatter as the
    sample's do, the difference has variance s²·(1 + 1/n), with n − 1 degrees of freedom.
    Welch cannot be used with one realization (it has no variance of its own), and this
    assumption is what replaces it; a condition that changes the scatter breaks it.
    ``n``, ``difference``, ``lo``, ``hi``, ``p`` (two-sided); the interval is NaN for a
    sample of fewer than two values or without spread."""
    x = np.asarray(sample, dtype=float)
    x = x[np.isfinite(x)]
    n = len(x)
    difference = float(value - x.mean()) if n and np.isfinite(value) else np.nan
    out = {"n": n, "difference": difference, "lo": np.nan, "hi": np.nan, "p": np.nan}
    if n < 2 or not np.isfinite(difference) or _identical(x):
        return out
    se = float(x.std(ddof=1)) * np.sqrt(1.0 + 1.0 / n)
    t = stats.t(df=n - 1)
    half = float(t.ppf(0.5 + confidence / 2.0)) * se
    return {**out, "lo": difference - half, "hi": difference + half,
            "p": float(2.0 * t.sf(abs(difference) / se))}


def clustered_fit(points: pd.DataFrame, confidence: float = CONFIDENCE) -> dict:
    """The pooled log–log fit of all realizations' points, with errors clustered by
    realization, and the same with a curvature term: log y = a + m·u (+ c·u²), u the
    log of ρ over its geometric mean (``statsmodels`` OLS, cluster-robust covariance with
    its small-sample correction, Student t with G − 1 degrees of freedom, G realizations).

    Returns ``slope``, ``slope_lo``, ``slope_hi`` (the line), ``curvature`` (c, the change
    of the local slope per e-fold of ρ is 2c), ``curvature_lo``, ``curvature_hi``,
    ``curvature_p`` (c = 0, i.e. one power law, tested), ``n_points``, ``n_clusters``.
    With one realization the errors are the ordinary ones (nothing to cluster by)."""
    import statsmodels.api as sm

    p = _check(points)
    nan = {"slope": np.nan, "slope_lo": np.nan, "slope_hi": np.nan, "curvature": np.nan,
           "curvature_lo": np.nan, "curvature_hi": np.nan, "curvature_p": np.nan,
           "n_points": len(p), "n_clusters": int(p["realization"].nunique())}
    if len(p) < 4 or np.ptp(np.log(p["rho_d2"])) == 0:
        return nan
    x = np.log(p["rho_d2"].to_numpy())
    u = x - x.mean()
    y = np.log(p["value"].to_numpy())
    groups = pd.factorize(p["realization"])[0]
    clusters = int(groups.max()) + 1

    def fit(design):
        model = sm.OLS(y, design)
        if clusters < 2:
            return model.fit()
        return model.fit(cov_type="cluster", cov_kwds={"groups": groups}, use_t=True)

    alpha = 1.0 - confidence
    with warnings.catch_warnings():
        # Few clusters: statsmodels says so; the G - 1 degrees of freedom account for it.
        warnings.simplefilter("ignore")
        line = fit(np.column_stack([np.ones_like(u), u]))
        bend = fit(np.column_stack([np.ones_like(u), u, u * u]))
    lo, hi = np.asarray(line.conf_int(alpha))[1]
    clo, chi = np.asarray(bend.conf_int(alpha))[2]
    return {**nan, "slope": float(line.params[1]), "slope_lo": float(lo),
            "slope_hi": float(hi), "curvature": float(bend.params[2]),
            "curvature_lo": float(clo), "curvature_hi": float(chi),
            "curvature_p": float(np.asarray(bend.pvalues)[2])}


def _bic(rss: float, n: int, k: int) -> float:
    """Gaussian BIC up to a constant shared by models fitted to the same n points."""
    return float(n * np.log(max(rss, 1e-300) / n) + k * np.log(n))


def breakpoint_test(points: pd.DataFrame, alpha: float = ALPHA) -> dict:
    """Is there a breakpoint in log value vs log ρ? Davies' test of one line against a
    broken line (``piecewise_regression.Fit``, one breakpoint), on the pooled points.

    Davies' null is one straight line, which a smooth bend also violates; so the broken
    line's BIC is compared with the quadratic's (same points): ``supported`` is True only
    where Davies rejects one line (p < ``alpha``) and the broken line has the lower BIC.
    A side with fewer than :data:`MIN_FRAMES_PER_SIDE` frames supports no breakpoint.
    Returns ``davies_p``, ``supported``, ``breakpoint_rho_d2``, ``slope_before``,
    ``slope_after`` (NaN where the fit did not converge), ``bic_line``, ``bic_quadratic``,
    ``bic_broken``, ``n_points``. The test treats the points as independent; with the
    realizations' frames correlated its p-value is optimistic, hence the BIC condition."""
    import piecewise_regression

    p = _check(points)
    x, y = np.log(p["rho_d2"].to_numpy()), np.log(p["value"].to_numpy())
    n = len(x)
    out = {"davies_p": np.nan, "supported": False, "breakpoint_rho_d2": np.nan,
           "slope_before": np.nan, "slope_after": np.nan, "bic_line": np.nan,
           "bic_quadratic": np.nan, "bic_broken": np.nan, "n_points": n}
    # Four parameters need more points than that, and distinct densities to break at.
    if n < 6 or len(np.unique(x)) < 4:
        return out
    out["bic_line"] = _bic(np.sum((y - np.polyval(np.polyfit(x, y, 1), x)) ** 2), n, 2)
    out["bic_quadratic"] = _bic(np.sum((y - np.polyval(np.polyfit(x, y, 2), x)) ** 2), n, 3)
    # Its bootstrap restarts draw from numpy's global generator: seeded here (and the
    # caller's state put back) so that a report is the same every time it is drawn.
    state = np.random.get_state()
    try:
        np.random.seed(0)
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            fit = piecewise_regression.Fit(x, y, n_breakpoints=1, verbose=False,
                                           n_boot=BOOTSTRAP_RESTARTS)
            result = fit.get_results()
    finally:
        np.random.set_state(state)
    out["davies_p"] = float(result["davies"])
    if result["converged"] and result["estimates"]:
        est = result["estimates"]
        out["breakpoint_rho_d2"] = float(np.exp(est["breakpoint1"]["estimate"]))
        out["slope_before"] = float(est["alpha1"]["estimate"])
        out["slope_after"] = float(est["alpha2"]["estimate"])
        out["bic_broken"] = _bic(float(result["rss"]), n, 4)
        # A side of fewer than MIN_FRAMES_PER_SIDE densities is a line through its
        # points, not a regime whose slope the data test.
        side = np.log(out["breakpoint_rho_d2"])
        frames = np.unique(x)
        enough = min(np.sum(frames < side), np.sum(frames > side)) >= MIN_FRAMES_PER_SIDE
        out["supported"] = bool(out["davies_p"] < alpha and enough
                                and out["bic_broken"] < out["bic_quadratic"])
    return out


def realization_local_slopes(points: pd.DataFrame, window: int) -> pd.DataFrame:
    """Local slopes d log value / d log ρ over ``window`` consecutive frames of each
    realization (:func:`wadsim.analysis.scaling.local_slopes`), then their mean and
    t interval over realizations, window by window. Realizations must share their frames'
    densities (one case). Columns: ``rho_d2`` (the window's geometric mean), ``slope``,
    ``slope_lo``, ``slope_hi``, ``slope_sd``, ``n_realizations``."""
    per = []
    for _, group in _check(points).groupby("realization", sort=True):
        per.append(local_slopes(group["rho_d2"], group["value"], window=window))
    columns = ["rho_d2", "slope", "slope_lo", "slope_hi", "slope_sd", "n_realizations"]
    if not per:
        return pd.DataFrame(columns=columns)
    rows = []
    for k in range(max(len(t) for t in per)):
        at = [t.iloc[k] for t in per if len(t) > k]
        rho = np.array([r["rho_d2"] for r in at])
        if not np.allclose(rho, rho[0], rtol=1e-6):
            raise InputError("realizations do not share their frames' densities: local "
                             "slopes are compared window by window within one case")
        ci = t_interval([r["slope"] for r in at])
        rows.append({"rho_d2": float(rho[0]), "slope": ci["mean"], "slope_lo": ci["lo"],
                     "slope_hi": ci["hi"], "slope_sd": ci["sd"], "n_realizations": ci["n"]})
    return pd.DataFrame(rows, columns=columns)
