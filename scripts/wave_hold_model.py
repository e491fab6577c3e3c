"""How long the holds of the fair protocol last against the wad's slowest wave, and how that
period grows with the scale: the wave-period hold model of a cluster plan, measured on runs.

    python scripts/wave_hold_model.py RUN_OR_ARCHIVE... [-o docs/bench/wave_hold_model.csv]

For each run (a run folder or a ``wadsim archive``; wave-gated holds, ``stall_wave_periods``
> 0) one row: its persistence length, bead spacing, timestep and rho0/onset; the period of
the slowest compression wave at rho0, T0 = 2h·√(ρμ/M) (docs/relaxation.md (v)), with the
tangent modulus M from the neighbouring frame (``wave_period_over_tau`` of results.csv) and
as the deck estimates it while it holds (M = 2·S_top, :data:`wadsim.protocol.parameters.
WAVE_MODULUS_OVER_STRESS`); the reference's hold and the later holds in periods; and the
whole run's hold time over T0, which is what a plan multiplies T0 by.

The model it fits: T0 = T0(L_p ref) · (L_p / L_p ref)^alpha, alpha from a least-squares line
through log T0 against log L_p over the runs' per-L_p means, for each estimate of T0 (give
each wad once: runs that share a reference share its T0); printed with the prediction for
each L_p of ``--predict``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from benchtools import report

from wadsim import layout
from wadsim.protocol.frames import wave_periods
from wadsim.protocol.parameters import WAVE_MODULUS_OVER_STRESS
from wadsim.rundir import RunDir


def run_row(folder: Path) -> dict:
    """The wave-period quantities of one run (see the module's docstring)."""
    run = RunDir(folder)
    record, scene = run.record(), run.scene()
    # An archive keeps the frames table, a run folder the raw frames it is derived from.
    frames = run.read_table(layout.FRAMES_TABLE.name) if run.table(
        layout.FRAMES_TABLE.name).is_file() else run.frames()
    results = run.read_table(layout.RESULTS.name) if run.table(
        layout.RESULTS.name).is_file() else None
    if scene.protocol.stall_wave_periods <= 0:
        sys.exit(f"{folder}: its holds are not gated at the wave period "
                 "(stall_wave_periods = 0); the model is of gated holds")
    dt = record.coefficients.timestep
    ref = frames[frames["stage"] == "reference"].iloc[0]
    t0_deck = float(wave_periods(ref["rho_d2"], ref["h_over_d"],
                                 WAVE_MODULUS_OVER_STRESS * ref["S_top_over_Ef"],
                                 record.coefficients.mass_per_length))
    t0_neighbour = float(results["wave_period_over_tau"].iloc[0]) \
        if results is not None and len(results) > 1 else float("nan")
    later = frames[frames["frame"] > ref["frame"]]
    holds_tau = frames["hold_steps"].to_numpy(dtype=float) * dt
    onset = (record.onset or {}).get("density")
    return {
        "run": str(folder), "persistence_length_over_d": scene.generation.persistence_length,
        "bead_spacing_over_d": scene.generation.bead_spacing, "n_beads": record.n_beads,
        "timestep_over_tau": dt,
        "rho0_over_onset": record.reference_density / onset if onset else float("nan"),
        "frames": len(frames), "settled": int(frames["settled"].sum()),
        "T0_deck_over_tau": t0_deck, "T0_neighbour_over_tau": t0_neighbour,
        "reference_hold_over_T0": float(ref["hold_steps"]) * dt / t0_deck,
        "later_hold_over_T0_mean": float(later["hold_steps"].mean() * dt / t0_deck)
        if len(later) else float("nan"),
        "holds_over_T0": float(np.nansum(holds_tau) / t0_deck),
        "steps": int(frames["step"].max()),
    }


def fit_scale(rows: pd.DataFrame, column: str) -> tuple[float, float, float]:
    """(alpha, T0 at the smallest L_p, that L_p) of T0 ∝ L_p^alpha through the per-L_p
    means of ``column`` (one of the two estimates of T0)."""
    means = rows.groupby("persistence_length_over_d")[column].mean().dropna()
    if means.empty:     # the neighbour estimate of runs recorded at their reference only
        return float("nan"), float("nan"), float("nan")
    if len(means) < 2:
        return float("nan"), float(means.iloc[0]), float(means.index[0])
    alpha, _ = np.polyfit(np.log(means.index.to_numpy(float)), np.log(means.to_numpy()), 1)
    return float(alpha), float(means.iloc[0]), float(means.index[0])


def main() -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--predict", type=float, nargs="*", default=[50.0],
                        help="persistence lengths [d] to predict T0 at")
    parser.add_argument("-o", "--output", type=Path,
                        default=Path("bench_results/wave_hold_model.csv"))
    args = parser.parse_args()
    bad = [p for p in args.predict if not p > 0]
    if bad:
        sys.exit(f"--predict must be persistence lengths > 0 d, got {bad[0]}")
    rows = pd.DataFrame([run_row(folder) for folder in args.runs])
    report(rows, args.output)
    for column in ("T0_neighbour_over_tau", "T0_deck_over_tau"):
        alpha, t_ref, lp_ref = fit_scale(rows, column)
        print(f"{column}: T0 = {t_ref:.4g} tau x (L_p / {lp_ref:g} d)^{alpha:.3f}; " +
              ", ".join(f"L_p = {lp:g} d: {t_ref * (lp / lp_ref) ** alpha:.4g} tau"
                        for lp in args.predict))
    return 0


if __name__ == "__main__":
    sys.exit(main())
