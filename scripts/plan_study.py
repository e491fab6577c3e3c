"""Plan a fair study of the paper's claims for a budget in core-hours (docs/onset.md).

For each candidate persistence length (box side 5 L_p, ``--fibre-per-lp`` L_p of fibre)
it measures the generator's mean fibre length, puts ρ0 at ``--reference-over-onset``
times the onset expected from the onsets measured (docs/onset.md), estimates l_c(ρ0)
from the measured ratio to the random-contact spacing, and costs the paper's study
(unrelaxed at ρ0, relaxed at ρ0 and 2ρ0, ``--realizations`` each, one onset scan per
seed) from the protocol's schedule and deck at the project machine's measured rates.
It prints the table, writes it as CSV, and names the candidate with the longest
segments at ρ0 that fits the budget, with the ``--set`` keys to build it.

    python scripts/plan_study.py --budget-core-hours 100 [--preset small]
        [--set protocol_check=true] [--lp 10 20 40 80] [-o plan.csv]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from benchtools import report

from wadsim.errors import WadsimError
from wadsim.scene import Scene
from wadsim.study.plan import best, plan, scene_settings


def main() -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--budget-core-hours", type=float, required=True)
    parser.add_argument("--preset", default="small",
                        help="the protocol and model to cost (default: small)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scene key of the preset (repeatable)")
    parser.add_argument("--lp", type=float, nargs="+", default=[10, 15, 20, 30, 40, 60, 80],
                        help="candidate persistence lengths [d]")
    parser.add_argument("--reference-over-onset", type=float, default=1.5)
    parser.add_argument("--fibre-per-lp", type=float, default=1500.0,
                        help="total fibre length in L_p (the paper: 1500)")
    parser.add_argument("--realizations", type=int, default=3)
    parser.add_argument("--memory-gib", type=float, help="memory of the machine to fit")
    parser.add_argument("--max-volume-fraction", type=float, default=0.5,
                        help="densest state to compress to (0.37 for b = d: docs/limits.md)")
    parser.add_argument("-o", "--output", "--out", type=Path, default=Path("plan_study.csv"))
    args = parser.parse_args()
    try:
        base = Scene.preset(args.preset).with_settings(args.set)
        table = plan(args.budget_core_hours, base, args.lp,
                     reference_over_onset=args.reference_over_onset,
                     fibre_per_lp=args.fibre_per_lp, realizations=args.realizations,
                     memory_gib=args.memory_gib,
                     max_volume_fraction=args.max_volume_fraction)
    except WadsimError as exc:
        print(f"plan_study: error: {exc}", file=sys.stderr)
        return 2
    report(table, args.output)
    row = best(table)
    if row is None:
        print(f"no candidate fits {args.budget_core_hours:g} core-hours: the cheapest "
              f"needs {table['study_core_hours'].min():.3g}")
        return 1
    print(f"\nlongest segments within {args.budget_core_hours:g} core-hours: L_p "
          f"{row['persistence_length']:g} d, expected l_c(rho0) {row['lc_rho0_over_d']:.3g} d "
          f"({row['lc_rho0_lo']:.3g}-{row['lc_rho0_hi']:.3g}), {row['study_core_hours']:.3g} "
          "core-hours")
    settings = " ".join(f"--set {s}" for s in [*args.set, *scene_settings(
        row, args.reference_over_onset)])
    print(f"measure its onset first:  python -m wadsim onset --preset {args.preset} "
          f"{settings} --seeds 1 2 3 -o onset_scan")
    print("then build each run with the printed onset_density added.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
