"""How many steps a quasi-static hold needs, per relaxation method, against the optimum.

A hold removes the kinetic energy a load step leaves; the best any linear damping can do
is to damp the slowest mode critically, which makes the residual decay as e^(−ω_min·t),
so reaching a tolerance tol takes at least N* = ln(1/tol)/(ω_min·dt) steps. This
benchmark measures N (steps until the residual stays below tol) for each method of
:data:`METHODS` and reports N/N*. Scenes:

``segment``
    One crimped fibre of projected length ℓ = 10, 20, 50, 100, 200 d (b = d, sine crimp
    of amplitude 0.5 d and wavelength 10 d), pinned at its ends and loaded at midspan by
    a step force that deflects it by ~1 % of ℓ. ω_min from beam theory: the first mode of
    a pinned span, ω1 = (π/ℓ)²·√(EI/(ρ_f·A)). Residual: the root-mean-square net force on
    the free beads over the load.
``wad``
    The smoke preset, seeds 1..5 (``--seeds``), every hold run to its cap (tolerances set
    unreachably small), thermo every 100 steps. Per frame from ρ0 on: the punch mismatch
    |S_top − S_bottom|/S_top and the force residual (rms net bead force over the mean
    contact force; :func:`wadsim.protocol.compression.residual_lines`). ω_min: the fastest
    decay rate of the residual any method reaches on that frame (fitted on the log
    residual), so N/N* compares each method with the best one measured. Also the final
    S of each method and their spread: where the methods end at different S, the frame
    has no unique equilibrium within the hold.
``woodpile``
    The small woodpile of ``bench_accuracy.py`` (deterministic crossings), as ``wad``, and
    two references: the same with holds 5x as long, and with one fibre moved by 1e-12 d
    (the noise floor of a path that amplifies rounding).
``preset``
    The smoke preset as shipped (its relaxation, holds and protocol check), seeds 1..5:
    per seed, the frames from ρ0 on that settled, the load-bearing onset of the run's own
    transmission curve, whether every frame at twice the preset's onset (measured by
    onset scans, docs/onset.md) or above settled, the protocol uncertainty of S, and the
    wall time
    against ``wadsim build``'s estimate (``OUT/preset_smoke.csv``).
``study_a``
    The README's study A (box 30 d, b = d/2, L_p 10 d, 1,620 d of fibre, unrelaxed,
    seed 1 or ``--study-seeds``, ρ0·d² = 0.06 to 0.24 in 12 frames), once per protocol of
    :data:`STUDY_A_PROTOCOLS`, side by side in one invocation: the frames that settled,
    the hold steps, the steps per settled frame and the wall time, each also as a ratio
    to ``before`` (``OUT/study_a_side_by_side.csv`` per frame,
    ``OUT/study_a_summary.csv``).

Writes ``OUT/relaxation_<scene>.csv`` (one row per scene case, method and tolerance) and
``OUT/holds_wad.csv`` (one row per frame and method: final S, mismatch, residual, decay
rate), prints them, and draws ``OUT/relaxation_wad.png`` (mismatch and residual during
every hold). Runs are kept under ``OUT/runs``; a finished one is not run again.

    python scripts/bench_relaxation.py -o bench/relaxation                 # all scenes
    python scripts/bench_relaxation.py -o bench/relaxation --scene segment --jobs 2
    python scripts/bench_relaxation.py -o bench/relaxation --scene wad --seeds 1 2
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
from benchtools import report
from wadsim.scene import toml_value

from wadsim.fileio import atomic_write_text

#: The relaxation methods: scene settings of each. ``viscous-box`` damps critically the
#: slowest bending mode of a span across the box (the default of ``viscous``);
#: ``viscous-3000`` is the damping time that held frame 3 of a smoke wad below 0.5 %
#: fastest in an earlier probe (the relaxation issue).
METHODS = {
    "cundall": {"relaxation": "cundall", "damping": 0.5},
    "viscous-box": {"relaxation": "viscous"},
    "viscous-3000": {"relaxation": "viscous", "viscous_time": 3000.0},
}
#: Woodpile only: the references a method's S is judged against. ``long-hold`` is Cundall
#: with every hold LONG_HOLD times as long; ``shifted`` is Cundall with the first fibre
#: moved by 1e-12 d, whose difference from ``cundall`` is the noise floor of the path (a
#: frictionless pile amplifies rounding-size perturbations).
REFERENCES = {"long-hold": {"relaxation": "cundall", "damping": 0.5},
              "shifted": {"relaxation": "cundall", "damping": 0.5}}
LONG_HOLD = 5.0
#: Study A, its scene as ``--set`` settings (the smoke preset's model otherwise).
STUDY_A = {"persistence_length": 10.0, "box_side": 30.0, "total_length": 1620.0,
           "bead_spacing": 0.5, "reference_density": 0.06, "compaction_ratio": 4.0,
           "n_frames": 12, "n_compaction_frames": 2, "punch_speed": 0.01,
           "relax_steps": 60000, "compaction_relax_steps": 10000, "seed": 1,
           "protocol_check": False}
#: The protocols compared on study A. ``before`` is the protocol the relaxation issue was
#: measured with (every unsettled hold to its cap, no residual test); the others are
#: today's hold rules (residual test, stall) at the smoke preset's timestep 0.1·b and at
#: the larger timesteps the accuracy benchmark puts within its noise floor
#: (docs/benchmarks.md), with caps of 60,000 steps or of the time ``before`` held, and
#: squeezed affinely (no punch boundary layer to creep out of; docs/onset.md).
STUDY_A_PROTOCOLS = {
    "before": {"timestep_fraction": 0.1, "residual_tolerance": 1000.0,
               "stall_fraction": 1.0},
    "dt0.4": {"timestep_fraction": 0.4},
    "dt0.4-equal-time": {"timestep_fraction": 0.4, "relax_steps": 15000,
                         "compaction_relax_steps": 2500},
    "dt0.3": {"timestep_fraction": 0.3},
    "dt0.4-affine": {"timestep_fraction": 0.4, "compaction_drive": "affine",
                     "compression_drive": "affine"},
    "dt0.3-affine": {"timestep_fraction": 0.3, "compaction_drive": "affine",
                     "compression_drive": "affine"},
    "dt0.2": {"timestep_fraction": 0.2},
    "dt0.1": {"timestep_fraction": 0.1},
}
SHIFT = 1e-12
TOLERANCES = (1e-2, 1e-3)
SEGMENT_LENGTHS = (10.0, 20.0, 50.0, 100.0, 200.0)
#: Segment runs last this many N*(1e-3): a method slower than that is reported as "> cap".
SEGMENT_CAP = 4.0
#: Settings that make every hold last its cap, and record often enough to time it.
MEASURE = {"force_tolerance": 1e-9, "residual_tolerance": 1e-9, "stall_fraction": 1.0,
           "thermo_every": 100, "protocol_check": False}
#: A decay rate is fitted on the log residual over the part of a hold where it is above
#: this many times its final value (after that the residual sits on its noise floor).
FIT_ABOVE_FINAL = 3.0


# -- segment scene -------------------------------------------------------------------------


def _segment_run(out: Path, length: float, method: str) -> dict:
    """One crimped segment under a midspan step load; returns its thermo as columns."""
    from wadsim.fibres.geometry import sine_crimp
    from wadsim.fibres.wad import Wad
    from wadsim.lammps import deck as deckmod
    from wadsim.lammps.datafile import write_data
    from wadsim.lammps.runner import run_deck
    from wadsim.model.beamtheory import critical_damping_time, pinned_bending_frequency
    from wadsim.model.calibration import calibrate
    from wadsim.protocol.compression import NET_FORCE_FIX
    from wadsim.protocol.parameters import ProtocolParameters

    coeffs = calibrate(1.0)
    chain = sine_crimp(int(2 * length), 1.0, 0.5, 10.0)
    chain = chain[: int(np.searchsorted(chain[:, 0], length)) | 1]
    n, mid = len(chain), len(chain) // 2
    span = float(chain[-1, 0] - chain[0, 0])
    omega1 = pinned_bending_frequency(span, coeffs.bending_rigidity, coeffs.mass_per_length)
    load = 0.01 * span * 48 * coeffs.bending_rigidity / span**3
    n_star = math.log(1 / min(TOLERANCES)) / (omega1 * coeffs.timestep)
    steps = int(SEGMENT_CAP * n_star)
    settings = METHODS[method]
    if settings["relaxation"] == "cundall":
        damping = [f"fix damp all damping/cundall {settings['damping']} {settings['damping']}"]
    else:
        tau = critical_damping_time(span, coeffs.bending_rigidity, coeffs.mass_per_length) \
            if "viscous_time" not in settings else settings["viscous_time"]
        spin_time = ProtocolParameters().rotation_damping_time     # the default
        damping = [f"fix drag all viscous {coeffs.bead_mass / tau:.17g}",
                   f"fix spin all viscous/sphere {0.1 * coeffs.bead_mass / spin_time:.17g}"]
    wdir = out / f"segment_{length:g}_{method}"
    wdir.mkdir(parents=True, exist_ok=True)
    lo, hi = chain.min(axis=0) - 10.0, chain.max(axis=0) + 10.0
    wad = Wad.from_fibres([chain], box=hi - lo, bead_spacing=1.0)
    write_data(wdir / "wad.data", wad, coeffs, box_lo=lo, box_hi=hi)
    deck = deckmod.Deck(f"relaxation benchmark: segment {length:g} d, {method}")
    deck.add("model", deckmod.model_lines(coeffs, "wad.data"))
    deck.add("scene", [
        f"group ends id 1 {n}", "group free subtract all ends",
        "fix pin ends setforce 0 0 0", f"group load id {mid + 1}",
        f"fix load load addforce 0 {-load:.17g} 0",
        f"fix {NET_FORCE_FIX} free store/force",
        f"variable fsq atom f_{NET_FORCE_FIX}[1]^2+f_{NET_FORCE_FIX}[2]^2"
        f"+f_{NET_FORCE_FIX}[3]^2",
        "compute fsq free reduce sum v_fsq",
        f"variable residual equal sqrt(c_fsq/{n - 2})/{load:.17g}",
        *damping,
        f"variable mid_dy equal y[{mid + 1}]-{chain[mid, 1]:.17g}",
    ])
    deck.add("integrate", deckmod.integrator_lines(coeffs))
    every = max(10, steps // 2000)
    deck.add("output", deckmod.thermo_lines(every, {"residual": "v_residual",
                                                    "mid_dy": "v_mid_dy"}))
    deck.add("guards", deckmod.guard_lines(every))
    deck.run(steps).add("end", deckmod.end_lines())
    start = time.perf_counter()
    thermo = run_deck(deck, wdir, quiet=True).thermo
    return {"length_over_d": length, "method": method, "omega_min": omega1,
            "dt": coeffs.timestep, "n_beads": n, "wall_s": time.perf_counter() - start,
            "step": thermo["step"].tolist(), "residual": thermo["residual"].tolist()}


def steps_below(step: np.ndarray, series: np.ndarray, tol: float) -> float:
    """Steps from the first sample until ``series`` stays at or below ``tol`` to the end
    (NaN if its last value is above: not reached within the hold)."""
    above = np.flatnonzero(~(series <= tol))
    if not len(above):
        return 0.0
    if above[-1] == len(series) - 1:
        return math.nan
    return float(step[above[-1] + 1] - step[0])


def decay_rate(t: np.ndarray, series: np.ndarray) -> float:
    """Rate λ of series ~ e^(−λt), fitted on the log of its upper envelope over the
    part above FIT_ABOVE_FINAL × its final value (NaN if too short to fit)."""
    s = np.maximum.accumulate(np.asarray(series, dtype=float)[::-1])[::-1]
    keep = (s > FIT_ABOVE_FINAL * s[-1]) & (s > 0)
    if keep.sum() < 5:
        return math.nan
    slope = np.polyfit(t[keep] - t[0], np.log(s[keep]), 1)[0]
    return float(-slope)


def _segment_thermo(out: Path, r: dict) -> pd.DataFrame:
    from wadsim.lammps.thermo import read_thermo

    folder = out / "runs" / f"segment_{r['length_over_d']:g}_{r['method']}"
    return read_thermo(folder / "thermo.dat")


def segment_rows(out: Path, runs: list[dict]) -> pd.DataFrame:
    """Per segment, method and tolerance: N for two residuals, both 1 at the load step.
    ``force``: the norm of the unbalanced force on the free beads over the load.
    ``deflection``: |δ − δ∞|/|δ∞| at midspan, δ∞ from the critically damped run of the
    same segment (``viscous-box``: by its end the slowest mode has decayed by e^-28)."""
    thermo = {(r["length_over_d"], r["method"]): _segment_thermo(out, r) for r in runs}
    rows = []
    for r in runs:
        t = thermo[(r["length_over_d"], r["method"])]
        final = thermo.get((r["length_over_d"], "viscous-box"), t)["mid_dy"].iloc[-1]
        step = t["step"].to_numpy(dtype=float)
        series = {"force": t["residual"].to_numpy() * math.sqrt(r["n_beads"] - 2),
                  "deflection": np.abs(t["mid_dy"].to_numpy() - final) / abs(final)}
        for name, values in series.items():
            rate = decay_rate(step * r["dt"], values)
            for tol in TOLERANCES:
                n_star = math.log(1 / tol) / (r["omega_min"] * r["dt"])
                n = steps_below(step, values, tol)
                rows.append({"scene": "segment", "case": f"l={r['length_over_d']:g}d",
                             "method": r["method"], "criterion": name, "tolerance": tol,
                             "N_steps": n, "N_star_steps": n_star,
                             "N_over_N_star": n / n_star,
                             "decay_rate_over_omega_min": rate / r["omega_min"],
                             "wall_s": r["wall_s"]})
    return pd.DataFrame(rows)


# -- wad and woodpile scenes ---------------------------------------------------------------


#: The smoke wad as this benchmark measured it (docs/relaxation.md, 2026-12-16): the
#: preset's wad and holds from ρ0·d² = 0.1, below its load-bearing onset, to 3ρ0 after two
#: compaction frames, as the preset was until it moved ρ0 to 1.5x its measured onset.
SMOKE_WAD = ["reference_density=0.1", "compaction_ratio=3.0", "n_compaction_frames=2"]


def _wad_run(out: Path, scene_name: str, seed: int, method: str) -> Path:
    """Run one wad (or woodpile) with every hold to its cap; returns its folder."""
    from wadsim.builder import build
    from wadsim.rundir import RunDir
    from wadsim.scene import Scene

    folder = out / f"{scene_name}_seed{seed}_{method}"
    if (folder / "done.json").is_file():
        return folder
    settings = {**MEASURE, **{**METHODS, **REFERENCES}[method], "seed": seed}
    if scene_name == "woodpile":
        from bench_accuracy import woodpile_scene, woodpile_wad
        base = woodpile_scene("small")
        if method == "long-hold":
            settings["relax_time"] = LONG_HOLD * base.protocol.relax_time
    else:
        base = Scene.preset("smoke").with_settings(SMOKE_WAD)
    scene = base.with_settings([f"{k}={toml_value(v)}" for k, v in settings.items()])
    if scene_name == "woodpile" and not RunDir(folder).is_built():
        build(scene, folder, wad=woodpile_wad("small", scene.generation.bead_spacing,
                                              SHIFT if method == "shifted" else 0.0))
    _run_recorded(folder, scene)
    return folder


def _run_recorded(folder: Path, scene, **run_options) -> None:
    """Run ``scene`` in ``folder`` (no analysis) and write ``done.json``: its wall time and
    whether LAMMPS finished. A blow-up is a result (the protocol is unstable there), not an
    error of the benchmark."""
    from wadsim import run
    from wadsim.errors import LammpsRunError

    start = time.perf_counter()
    try:
        run(folder, scene, quiet=True, analyse=False, **run_options)
        status = "ok"
    except LammpsRunError as exc:
        status = f"failed: {str(exc).split(' (log:')[0]}"
    atomic_write_text(folder / "done.json", json.dumps(
        {"wall_s": time.perf_counter() - start, "status": status}))


def _study_a_folder(out: Path, protocol: str, seed: int) -> Path:
    # Seed 1 keeps the name of the first measurement's folders.
    return out / (f"study_a_{protocol}" if seed == 1 else f"study_a_{protocol}_seed{seed}")


def _study_a_run(out: Path, protocol: str, seed: int = 1) -> Path:
    """Study A with one protocol of :data:`STUDY_A_PROTOCOLS`; returns its folder."""
    import warnings

    from wadsim.errors import PhysicsWarning
    from wadsim.scene import Scene

    folder = _study_a_folder(out, protocol, seed)
    if (folder / "done.json").is_file():
        return folder
    settings = {**STUDY_A, **STUDY_A_PROTOCOLS[protocol], "seed": seed}
    scene = Scene.preset("smoke").with_settings(
        [f"{k}={toml_value(v)}" for k, v in settings.items()])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicsWarning)
        _run_recorded(folder, scene, ranks=1)
    return folder


def study_a_tables(runs: dict) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per frame from ρ0 on, per protocol and seed (``runs`` maps (protocol, seed) to a
    folder): S, mismatch, residual, how the hold ended; and per protocol and seed the
    totals, with the ratios to ``before`` of the same seed."""
    from wadsim.rundir import RunDir

    frames, rows = [], []
    for (name, seed), folder in runs.items():
        done = json.loads((folder / "done.json").read_text())
        if done["status"] != "ok":
            rows.append({"protocol": name, "seed": seed, "status": done["status"]})
            continue
        whole = pd.read_csv(folder / "frames.csv")
        table = whole[whole["stage"] != "compaction"]
        frames.append(table.assign(protocol=name, seed=seed)[
            ["protocol", "seed", "frame", "rho_d2", "S_top_over_Ef", "S_bottom_over_Ef",
             "force_mismatch", "force_residual", "settled", "hold_end", "hold_steps"]])
        settled = int(table["settled"].sum())
        steps = float(table["hold_steps"].sum())
        record = RunDir(folder).record()
        dt = record.timestep
        rows.append({"protocol": name, "seed": seed, "status": "ok", "timestep": dt,
                     "frames": len(table), "settled": settled,
                     "hold_steps": steps, "hold_time_over_tau": steps * dt,
                     "steps_per_settled_frame": steps / settled if settled else math.nan,
                     "total_steps": int(whole["step"].max()),
                     "wall_s": done["wall_s"],
                     "wall_s_per_settled_frame":
                         done["wall_s"] / settled if settled else math.nan,
                     "estimate_over_measured": record.estimated_wall_s / done["wall_s"],
                     "S_last_over_Ef": float(table["S_top_over_Ef"].iloc[-1])})
    summary_rows = pd.DataFrame(rows)
    base = summary_rows[(summary_rows["protocol"] == "before")
                        & (summary_rows["status"] == "ok")].set_index("seed")
    for col in ("steps_per_settled_frame", "wall_s_per_settled_frame", "S_last_over_Ef"):
        summary_rows[f"{col}_over_before"] = summary_rows[col] / \
            summary_rows["seed"].map(base[col]) if col in base else math.nan
    return pd.concat(frames, ignore_index=True), summary_rows


