"""Friction and load–unload cycles at the smoke scale: one case per friction coefficient,
realizations by seed, each a resumable wadsim run, then the report (cycles.csv, the S(ρ)
loops of figc_cycles, and Figs. 2 and 4 of the loading branches).

Every case is the ``smoke`` preset (ρ0 at 1.5 times its measured load-bearing onset) with
μ = μ_wall = MU, compressed to ``--compaction`` ρ0, then unloaded back to ρ0's gap and
reloaded ``--cycles`` times with ``--cycle-frames`` frames a branch. Frictional wads are
stiffer and their contacts deeper at a given density, so ρ_max stays below the densities
where a frictional smoke wad's contacts reach the overlap guard (docs/friction.md).

    python scripts/study_friction_cycles.py -o friction --mu 0 0.1 0.3 --seeds 1 2
    python scripts/study_friction_cycles.py -o friction --report-only

The study is a :class:`wadsim.study.study.Study` with a case per μ (``python -m wadsim
study`` runs the same object from a declaration file). A complete run folder
(``OUT/mu<MU>/seed<k>``) is skipped, a killed one resumes, and a run that fails is said
and left out of the report.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from wadsim.errors import WadsimError
from wadsim.scene import Scene
from wadsim.study.report import SUMMARY_TXT
from wadsim.study.study import Study


def friction_study(mu: list[float], seeds: list[int], args: argparse.Namespace) -> Study:
    """The smoke preset loaded to ``args.compaction`` ρ0 and cycled, a case per μ."""
    base = Scene.from_mapping({
        "compaction_ratio": args.compaction, "n_frames": args.frames,
        "n_cycles": args.cycles, "cycle_frames": args.cycle_frames,
        "unload_strain_fraction": 0.0, "protocol_check": False}, base=Scene.preset("smoke"))
    cases = {f"mu{m:g}": {"friction": m, "wall_friction": m} for m in mu}
    return Study(base, cases, tuple(seeds))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("-o", "--output", type=Path, required=True, help="study folder")
    parser.add_argument("--mu", type=float, nargs="+", default=[0.0, 0.1, 0.3])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--compaction", type=float, default=1.5, help="rho_max / rho0")
    parser.add_argument("--frames", type=int, default=4, help="loading frames from rho0")
    parser.add_argument("--cycles", type=int, default=2)
    parser.add_argument("--cycle-frames", type=int, default=3)
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args(argv)
    try:
        study = friction_study(args.mu, args.seeds, args).create(args.output)
    except WadsimError as exc:
        print(f"study_friction_cycles: {exc}", file=sys.stderr)
        return 2
    for task in [] if args.report_only else study.tasks():
        start = time.perf_counter()
        try:
            list(study.run([task], quiet=True))
        except WadsimError as exc:
            print(f"{task.case} seed {task.seed}: {exc}", file=sys.stderr, flush=True)
            continue
        print(f"{task.case} seed {task.seed}: {time.perf_counter() - start:.0f} s", flush=True)
    done = [t for t in study.tasks() if t.state() == "done"]
    if not done:
        print("no complete run to report", file=sys.stderr)
        return 1
    study.report(args.output / "report", done)
    print((args.output / "report" / SUMMARY_TXT).read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
