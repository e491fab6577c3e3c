"""Scaling laws of compressed wads (paper, sections 3.1-3.2): pure functions on tables.

- :func:`combine_realizations`: mean ± standard error over realizations, frame by frame.
- :func:`local_slopes`: d log y / d log ρ along a curve, with its standard error.
- :func:`detect_regimes`: ranges of ρ over which the local slope is constant within its
  error.
- :func:`fit_power_law`: y = C·ρ^m over a range (weighted least squares in log–log), m with
  a confidence interval.
- :func:`fit_stress`: ΔS = K·(ρ^n − ρ0^n) with n free (scipy ``curve_fit``) or fixed
  (n = 3 is van Wyk's law, n = 2 the paper's ρ·l_c² = const regime), with intervals.

The paper's claims in these terms: unrelaxed networks have slope −1/2 of log l_c vs log ρ;
relaxed ones −1 first, then −1/2; the stress exponent is n = 3 where the slope is −1 and
n = 2 where it is −1/2. ΔS is the stress added since ρ0, S − S(ρ0); for a relaxed
reference S(ρ0) ≈ 0 and ΔS = S.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import optimize, stats

from ..errors import InputError

#: Confidence level of every interval reported here.
CONFIDENCE = 0.95
#: Local slopes are fitted over this many consecutive frames (the report's regimes and
#: its realization-level local slopes alike).
SLOPE_WINDOW = 3


def combine_realizations(tables: list[pd.DataFrame], columns: list[str]) -> pd.DataFrame:
    """Frame-by-frame mean and standard error (std/√n, ddof = 1) of ``columns`` over
    realizations of one case (results tables of runs that differ only by seed).

    The realizations must have the same frames at the same densities. NaN values (a frame
    without load-bearing contacts) are left out of that frame's mean; ``n_<column>`` counts
    the realizations that had a value. Columns: ``frame, stage, rho_d2`` and, for each
    column c, ``c`` (mean), ``c_err`` (standard error; NaN for one realization), ``n_c``.
    """
    if not tables:
        raise InputError("combine_realizations needs at least one results table")
    first = tables[0]
    for k, t in enumerate(tables[1:], start=1):
        if len(t) != len(first) or not np.allclose(t["rho_d2"], first["rho_d2"], rtol=1e-9):
            raise InputError(f"realization {k} does not have the frames (densities) of "
                             "realization 0: combine runs of the same scene and protocol")
    out = first[["frame", "stage", "rho_d2"]].reset_index(drop=True).copy()
    for c in columns:
        values = np.column_stack([t[c].to_numpy(dtype=float) for t in tables])
        n = np.sum(np.isfinite(values), axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(n > 0, np.nansum(values, axis=1) / np.maximum(n, 1), np.nan)
            sq = np.nansum((values - mean[:, None]) ** 2, axis=1)
            std = np.where(n > 1, np.sqrt(sq / np.maximum(n - 1, 1)), np.nan)
        out[c] = mean
        out[f"{c}_err"] = std / np.sqrt(np.maximum(n, 1))
        out[f"n_{c}"] = n
    return out


def _log_errors(y: np.ndarray, y_err: np.ndarray | None) -> np.ndarray | None:
    if y_err is None:
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.asarray(y_err, dtype=float) / np.asarray(y, dtype=float)
    if not np.all(np.isfinite(sigma) & (sigma > 0)):
        return None
    return sigma


def _line_fit(x: np.ndarray, y: np.ndarray, sigma: np.ndarray | None):
    """Weighted least squares y = a + m·x: (m, standard error of m, a)."""
    n = len(x)
    if n < 2:
        return np.nan, np.nan, np.nan
    w = np.ones(n) if sigma is None else 1.0 / sigma**2
    xm = np.sum(w * x) / np.sum(w)
    ym = np.sum(w * y) / np.sum(w)
    sxx = np.sum(w * (x - xm) ** 2)
    m = np.sum(w * (x - xm) * (y - ym)) / sxx
    a = ym - m * xm
    if sigma is not None:
        # Known errors: the slope's error follows from them (absolute sigma) unless the
        # scatter says they are too small, in which case it is scaled up by it.
        chi2 = np.sum(w * (y - a - m * x) ** 2) / max(n - 2, 1)
        err = np.sqrt(max(chi2, 1.0) / sxx) if n > 2 else np.sqrt(1.0 / sxx)
    else:
        err = np.sqrt(np.sum((y - a - m * x) ** 2) / (n - 2) / sxx) if n > 2 else np.nan
    return float(m), float(err), float(a)


def local_slopes(rho, y, y_err=None, window: int = 3) -> pd.DataFrame:
    """Local slope d log y / d log ρ: a line fitted in log–log over each run of
    ``window`` consecutive points (weighted by ``y_err`` if given). Non-finite or
    non-positive points are skipped. Columns: ``rho_d2`` (geometric mean of the window),
    ``slope``, ``slope_err``."""
    rho, y = np.asarray(rho, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(rho) & np.isfinite(y) & (rho > 0) & (y > 0)
    err = None if y_err is None else np.asarray(y_err, dtype=float)[ok]
    rho, y = rho[ok], y[ok]
    if window < 2:
        raise InputError(f"window must be >= 2 points, got {window}")
    sigma = _log_errors(y, err)
    rows = []
    for i in range(len(rho) - window + 1):
        sl = slice(i, i + window)
        m, e, _ = _line_fit(np.log(rho[sl]), np.log(y[sl]),
                            None if sigma is None else sigma[sl])
        rows.append({"rho_d2": float(np.exp(np.mean(np.log(rho[sl])))), "slope": m,
                     "slope_err": e})
    return pd.DataFrame(rows, columns=["rho_d2", "slope", "slope_err"])


def fit_power_law(rho, y, y_err=None) -> dict:
    """y = C·ρ^m by least squares in log–log (weighted by ``y_err``). Returns ``slope``,
    its ``slope_err`` and the :data:`CONFIDENCE` interval ``slope_lo``, ``slope_hi``
    (Student t with n − 2 degrees of freedom), ``prefactor`` C and ``n_points``."""
    rho, y = np.asarray(rho, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(rho) & np.isfinite(y) & (rho > 0) & (y > 0)
    err = None if y_err is None else np.asarray(y_err, dtype=float)[ok]
    rho, y = rho[ok], y[ok]
    m, e, a = _line_fit(np.log(rho), np.log(y), _log_errors(y, err))
    t = stats.t.ppf(0.5 + CONFIDENCE / 2, max(len(rho) - 2, 1))
    return {"slope": m, "slope_err": e, "slope_lo": m - t * e, "slope_hi": m + t * e,
            "prefactor": float(np.exp(a)) if np.isfinite(a) else np.nan,
            "n_points": int(len(rho))}


def detect_regimes(slopes: pd.DataFrame, *, z: float = 2.0, min_points: int = 2) \
        -> list[tuple[int, int]]:
    """Split a local-slope curve (:func:`local_slopes`) into regimes of constant slope.

    Walking along ρ, a point joins the current regime while its slope agrees with the
    regime's weighted mean within ``z`` combined standard errors; otherwise a new regime
    starts. Regimes shorter than ``min_points`` local slopes are merged into the previous
    one. Returns (first, last) row indices of ``slopes``, inclusive.
    """
    s = slopes["slope"].to_numpy(dtype=float)
    e = slopes["slope_err"].to_numpy(dtype=float)
    e = np.where(np.isfinite(e) & (e > 0), e, np.nanmax(np.r_[e[np.isfinite(e)], 1e-3]))
    regimes: list[list[int]] = []
    for i in range(len(s)):
        if not np.isfinite(s[i]):
            continue
        if regimes:
            idx = regimes[-1]
            w = 1 / e[idx] ** 2
            mean = np.sum(w * s[idx]) / np.sum(w)
            mean_err = 1 / np.sqrt(np.sum(w))
            if abs(s[i] - mean) <= z * np.hypot(e[i], mean_err):
                idx.append(i)
                continue
        regimes.append([i])
    merged: list[list[int]] = []
    for idx in regimes:
        if merged and len(idx) < min_points:
            merged[-1].extend(idx)
        else:
            merged.append(idx)
    if len(merged) > 1 and len(merged[0]) < min_points:
        merged[1] = merged[0] + merged[1]
        merged.pop(0)

    def mean(idx):
        w = 1 / e[idx] ** 2
        return np.sum(w * s[idx]) / np.sum(w), 1 / np.sqrt(np.sum(w))

    # A gradual crossover splits into short pieces; neighbours that agree are one regime.
    k = 0
    while k < len(merged) - 1:
        (ma, ea), (mb, eb) = mean(merged[k]), mean(merged[k + 1])
        if abs(ma - mb) <= z * np.hypot(ea, eb):
            merged[k] = merged[k] + merged.pop(k + 1)
            k = max(k - 1, 0)
        else:
            k += 1
    return [(idx[0], idx[-1]) for idx in merged]


def fit_stress(rho, delta_s, s_err=None, *, rho0: float, n: float | None = None) -> dict:
    """Fit ΔS = K·(ρ^n − ρ0^n). ``n`` None: n and K free (``scipy.optimize.curve_fit``,
    started from n = 2.5); otherwise n fixed and K fitted. Weighted by ``s_err`` if given
    (absolute errors). Returns ``n``, ``n_err``, ``n_lo``, ``n_hi`` (:data:`CONFIDENCE`
    interval; 0 width for a fixed n), ``K``, ``K_err``, ``chi2_red`` (NaN without
    ``s_err``), ``rms_residual`` (the unweighted RMS misfit over max |ΔS|), ``n_points``.
    ρ in d⁻², S in E_f: K is in E_f·d^{2n}."""
    rho, ds = np.asarray(rho, dtype=float), np.asarray(delta_s, dtype=float)
    ok = np.isfinite(rho) & np.isfinite(ds) & (rho > rho0)
    sigma = None if s_err is None else np.asarray(s_err, dtype=float)[ok]
    if sigma is not None and not np.all(np.isfinite(sigma) & (sigma > 0)):
        sigma = None
    rho, ds = rho[ok], ds[ok]
    nan = {"n": np.nan, "n_err": np.nan, "n_lo": np.nan, "n_hi": np.nan, "K": np.nan,
           "K_err": np.nan, "chi2_red": np.nan, "rms_residual": np.nan,
           "n_points": int(len(rho))}
    free = n is None
    if len(rho) < (3 if free else 2):
        return nan
    # Scale ρ by ρ0 so that K·ρ0^n carries the magnitude and the fit is well conditioned.
    x = rho / rho0
    scale = float(np.max(np.abs(ds))) or 1.0

    def model(x, k, m):
        return k * (x**m - 1.0)

    if free:
        def f(x, k, m):
            return model(x, k, m)
        guess = [ds[-1] / scale / max(x[-1] ** 2.5 - 1, 1e-12), 2.5]
        try:
            popt, pcov = optimize.curve_fit(f, x, ds / scale, p0=guess,
                                            sigma=None if sigma is None else sigma / scale,
                                            absolute_sigma=sigma is not None, maxfev=20000)
        except (RuntimeError, ValueError):
            return nan
        k, m = popt
        if sigma is not None:
            # Errors estimated from a few realizations can be too small: widen the
            # interval by the scatter when it exceeds them (as _line_fit does).
            resid = ds / scale - model(x, k, m)
            chi2 = np.sum((resid * scale / sigma) ** 2) / max(len(x) - 2, 1)
            pcov = pcov * max(chi2, 1.0)
        k_err, m_err = np.sqrt(np.diag(pcov))
    else:
        m = float(n)
        basis = model(x, 1.0, m)
        w = np.ones(len(x)) if sigma is None else (scale / sigma) ** 2
        k = np.sum(w * basis * ds / scale) / np.sum(w * basis**2)
        resid = ds / scale - k * basis
        dof = max(len(x) - 1, 1)
        var = (np.sum(w * resid**2) / dof if sigma is None else 1.0) / np.sum(w * basis**2)
        k_err, m_err = np.sqrt(var), 0.0
    resid = ds / scale - model(x, k, m)
    w = np.ones(len(x)) if sigma is None else (scale / sigma) ** 2
    dof = max(len(x) - (2 if free else 1), 1)
    t = stats.t.ppf(0.5 + CONFIDENCE / 2, dof)
    to_rho = rho0 ** (-m)          # K·(ρ^n − ρ0^n) = (K ρ0^n)·((ρ/ρ0)^n − 1)
    return {"n": float(m), "n_err": float(m_err), "n_lo": float(m - t * m_err),
            "n_hi": float(m + t * m_err), "K": float(k * scale * to_rho),
            "K_err": float(k_err * scale * to_rho),
            # Without errors (one realization) the residuals have no scale to be a χ² in.
            "chi2_red": (np.nan if sigma is None else float(np.sum(w * resid**2) / dof)),
            # What still compares models there: the misfit in units of the largest ΔS.
            "rms_residual": float(np.sqrt(np.mean(resid**2))), "n_points": int(len(x))}