def run_status(folder: Path) -> str:
    return json.loads((folder / "done.json").read_text()).get("status", "ok")


def hold_series(folder: Path) -> list[dict]:
    """Each hold from ρ0 on: its frame, final S, and the mismatch and residual series."""
    from wadsim.lammps.thermo import read_thermo
    from wadsim.rundir import RunDir

    rd = RunDir(folder)
    frames = rd.frames()
    thermo = read_thermo(folder / "thermo.dat")
    dt = rd.record().coefficients.timestep
    holds = []
    for _, f in frames[frames["stage"].isin(["reference", "compression"])].iterrows():
        end, start = int(f["step"]), int(f["step"] - f["hold_steps"])
        part = thermo[(thermo["step"] >= start) & (thermo["step"] <= end)]
        top = part["S_top_over_Ef"].to_numpy()
        with np.errstate(divide="ignore", invalid="ignore"):
            mismatch = np.abs(top - part["S_bottom_over_Ef"].to_numpy()) / np.abs(top)
        holds.append({"frame": int(f["frame"]), "rho_d2": float(f["rho_d2"]),
                      "S_top_over_Ef": float(f["S_top_over_Ef"]),
                      "force_mismatch": float(f["force_mismatch"]),
                      "force_residual": float(f["force_residual"]),
                      "step": part["step"].to_numpy() - start, "dt": dt,
                      "mismatch": mismatch, "residual": part["force_residual"].to_numpy()})
    return holds


