"""What each approximation knob costs and what it buys: one knob at a time around a reference.

Every variant is the base scene (default: the ``smoke`` preset) with the reference settings
(:data:`REFERENCE`, the accurate end of each axis) and one knob changed (:data:`VARIANTS`),
run for seeds 1..n; each run is a ``wadsim run`` folder ``OUT/<variant>/seed<k>`` (a
complete one is not run again, so the benchmark resumes where it stopped). Measured per
variant, averaged over seeds:

- cost: LAMMPS wall time of the run (without the analysis), steps, atom-steps/s, and the
  wall time ``wadsim build`` estimates for it, as estimate / measured;
- error against the reference, over the frames from ρ0 on (every variant records them at
  the same densities): mean and max relative difference of the seed-averaged S(ρ) (where
  the reference's S is at least 10 % of its final value) and l_c(ρ), and the change of
  the l_c slope d log l_c / d log ρ and of the stress exponent n (ΔS = K(ρ^n − ρ0^n), n
  free) fitted over those frames;
- the noise floor: the reference's own seed-to-seed relative standard error, frame by
  frame (mean and max). A difference of two n-seed means has noise √2 times that, so an
  error below ~2√2 × the floor is not resolved by this many seeds;
- quasi-staticity: the fraction of those frames that settled;
- the density offset at equal stress: how much denser the variant must be to carry the
  reference's S (a knob that changes the contact geometry shifts S(ρ) along ρ);
- the Pareto front over (wall time, larger of the two mean errors).

    python scripts/bench_accuracy.py -o bench/accuracy [--seeds 3] [--jobs 2]
    python scripts/bench_accuracy.py -o bench/accuracy --only reference bead_spacing=1.0
    python scripts/bench_accuracy.py -o bench/accuracy --only bead_spacing=0.3333  # 15 min
    python scripts/bench_accuracy.py -o bench/woodpile --woodpile [large]

A random wad's quasi-static path is not unique (moving one bead by 1e-12 d changes its S by
up to 24 %, ``tests/test_compression.py``), so on a small wad each knob's error hides under
seed-to-seed scatter. ``--woodpile`` runs the knobs on a deterministic base instead
(:data:`WOODPILES`: straight fibres in crossed layers whose inner spans bend between their
contacts, :func:`wadsim.geometry.woodpile`), one run per variant, at the price of a
structure simpler than a wad (no crimp). Its frictionless fibres can still slide sideways
and along their axes, so it too has a floor: the variant ``shift=1e-12`` is the reference
with its first fibre moved by 1e-12 d, and its errors are what no knob is resolved below.
Its holds are a fixed time (:data:`WOODPILE_HOLD_TIME`), so variants of b and dt hold as
long as the reference.

Writes ``OUT/accuracy.csv`` (one row per variant) and prints it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
from benchtools import report
from wadsim.scene import toml_value

from wadsim.errors import LammpsRunError
from wadsim.fileio import atomic_write_text
from wadsim.analysis.scaling import combine_realizations, fit_power_law, fit_stress
from wadsim.scene import Scene

#: The accurate end of every axis (the base preset's other keys stay as they are).
REFERENCE = {"bead_spacing": 0.5, "representation": "bpm", "axial_stiffness_scale": 1.0,
             "timestep_fraction": 0.1, "punch_speed": 0.003, "force_tolerance": 0.01,
             "damping": 0.5}
#: One knob changed from the reference in each variant.
VARIANTS = [
    ("bead_spacing", 1 / 3),          # the finest the model allows: is b = d/2 converged?
    ("bead_spacing", 2 / 3), ("bead_spacing", 1.0),
    ("representation", "angle"),                 # cosine/shift: inexact for crimped fibres
    ("axial_stiffness_scale", 0.1),
    ("timestep_fraction", 0.2), ("timestep_fraction", 0.4),
    ("punch_speed", 0.01),
    ("force_tolerance", 0.05),
    ("damping", 0.8),
]
#: Run on a wad only when named with --only: three seeds of it take a quarter of an hour,
#: which would take the default benchmark past an hour, and the wad's seed-to-seed noise
#: (~40 % in S) hides what it measures (the woodpile runs it by default).
WAD_ONLY_ON_REQUEST = [("bead_spacing", 1 / 3)]
BENCH_FILE = "bench.json"
#: The deterministic bases: layers of fibres crossing at right angles every ``span`` d (the
#: inner spans bend between their contacts), compressed from gap_reference (every layer in
#: contact) to gap_final, as fractions of the stack's height, in 6 frames. ``small``: 4
#: layers of 3 fibres in a 36 d box (408 d of fibre); ``large``: 8 layers of 6 in 72 d
#: (3,360 d, 8x the beads), the same spans and strains.
WOODPILES = {"small": {"side": 36.0, "span": 12.0, "n_layers": 4},
             "large": {"side": 72.0, "span": 12.0, "n_layers": 8}}
WOODPILE_GAPS = (0.975, 0.75)
#: Most time a woodpile frame holds still [time units] (``relax_time``), the same for every
#: variant, so that a variant's dt or b leave the physical protocol alone (holds counted in
#: steps would not): 1500 = 4 periods 2π/ω of a 12 d span's slowest bending mode,
#: ω = (π/l)²·√(EI/ρA) = 0.017; the reference's slowest frame settles in 1,040. Before ρ0
#: (no load path yet): 500.
WOODPILE_HOLD_TIME = (1500.0, 500.0)


def woodpile_scene(size: str = "small") -> Scene:
    """The scene of a woodpile base (its wad is made by :func:`woodpile_wad`)."""
    w = WOODPILES[size]
    total = w["side"] / w["span"] * w["n_layers"] * (w["side"] - 2.0)
    gap_reference, gap_final = (g * w["n_layers"] for g in WOODPILE_GAPS)
    return Scene.preset("smoke").with_settings([
        f"box_side={w['side']!r}", f"total_length={total!r}",
        f"reference_density={total / (w['side'] ** 2 * gap_reference)!r}",
        f"compaction_ratio={gap_reference / gap_final!r}",
        "n_frames=6", "n_compaction_frames=1",
        f"relax_time={WOODPILE_HOLD_TIME[0]!r}",
        f"compaction_relax_time={WOODPILE_HOLD_TIME[1]!r}"])


def woodpile_wad(size: str, bead_spacing: float, shift: float = 0.0):
    """The woodpile ``size`` at ``bead_spacing``, its first fibre moved by ``shift`` along
    x [d]."""
    from wadsim.fibres.geometry import woodpile
    from wadsim.fibres.wad import Wad

    w = WOODPILES[size]
    fibres = woodpile(w["side"], w["span"], w["n_layers"], bead_spacing)
    fibres[0] = fibres[0] + np.array([shift, 0.0, 0.0])
    return Wad.from_fibres(fibres, box=[w["side"], w["side"], float(w["n_layers"])],
                           bead_spacing=bead_spacing)


#: The woodpile's noise floor: the reference with fibre 1 moved by this much along x [d].
WOODPILE_SHIFT = ("shift", 1e-12)


def _label(knob: str, value) -> str:
    return "reference" if knob == "reference" else \
        f"{knob}={value:.4g}" if isinstance(value, float) else f"{knob}={value}"


def _scene(base: Scene, knob: str, value, seed: int) -> Scene:
    """The base with the reference settings and ``knob`` = ``value``."""
    settings = {**REFERENCE, "seed": seed}
    if knob not in ("reference", WOODPILE_SHIFT[0]):
        settings[knob] = value
    if settings["representation"] == "angle":
        settings["allow_inexact"] = True    # refused for crimped fibres otherwise
    return base.with_settings([f"{k}={toml_value(v)}" for k, v in settings.items()])


def _run_one(out: Path, scene: Scene, woodpile: tuple[str, float] | None = None) -> dict:
    """Run (unless done before) and analyse one variant and seed; its timing is kept in
    ``bench.json`` so a resumed benchmark does not need to rerun it. ``woodpile``: (size,
    shift), the wad is that woodpile at the scene's bead spacing, shifted by ``shift``
    (None: the scene's generated wad)."""
    from wadsim.analysis import analyze
    from wadsim.builder import build
    from wadsim import run
    from wadsim.rundir import RunDir

    record = out / BENCH_FILE
    if record.is_file():
        return json.loads(record.read_text())
    if woodpile is not None and not RunDir(out).is_built():
        size, shift = woodpile
        build(scene, out, wad=woodpile_wad(size, scene.generation.bead_spacing, shift))
    start = time.perf_counter()
    try:
        table = run(out, scene, quiet=True, analyse=False)
    except LammpsRunError as exc:
        info = {"status": f"failed: {str(exc).split(':')[0]}"}
    else:
        wall = time.perf_counter() - start
        analyze(out)
        n_beads = RunDir(out).record().n_beads
        steps = int(table["step"].iloc[-1])
        info = {"status": "ok", "wall_s": wall, "steps": steps, "n_beads": n_beads,
                "atom_steps_per_s": n_beads * steps / wall}
    atomic_write_text(record, json.dumps(info))
    return info


def _estimate_s(out: Path) -> float:
    """What ``wadsim build`` estimates for the run in ``out`` (computed again from its
    build, so that a changed estimate can be checked against runs made before)."""
    from wadsim.builder import ATOM_STEPS_PER_S, expected_steps, hold_shares
    from wadsim.rundir import RunDir

    run_dir = RunDir(out)
    record = run_dir.record()
    rate = ATOM_STEPS_PER_S[record.coefficients.representation]
    shares = hold_shares(run_dir.scene().protocol)
    return expected_steps(record.frames, record.total_steps, shares) * record.n_beads / rate


def _loaded(results: pd.DataFrame) -> pd.DataFrame:
    return results[results["stage"] != "compaction"].reset_index(drop=True)


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.abs(a - b) / np.abs(b)
    return r[np.isfinite(r)]


#: S is compared where the reference's S is at least this fraction of its last frame's: near
#: the onset of load transmission S is a small difference of large fluctuations, and
#: relative errors there say nothing about the knob.
S_COMPARED_FRACTION = 0.1


def _compared(ref: pd.DataFrame, column: str) -> np.ndarray:
    """Frames of the reference over which ``column`` is compared."""
    values = ref[column].to_numpy()
    if column != "S_over_Ef":
        return np.isfinite(values)
    return values >= S_COMPARED_FRACTION * values[-1]


def _summary(values: np.ndarray) -> tuple[float, float]:
    return (float(np.mean(values)), float(np.max(values))) if len(values) else (np.nan, np.nan)


def _density_offset(variant: pd.DataFrame, ref: pd.DataFrame) -> float:
    """Mean of ρ/ρ_ref(S) − 1 over the variant's frames whose S lies within the
    reference's loaded range: how much denser the variant must be to carry the
    reference's stress (> 0: softer or engaging later). A change of the contact geometry
    shows as a constant offset here and as large relative S errors near the onset."""
    s_ref, rho_ref = ref["S_over_Ef"].to_numpy(), ref["rho_d2"].to_numpy()
    keep = s_ref > 0
    s_ref, rho_ref = s_ref[keep], rho_ref[keep]
    if len(s_ref) < 2 or np.any(np.diff(s_ref) <= 0):
        return np.nan        # no monotonic S(ρ) to invert
    s, rho = variant["S_over_Ef"].to_numpy(), variant["rho_d2"].to_numpy()
    inside = (s >= s_ref.min()) & (s <= s_ref.max())
    if not inside.any():
        return np.nan
    at = np.exp(np.interp(np.log(s[inside]), np.log(s_ref), np.log(rho_ref)))
    return float(np.mean(rho[inside] / at - 1.0))


def _fits(combined: pd.DataFrame) -> tuple[float, float]:
    rho = combined["rho_d2"].to_numpy()
    slope = fit_power_law(rho, combined["lc_over_d"].to_numpy())["slope"]
    s = combined["S_over_Ef"].to_numpy()
    n = fit_stress(rho, s - s[0], rho0=rho[0])["n"]
    return slope, n


def evaluate(out: Path, labels: list[str], seeds: int) -> pd.DataFrame:
    """The accuracy table from the finished runs under ``out``."""
    columns = ["S_over_Ef", "lc_over_d", "settled"]
    combined, costs = {}, {}
    for label in labels:
        infos = [json.loads((out / label / f"seed{k}" / BENCH_FILE).read_text())
                 for k in range(1, seeds + 1)]
        for k, info in enumerate(infos, start=1):
            if info["status"] == "ok":
                info["estimated_wall_s"] = _estimate_s(out / label / f"seed{k}")
        costs[label] = infos
        if all(i["status"] == "ok" for i in infos):
            tables = [_loaded(pd.read_csv(out / label / f"seed{k}" / "results.csv"))
                      for k in range(1, seeds + 1)]
            for t in tables:
                t["settled"] = t["settled"].astype(float)
            combined[label] = combine_realizations(tables, columns)
    ref = combined.get("reference")
    rows = []
    for label in labels:
        infos = costs[label]
        row = {"variant": label, "status": next((i["status"] for i in infos
                                                 if i["status"] != "ok"), "ok")}
        ok = [i for i in infos if i["status"] == "ok"]
        if ok:
            wall = np.mean([i["wall_s"] for i in ok])
            row.update(wall_s=wall, steps=np.mean([i["steps"] for i in ok]),
                       n_beads=np.mean([i["n_beads"] for i in ok]),
                       M_atom_steps_per_s=np.mean([i["atom_steps_per_s"] for i in ok]) / 1e6,
                       estimate_over_measured=np.mean([i["estimated_wall_s"] / i["wall_s"]
                                                       for i in ok]))
        if label in combined and ref is not None:
            c = combined[label]
            row["settled_fraction"] = float(c["settled"].mean())
            for name, col in (("S", "S_over_Ef"), ("lc", "lc_over_d")):
                keep = _compared(ref, col)
                row[f"{name}_err_mean"], row[f"{name}_err_max"] = _summary(
                    _relative(c[col].to_numpy()[keep], ref[col].to_numpy()[keep]))
            row["rho_offset_at_equal_S"] = _density_offset(c, ref)
            slope, n = _fits(c)
            ref_slope, ref_n = _fits(ref)
            row.update(lc_slope=slope, d_lc_slope=slope - ref_slope, n=n, d_n=n - ref_n)
        rows.append(row)
    table = pd.DataFrame(rows)
    if ref is not None:
        for name, col in (("S", "S_over_Ef"), ("lc", "lc_over_d")):
            with np.errstate(divide="ignore", invalid="ignore"):
                floor = (ref[f"{col}_err"] / ref[col].abs()).to_numpy()[_compared(ref, col)]
            table[f"{name}_noise_mean"], table[f"{name}_noise_max"] = _summary(
                floor[np.isfinite(floor)])
        table["pareto"] = _pareto(table)
    return table


def _pareto(table: pd.DataFrame) -> pd.Series:
    """True for variants that no other variant beats in both wall time and error (the
    larger of the mean S and l_c errors; the reference has error 0)."""
    err = table[["S_err_mean", "lc_err_mean"]].max(axis=1).to_numpy()
    wall = table["wall_s"].to_numpy() if "wall_s" in table else np.full(len(table), np.nan)
    ok = np.isfinite(err) & np.isfinite(wall)
    front = np.zeros(len(table), bool)
    for i in np.flatnonzero(ok):
        beaten = ok & (wall <= wall[i]) & (err <= err[i]) & ((wall < wall[i]) | (err < err[i]))
        front[i] = not beaten.any()
    return pd.Series(front, index=table.index)


def main() -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("-o", "--output", type=Path, required=True)
    parser.add_argument("--preset", default="smoke", help="base scene (default: smoke)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="change the base scene (repeatable)")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2, help="runs at once (one core each)")
    parser.add_argument("--only", nargs="+", help="variant labels to run (default: all)")
    parser.add_argument("--woodpile", nargs="?", const="small", choices=sorted(WOODPILES),
                        help="deterministic woodpile base (default size: small), one run "
                             "per variant")
    args = parser.parse_args()
    if args.woodpile:
        base, args.seeds = woodpile_scene(args.woodpile).with_settings(args.set), 1
        variants = [("reference", None), WOODPILE_SHIFT] + VARIANTS
    else:
        base = Scene.preset(args.preset).with_settings(args.set)
        variants = [("reference", None)] + VARIANTS
    all_labels = [_label(k, v) for k, v in variants]
    if args.only:
        unknown = set(args.only) - set(all_labels)
        if unknown:
            print(f"bench_accuracy: --only must name variants of {all_labels}, got "
                  f"{sorted(unknown)}", file=sys.stderr)
            return 2
        variants = [kv for kv, label in zip(variants, all_labels) if label in args.only]
    elif not args.woodpile:
        variants = [kv for kv in variants if kv not in WAD_ONLY_ON_REQUEST]

    def woodpile(knob, value):
        return None if not args.woodpile else \
            (args.woodpile, value if knob == WOODPILE_SHIFT[0] else 0.0)

    todo = [(args.output / _label(k, v) / f"seed{s}", _scene(base, k, v, s),
             woodpile(k, v)) for k, v in variants for s in range(1, args.seeds + 1)]
    # Slowest first, so that the last runs to finish are short ones.
    todo.sort(key=lambda t: -t[1].generation.total_length / t[1].generation.bead_spacing**2)
    with ProcessPoolExecutor(args.jobs, max_tasks_per_child=1) as pool:
        for (out, _, _), info in zip(todo, pool.map(_run_one, *zip(*todo))):
            print(f"{out}: {info['status']}"
                  + (f" ({info['wall_s']:.0f} s)" if "wall_s" in info else ""), flush=True)
    # Every variant with finished runs, so that a run of a few (--only) completes the table.
    done = [label for label in all_labels
            if all((args.output / label / f"seed{k}" / BENCH_FILE).is_file()
                   for k in range(1, args.seeds + 1))]
    report(evaluate(args.output, done, args.seeds), args.output / "accuracy.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
