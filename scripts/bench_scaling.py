"""How a compressed wad is shared among MPI ranks, under LAMMPS' own grid and under wadsim's
balanced columns, and what the throughput on 1 and 2 ranks implies for more.

    python scripts/bench_scaling.py RUN [--count-ranks 2 4 8 16 32 64] [--time-ranks 1 2]
                                        [--grids lammps columns balanced] [--seconds 20]
                                        [--counts CSV] [--ghost-cost C]
                                        [-o bench_results/bench_scaling.csv]

RUN is a run folder that has passed rho0 (``reference.restart`` and at least one
``checkpoint.NNNN.restart``; ``wadsim run`` keeps them until the run is archived): two
states of its wad are read, rho0 (the reference) and the densest checkpoint. Or RUN was
only built (``wadsim build``, e.g. ``--preset paper_loaded`` for a cluster plan): its
generated wad is read, whose lateral layout, what columns share, the compaction keeps.
The grids: ``lammps``, LAMMPS' default, which cuts the longest side; ``columns``, equal
columns through the box's height (``processors * * 1``); ``balanced``, those columns'
walls then shifted to share the beads, what wadsim's decks write
(:data:`wadsim.lammps.deck.DECOMPOSITION`, :data:`~wadsim.lammps.deck.BALANCE`). For each
state and grid:

- **counts** at every ``--count-ranks``: the beads each rank owns and the ghosts it keeps,
  from LAMMPS' histograms after a ``run 0``. Nothing is timed, so the ranks may outnumber
  the cores: the counts hold for any machine (64 processes on 2 cores take minutes, so
  ``--counts CSV`` takes them from an earlier output instead). ``imbalance`` = most beads
  on a rank / mean; ``ghost_share`` = mean ghosts / mean owned beads.
- **throughput** at ``--time-ranks`` (at most the cores there are): atom-steps/s of a hold
  at the state's gap with the run's physics (its bonds, contacts, walls, punches, Cundall
  damping), for ``--seconds`` of wall time.

The model it implies for P ranks (a model: nothing beyond 2 ranks is timed here): a step
costs the busiest rank's owned beads plus ``c`` times its ghosts,

    efficiency(P) = 1 / (imbalance(P) · (1 + c · ghost_share(P))),

with ``c``, what a ghost bead costs against an owned one, solved from the measured 2-rank
efficiency under balanced columns (or given, ``--ghost-cost``, for a wad not timed).
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from pathlib import Path

import pandas as pd
from benchtools import LOOP, report, run_bench_deck

from wadsim import layout
from wadsim.lammps import deck as deckmod
from wadsim.protocol.compression import punch_lines
from wadsim.rundir import RunDir

GRIDS = ("lammps", "columns", "balanced")
#: A hold's damping: the fix costs the same whatever its fraction.
CUNDALL_FRACTION = 0.5

#: A counted row: the state, the grid and what each rank holds.
COUNT_COLUMNS = ["state", "rho_d2", "gap_over_d", "grid", "ranks", "owned_mean", "owned_max",
                 "ghosts_mean", "imbalance", "ghost_share"]

_HISTOGRAM = re.compile(r"^(Nlocal|Nghost):\s+([\d.eE+-]+) ave\s+([\d.eE+-]+) max\s+"
                        r"([\d.eE+-]+) min", re.M)


def states(run: RunDir) -> list[tuple[str, Path, float, float]]:
    """(label, restart or data file, gap h/d, rho·d²) of rho0 and of the densest checkpoint;
    of a folder that was only built, the generated wad (its lateral layout is the one every
    frame keeps: the compaction squeezes z alone)."""
    checkpoints = sorted(p for p in run.path.glob(layout.CHECKPOINT.glob)
                         if p.name.split(".")[1].isdigit())
    reference = run.path / layout.REFERENCE_RESTART.name
    if not reference.exists() and not checkpoints and run.data.is_file():
        record = run.record()
        return [("built", run.data, record.top_start, record.start_density)]
    if not reference.exists() or not checkpoints:
        sys.exit(f"RUN must be built, or hold reference.restart and a "
                 f"checkpoint.NNNN.restart; {run.path} has "
                 f"{'no checkpoint' if reference.exists() else 'no reference'}")
    frames = run.frames().set_index("frame")
    densest = checkpoints[-1]
    k = int(densest.name.split(".")[1])
    return [("rho0", reference, float(frames.loc[0, "h_over_d"]), float(frames.loc[0, "rho_d2"])),
            (f"frame {k}", densest, float(frames.loc[k, "h_over_d"]),
             float(frames.loc[k, "rho_d2"]))]


def hold_deck(record, state: str, gap: float, grid: str, steps: int | None) -> str:
    """The run's model read from ``state`` (a restart, or the built wad's data file), its
    walls and punches at ``gap``, a damped hold of ``steps`` (``run 0`` without)."""
    source = {"data_file": state} if state.endswith(".data") else {"restart_file": state}
    model = deckmod.model_lines(record.coefficients, **source)
    dropped = {"lammps": (deckmod.DECOMPOSITION, deckmod.BALANCE),
               "columns": (deckmod.BALANCE,), "balanced": ()}[grid]
    model = [ln for ln in model if ln not in dropped]
    lines = model + punch_lines(record.coefficients, record.side, gap, record.total_length)
    if steps is not None:
        lines += [f"fix damp all damping/cundall {CUNDALL_FRACTION} {CUNDALL_FRACTION}",
                  *deckmod.integrator_lines(record.coefficients), "thermo 1000",
                  f"run {steps}"]
    else:
        lines.append("run 0")
    return "\n".join(lines) + "\n"


def counts(log: str) -> dict:
    """Mean and largest owned beads and mean ghosts per rank, from the end-of-run histograms."""
    found = {name: (float(ave), float(high)) for name, ave, high, _ in _HISTOGRAM.findall(log)}
    owned_mean, owned_max = found["Nlocal"]
    return {"owned_mean": owned_mean, "owned_max": owned_max,
            "ghosts_mean": found["Nghost"][0], "imbalance": owned_max / owned_mean,
            "ghost_share": found["Nghost"][0] / owned_mean}


def throughput(log: str) -> float:
    loop = LOOP.search(log)
    return int(loop[4]) * int(loop[3]) / float(loop[1])


def ghost_cost(efficiency_2: float, imbalance_2: float, ghost_share_2: float) -> float:
    """``c`` of the model from the measured 2-rank efficiency (0 when 2 ranks lose nothing
    that imbalance does not explain)."""
    return max(0.0, (1.0 / (efficiency_2 * imbalance_2) - 1.0) / ghost_share_2)


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("run", type=Path)
    parser.add_argument("--count-ranks", type=int, nargs="+", default=[2, 4, 8, 16, 32, 64])
    parser.add_argument("--time-ranks", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--grids", nargs="+", choices=GRIDS, default=list(GRIDS))
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--ghost-cost", type=float,
                        help="c of the model where RUN is not timed (from another run's output)")
    parser.add_argument("--counts", type=Path,
                        help="take the counted rows from this earlier output (no --count-ranks)")
    parser.add_argument("-o", "--output", type=Path,
                        default=Path("bench_results/bench_scaling.csv"))
    args = parser.parse_args()
    for name in ("count_ranks", "time_ranks"):
        bad = [p for p in getattr(args, name) if p < 1]
        if bad:
            sys.exit(f"--{name.replace('_', '-')} must be integers >= 1, got {bad[0]}")
    if args.seconds <= 0:
        sys.exit(f"--seconds must be > 0, got {args.seconds}")
    if args.ghost_cost is not None and args.ghost_cost < 0:
        sys.exit(f"--ghost-cost must be >= 0, got {args.ghost_cost}")
    run = RunDir(args.run)
    record = run.record()
    rows = []
    if args.counts is not None:
        earlier = pd.read_csv(args.counts)
        if "atom_steps_per_s" in earlier:
            earlier = earlier[earlier.atom_steps_per_s.isna()]
        rows = earlier[COUNT_COLUMNS].to_dict("records")
        args.count_ranks = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for label, source, gap, rho in states(run):
            (folder / source.name).unlink(missing_ok=True)
            (folder / source.name).symlink_to(source.resolve())
            for grid in args.grids:
                for ranks in args.count_ranks:
                    deck = hold_deck(record, source.name, gap, grid, None)
                    log = run_bench_deck(folder, deck, ranks)
                    rows.append({"state": label, "rho_d2": rho, "gap_over_d": gap, "grid": grid,
                                 "ranks": ranks, **counts(log)})
                for ranks in args.time_ranks:
                    if ranks == 1 and grid != args.grids[0]:
                        continue                      # one rank has no grid
                    deck = hold_deck(record, source.name, gap, grid, 10**7)
                    log = run_bench_deck(folder, deck, ranks, args.seconds)
                    row = {"state": label, "rho_d2": rho, "gap_over_d": gap, "grid": grid,
                           "ranks": ranks, "atom_steps_per_s": throughput(log), **counts(log)}
                    rows.append(row)
    table = pd.DataFrame(rows)
    table = _with_model(table, args.ghost_cost)
    print(f"Domain decomposition of {args.run} ({record.n_beads:,} beads)")
    report(table, args.output)


def _with_model(table: pd.DataFrame, given_cost: float | None) -> pd.DataFrame:
    """Measured efficiency where 1 and 2 ranks were timed; the model's efficiency for every
    counted P, with ``c`` from the state's 2-rank balanced run, else ``given_cost``."""
    table = table.copy()
    for column in ("atom_steps_per_s", "efficiency", "model_efficiency", "ghost_cost"):
        if column not in table:
            table[column] = float("nan")
    for _, rows in table.groupby("state"):
        timed = rows.dropna(subset=["atom_steps_per_s"])
        one = timed[timed.ranks == 1].atom_steps_per_s
        c = given_cost
        if not one.empty:
            for i, row in timed.iterrows():
                table.loc[i, "efficiency"] = row.atom_steps_per_s / (row.ranks * one.iloc[0])
            two = timed[(timed.ranks == 2) & (timed.grid == "balanced")]
            if not two.empty:
                c = ghost_cost(table.loc[two.index[0], "efficiency"], two.imbalance.iloc[0],
                               two.ghost_share.iloc[0])
        if c is None:
            continue
        counted = rows[rows.atom_steps_per_s.isna()].index
        table.loc[counted, "model_efficiency"] = 1.0 / (
            table.loc[counted, "imbalance"] * (1.0 + c * table.loc[counted, "ghost_share"]))
        table.loc[rows.index, "ghost_cost"] = c
    return table


if __name__ == "__main__":
    main()