def wad_tables(out: Path, scene_name: str, seeds, runs: dict) -> tuple[pd.DataFrame,
                                                                      pd.DataFrame]:
    hold_rows, rows = [], []
    for seed in seeds:
        per_method = {m: hold_series(runs[(seed, m)]) for m in METHODS
                      if run_status(runs[(seed, m)]) == "ok"}
        for m in set(METHODS) - set(per_method):
            hold_rows.append({"scene": scene_name, "seed": seed, "method": m,
                              "status": run_status(runs[(seed, m)])})
        n_frames = len(next(iter(per_method.values())))
        for k in range(n_frames):
            rates = {m: decay_rate(h[k]["step"] * h[k]["dt"], h[k]["residual"])
                     for m, h in per_method.items()}
            best = np.nanmax(list(rates.values())) if any(
                np.isfinite(list(rates.values()))) else math.nan
            finals = np.array([h[k]["S_top_over_Ef"] for h in per_method.values()])
            spread = float(np.ptp(finals) / np.mean(finals)) if np.all(finals > 0) else math.nan
            for m, h in per_method.items():
                hk = h[k]
                hold_rows.append({"scene": scene_name, "seed": seed, "frame": hk["frame"],
                                  "rho_d2": hk["rho_d2"], "method": m,
                                  "S_top_over_Ef": hk["S_top_over_Ef"],
                                  "force_mismatch": hk["force_mismatch"],
                                  "force_residual": hk["force_residual"],
                                  "decay_rate_per_tau": rates[m],
                                  "S_spread_between_methods": spread, "status": "ok"})
                for tol in TOLERANCES:
                    n_star = math.log(1 / tol) / (best * hk["dt"]) if best > 0 else math.nan
                    for name, series in (("mismatch", hk["mismatch"]),
                                         ("residual", hk["residual"])):
                        n = steps_below(hk["step"], series, tol)
                        rows.append({"scene": scene_name, "case": f"seed{seed} frame{hk['frame']}",
                                     "method": m, "criterion": name, "tolerance": tol,
                                     "N_steps": n, "N_star_steps": n_star,
                                     "N_over_N_star": n / n_star,
                                     "hold_steps": float(hk["step"][-1])})
    holds = pd.DataFrame(hold_rows)
    if scene_name == "woodpile":
        holds = _against_references(holds, runs)
    return pd.DataFrame(rows), holds


