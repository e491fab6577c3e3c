"""Throughput of the deck wadsim generates against a minimal hand-written deck of the same
physics, by size and MPI ranks, with LAMMPS' time split and memory per bead.

For each size a `paper`-preset wad (L_p = 50 d, b = d/2) is built and three runs are
timed for ``--seconds`` of wall time each (LAMMPS ``timer timeout``; longer where that
would give fewer than ``--min-steps`` steps at 2.5 M atom-steps/s: a run of a 200k-bead
wad must not be a hundred steps long, or setup and the timeout's 10-step granularity
show in the rate), all on the first
frame's punch ramp: the wadsim deck (``in.wad``: walls, punches with per-contact forces,
Cundall damping, full-precision thermo, punch work, NaN/stop/overlap guards) on 1 rank,
the same on 2 ranks (``mpiexec -n 2``), and the bare deck below on 1 rank (the same data
file, bonds, contacts, walls, punches and damping; thermo every 1000 steps; nothing else).
Goal (issue 8): wadsim / bare ≥ 0.9 in atom-steps/s.

``--ablation`` adds four variants of the wadsim deck (1 rank) that drop its extras one
after the other (:data:`ABLATION`): the halt guards, then the per-step punch-work
average, then the full-precision thermo file, then the punches' per-contact force arrays
(and with them the punch stresses): what each costs.

    python scripts/bench_throughput.py [--sizes 10000 50000 200000] [--seconds 20]
                                       [--min-steps 500] [--repeats 3] [--ablation]

The machine is shared and noisy (the same deck varies by ~15 % from one run to the
next, and its speed drifts over minutes), so the variants are run in turn, ``--repeats``
times; each row is the median, and its ratio to the bare deck is the median of the
ratios within one round (runs a minute apart), which the drift affects least.
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from benchtools import LOOP, report, run_bench_deck

from wadsim.builder import build
from wadsim.scene import Scene


BARE = """units lj
atom_style bpm/sphere
boundary f f f
read_data wad.data
special_bonds lj/coul 0 0 0
bond_style bpm/rotational break no smooth no
bond_coeff 1 {kr!r} {ks!r} {kt!r} {kb!r} 1e300 1e300 1e300 1e300 0 0 0 0
pair_style granular
pair_coeff * * hertz/material {ep!r} 0 {nu!r} tangential linear_nohistory 0 0
comm_modify vel yes cutoff {cut!r}
neighbor 0.3 bin
neigh_modify every 1 delay 0 check yes
timestep {dt!r}
variable wall string "granular hertz/material {ew!r} 0 {nu!r} tangential linear_nohistory 0 0"
fix wx all wall/gran ${{wall}} xplane 0 {side!r}
fix wy all wall/gran ${{wall}} yplane 0 {side!r}
region bottom plane 0 0 0 0 0 1 side in
fix bottom all wall/gran/region ${{wall}} region bottom
variable dz equal -{speed!r}*time
region top plane 0 0 {top!r} 0 0 -1 side in move NULL NULL v_dz
fix top all wall/gran/region ${{wall}} region top
fix damp all damping/cundall {gamma!r} {gamma!r}
fix nve all nve/bpm/sphere
thermo 1000
run {steps}
"""

def _without_contact_arrays(lines: list[str]) -> list[str]:
    """The punches without ``contacts``, and everything computed from their arrays."""
    lines = [ln.replace(" contacts", "") for ln in lines if "f_wadsim_" not in ln]
    return ["thermo_style custom step time ke" if ln.startswith("thermo_style ") else ln
            for ln in lines]


#: Cumulative ablation of the wadsim deck: (label, what the step does to the deck's lines).
#: In turn: the halt guards (NaN, stop file, overlap, energy, punch force), the per-step
#: average of the punch power, the full-precision thermo.dat, the punches' per-contact
#: arrays and the stresses computed from them.
ABLATION = [
    ("no guards", lambda lines: [ln for ln in lines if not re.match(r"fix \S+ all halt ", ln)]),
    ("no work average",
     lambda lines: [ln for ln in lines if not ln.startswith("fix wadsim_work ")]),
    ("no thermo file",
     lambda lines: [ln for ln in lines if not ln.startswith("fix wadsim_thermo ")]),
    ("no contact arrays", _without_contact_arrays),
]


def ablated(deck_lines: list[str], level: int) -> list[str]:
    """The wadsim deck without the first ``level`` extras of :data:`ABLATION`."""
    lines = list(deck_lines)
    for _, step in ABLATION[:level]:
        lines = step(lines)
    return lines


_SECTION = re.compile(r"^(Pair|Bond|Neigh|Comm|Output|Modify|Other)\s*\|.*\|\s*([\d.]+)\s*$",
                      re.M)
_MEMORY = re.compile(r"Per MPI rank memory allocation \(min/avg/max\) = [\d.]+ \| ([\d.]+) \|")


def _measure(folder: Path, deck_text: str, seconds: float, ranks: int) -> dict:
    log = run_bench_deck(folder, deck_text, ranks, seconds)
    loop = LOOP.search(log)             # the first run: the first frame's punch ramp
    wall, _, steps, atoms = float(loop[1]), int(loop[2]), int(loop[3]), int(loop[4])
    after = log[loop.end():]
    split = {f"{name.lower()}_pct": float(pct) for name, pct in _SECTION.findall(after)[:7]}
    memory = float(_MEMORY.search(log)[1]) * ranks
    return {"ranks": ranks, "steps": steps, "wall_s": wall,
            "atom_steps_per_s": atoms * steps / wall, "memory_mib": memory,
            "bytes_per_bead": memory * 2**20 / atoms, **split}


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 50_000, 200_000])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--min-steps", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--ablation", action="store_true",
                        help="also time the wadsim deck without each of its extras")
    parser.add_argument("-o", "--output", "--out", type=Path, default=Path("bench_results/bench_throughput.csv"))
    args = parser.parse_args()
    rows = []
    for n in args.sizes:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            scene = Scene.preset("paper").with_settings([f"total_length={n * 0.5!r}"])
            built = build(scene, folder)
            c = built.coefficients.to_dict()
            bare = BARE.format(
                kr=c["bond_kr"], ks=c["bond_ks"], kt=c["bond_kt"], kb=c["bond_kb"],
                ep=c["contact_modulus"], ew=c["wall_modulus"], nu=c["poisson_ratio"],
                cut=1.0 + 0.3 + 2 * c["bead_spacing"], dt=c["timestep"],
                side=built.side, top=built.top_start,
                speed=scene.protocol.punch_speed, gamma=scene.protocol.damping,
                steps=10**8)
            # The wadsim deck up to its first run, the first frame's punch ramp: the timer
            # stops that run, and the rest of the deck expects the ramp to have finished.
            lines = (folder / "in.wad").read_text().splitlines()
            first_run = next(k for k, ln in enumerate(lines) if ln.startswith("run "))
            head = lines[:first_run]
            ours = "\n".join(head + ["run 100000000"]) + "\n"
            variants = [("wadsim", ours, 1), ("wadsim", ours, 2)]
            if args.ablation:
                variants += [(f"wadsim, {label}",
                              "\n".join(ablated(head, k) + ["run 100000000"]) + "\n", 1)
                             for k, (label, _) in enumerate(ABLATION, start=1)]
            variants.append(("bare", bare, 1))
            seconds = max(args.seconds, args.min_steps * built.n_beads / 2.5e6)
            trials = [[_measure(folder, text, seconds, ranks)
                       for _, text, ranks in variants] for _ in range(args.repeats)]
            measured = []
            for k, (name, _, ranks) in enumerate(variants):
                runs = pd.DataFrame([trial[k] for trial in trials])
                median = runs.median(numeric_only=True).to_dict()
                measured.append({"beads": built.n_beads, "deck": name, **median,
                                 "ranks": ranks, "repeats": args.repeats,
                                 "rate_min": runs["atom_steps_per_s"].min(),
                                 "rate_max": runs["atom_steps_per_s"].max()})
            bare = [trial[-1]["atom_steps_per_s"] for trial in trials]
            for k, row in enumerate(measured):
                ratios = [trial[k]["atom_steps_per_s"] / b for trial, b in zip(trials, bare)]
                row.update(ratio_to_bare_1rank=float(np.median(ratios)),
                           ratio_min=min(ratios), ratio_max=max(ratios))
            rows += measured
            print(pd.DataFrame(measured)[["beads", "deck", "ranks", "atom_steps_per_s",
                                          "ratio_to_bare_1rank"]].to_string(index=False),
                  flush=True)
    report(pd.DataFrame(rows), args.output)


if __name__ == "__main__":
    main()