def _against_references(holds: pd.DataFrame, runs: dict) -> pd.DataFrame:
    """Each method's final S against the long hold's, and the noise floor (shifted
    against cundall), frame by frame."""
    ref = {m: {h["frame"]: h["S_top_over_Ef"] for h in hold_series(runs[(1, m)])}
           for m in REFERENCES}
    cundall = holds[holds["method"] == "cundall"].set_index("frame")["S_top_over_Ef"]
    long_s = holds["frame"].map(ref["long-hold"])
    holds["S_long_hold_over_Ef"] = long_s
    holds["S_vs_long_hold"] = (holds["S_top_over_Ef"] - long_s).abs() / long_s
    shifted = holds["frame"].map(ref["shifted"])
    holds["noise_floor"] = (shifted - holds["frame"].map(cundall)).abs() / long_s
    return holds


def _preset_run(out: Path, seed: int) -> dict:
    """The smoke preset as shipped, one seed: what its frames say, and its cost."""
    import warnings

    from wadsim import run
    from wadsim.errors import PhysicsWarning
    from wadsim.protocol.frames import load_bearing_from, transmission
    from wadsim.rundir import RunDir
    from wadsim.scene import Scene

    folder = out / f"preset_smoke_seed{seed}"
    done = folder / "done.json"
    if not done.is_file():
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PhysicsWarning)
            run(folder, Scene.preset("smoke").with_settings([f"seed={seed}"]), quiet=True,
                analyse=False)
        atomic_write_text(done, json.dumps({"wall_s": time.perf_counter() - start}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicsWarning)
        from wadsim import analyze
        table = analyze(folder, warn=False)
    record = RunDir(folder).record()
    loaded = table[table["stage"] != "compaction"]
    # The onset of the run's own transmission curve (every denser frame load-bearing),
    # and the preset's, measured by onset scans, that ρ0 is 1.5x.
    own = load_bearing_from(table.assign(transmission=transmission(table)))
    onset = math.nan if own is None else own
    preset_onset = (record.onset or {}).get("density", math.nan)
    far = loaded[loaded["rho_d2"] >= 2 * preset_onset]
    rel_u = (loaded["S_protocol_uncertainty_over_Ef"] / loaded["S_over_Ef"]).to_numpy()
    return {"seed": seed, "frames_from_rho0": len(loaded),
            "settled": int(loaded["settled"].sum()),
            "stalled": int((loaded["hold_end"] == "stalled").sum()),
            "onset_rho_d2": onset, "preset_onset_rho_d2": preset_onset,
            "reference_transmission": float(transmission(
                loaded[loaded["stage"] == "reference"])[0]),
            "frames_at_2x_onset": len(far),
            "all_settled_at_2x_onset": bool(len(far) and far["settled"].all()),
            "median_S_protocol_uncertainty_rel": float(np.nanmedian(rel_u))
            if np.isfinite(rel_u).any() else math.nan,
            "max_S_protocol_uncertainty_rel": float(np.nanmax(rel_u))
            if np.isfinite(rel_u).any() else math.nan,
            "wall_s": json.loads(done.read_text())["wall_s"],
            "estimate_s": record.estimated_wall_s,
            "estimate_over_measured": record.estimated_wall_s
            / json.loads(done.read_text())["wall_s"]}


def summary(rows: pd.DataFrame) -> pd.DataFrame:
    """Per scene, method, criterion and tolerance: holds that reached it and the median
    N/N* over those (the others count as not reached)."""
    keys = [k for k in ("scene", "method", "criterion", "tolerance") if k in rows]
    return rows.groupby(keys, sort=False).agg(
        holds=("N_steps", "size"), reached=("N_steps", lambda s: int(s.notna().sum())),
        median_N_steps=("N_steps", "median"),
        median_N_over_N_star=("N_over_N_star", "median")).reset_index()


def plot_holds(out: Path, scene_name: str, seed: int, runs: dict) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    per_method = {m: hold_series(runs[(seed, m)]) for m in METHODS
                  if run_status(runs[(seed, m)]) == "ok"}
    n = len(next(iter(per_method.values())))
    fig, axes = plt.subplots(2, n, figsize=(2.6 * n, 5), sharey="row", squeeze=False)
    for m, holds in per_method.items():
        for k, h in enumerate(holds):
            t = h["step"] * h["dt"]
            axes[0, k].semilogy(t, h["mismatch"], label=m)
            axes[1, k].semilogy(t, h["residual"], label=m)
            axes[0, k].set_title(rf"$\rho d^2$ = {h['rho_d2']:.3g}", fontsize=9)
            axes[1, k].set_xlabel(r"$t/\tau$ in hold")
    axes[0, 0].set_ylabel(r"$|S_{top}-S_{bottom}|/S_{top}$")
    axes[1, 0].set_ylabel("force residual")
    for ax in axes.flat:
        for tol in TOLERANCES:
            ax.axhline(tol, color="0.7", lw=0.6)
    axes[0, -1].legend(fontsize=7)
    fig.suptitle(f"{scene_name}, seed {seed}: every hold to its cap")
    fig.tight_layout()
    path = out / f"relaxation_{scene_name}_seed{seed}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_creep(out: Path, folder: Path) -> Path:
    """The creep during every hold from ρ0 on of a run (the preset's): the drift of the
    wad's centre of mass and the punch mismatch, for its own hold and for the protocol
    check's second hold from the same state."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wadsim.lammps.thermo import read_thermo
    from wadsim.rundir import RunDir

    rd = RunDir(folder)
    dt = rd.record().coefficients.timestep
    runs = [("cundall (the run)", rd.frames(), read_thermo(folder / "thermo.dat"))]
    check = rd.check_frames()
    if check is not None:
        runs.append(("viscous (protocol check)", check,
                     read_thermo(folder / "thermo_check.dat")))
    loaded = runs[0][1][runs[0][1]["stage"] != "compaction"]
    fig, axes = plt.subplots(2, len(loaded), figsize=(2.6 * len(loaded), 5),
                             sharey="row", squeeze=False)
    for label, frames, thermo in runs:
        for k, (_, f) in enumerate(frames[frames["stage"] != "compaction"].iterrows()):
            start = int(f["step"] - f["hold_steps"])
            part = thermo[(thermo["step"] >= start) & (thermo["step"] <= f["step"])]
            t = (part["step"] - start).to_numpy() * dt
            z = part["zcm_over_d"].to_numpy()
            top = part["S_top_over_Ef"].to_numpy()
            with np.errstate(divide="ignore", invalid="ignore"):
                mismatch = np.abs(top - part["S_bottom_over_Ef"].to_numpy()) / top
            axes[0, k].plot(t, z - z[0], label=label)
            axes[1, k].semilogy(t, mismatch, label=label)
            axes[0, k].set_title(rf"$\rho d^2$ = {f['rho_d2']:.3g}", fontsize=9)
            axes[1, k].set_xlabel(r"$t/\tau$ in hold")
    axes[0, 0].set_ylabel(r"centre of mass drift $\Delta z_{cm}/d$")
    axes[1, 0].set_ylabel(r"$|S_{top}-S_{bottom}|/S_{top}$")
    axes[0, -1].legend(fontsize=7)
    fig.suptitle(f"{folder.name}: creep during the holds (a hold ends when it settles "
                 "or stalls)")
    fig.tight_layout()
    path = out / f"creep_{folder.name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", "--out", type=Path, required=True)
    parser.add_argument("--scene", choices=("segment", "wad", "woodpile", "preset",
                                            "study_a"),
                        nargs="+", default=["segment", "wad", "woodpile", "preset"])
    parser.add_argument("--protocols", nargs="+", choices=list(STUDY_A_PROTOCOLS),
                        default=list(STUDY_A_PROTOCOLS), help="study_a only")
    parser.add_argument("--study-seeds", type=int, nargs="+", default=[1],
                        help="study_a only: its realizations")
    parser.add_argument("--tables-only", action="store_true",
                        help="study_a only: tabulate the runs that are done, run none")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--lengths", type=float, nargs="+", default=list(SEGMENT_LENGTHS))
    parser.add_argument("--methods", nargs="+", choices=list(METHODS), default=list(METHODS))
    parser.add_argument("--jobs", type=int, default=1)
    args = parser.parse_args(argv)
    for name in set(METHODS) - set(args.methods):
        del METHODS[name]
    out = args.output
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(args.jobs) as pool:
        if "segment" in args.scene:
            cache = out / "segments.json"
            done = json.loads(cache.read_text()) if cache.is_file() else []
            have = {(r["length_over_d"], r["method"]) for r in done}
            todo = [(ln, m) for ln in args.lengths for m in METHODS if (ln, m) not in have]
            for r in pool.map(_segment_run, [runs_dir] * len(todo), *zip(*todo)) \
                    if todo else []:
                done.append(r)
                atomic_write_text(cache, json.dumps(done))
            report(segment_rows(out, done), out / "relaxation_segment.csv")
        if "preset" in args.scene:
            rows = list(pool.map(_preset_run, [runs_dir] * len(args.seeds), args.seeds))
            report(pd.DataFrame(rows), out / "preset_smoke.csv")
            print(f"drew {plot_creep(out, runs_dir / f'preset_smoke_seed{args.seeds[0]}')}")
        if "study_a" in args.scene:
            keys = [(p, s) for s in args.study_seeds for p in args.protocols]
            if args.tables_only:        # what has run, without starting the rest
                found = {k: _study_a_folder(runs_dir, *k) for k in keys}
                runs = {k: f for k, f in found.items() if (f / "done.json").is_file()}
            else:
                runs = dict(zip(keys, pool.map(_study_a_run, [runs_dir] * len(keys),
                                               *zip(*keys))))
            per_frame, totals = study_a_tables(runs)
            atomic_write_text(out / "study_a_side_by_side.csv",
                              per_frame.to_csv(index=False))
            report(totals, out / "study_a_summary.csv")
        for scene_name in [s for s in args.scene
                           if s not in ("segment", "preset", "study_a")]:
            seeds = args.seeds if scene_name == "wad" else [1]
            keys = [(s, m) for s in seeds for m in METHODS]
            if scene_name == "woodpile":
                keys += [(1, m) for m in REFERENCES]
            folders = pool.map(_wad_run, [runs_dir] * len(keys), [scene_name] * len(keys),
                               *zip(*keys))
            runs = dict(zip(keys, folders))
            rows, holds = wad_tables(out, scene_name, seeds, runs)
            report(holds, out / f"holds_{scene_name}.csv")
            atomic_write_text(out / f"relaxation_{scene_name}_holds.csv",
                              rows.to_csv(index=False))
            report(summary(rows), out / f"relaxation_{scene_name}.csv")
            print(f"drew {plot_holds(out, scene_name, seeds[0], runs)}")


if __name__ == "__main__":
    main()
