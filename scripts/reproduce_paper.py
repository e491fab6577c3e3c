"""The paper's study: three cases × realizations, each a resumable wadsim run, then the report.

Cases (paper, Figs. 2 and 4): unrelaxed at ρ0, relaxed at ρ0, relaxed at 2·ρ0, with ρ0 the
preset's reference density (2.93e-3 d⁻² for ``paper``). Realization k uses seed k.

    python scripts/reproduce_paper.py -o study --preset paper             # everything, here
    python scripts/reproduce_paper.py -o study --preset paper --task 4    # one run (0..8)
    python scripts/reproduce_paper.py -o study --preset paper --report-only

Every run is a ``wadsim run`` folder (``study/<case>/seed<k>``): a complete one is skipped
and a killed one resumes from its last checkpoint, so the study can be stopped and started
again at will, or split into one cluster job per run (``--task``, e.g. a Slurm job array;
``--lmp "mpiexec -n 8 lmp"`` runs each under MPI). The report goes to ``study/report``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from wadsim.errors import WadsimError
from wadsim import run
from wadsim.study.report import SUMMARY_TXT, report
from wadsim.scene import Scene

#: (folder, reference state, ρ0 as a multiple of the preset's)
CASES = (("unrelaxed_rho0", "unrelaxed", 1.0), ("relaxed_rho0", "relaxed", 1.0),
         ("relaxed_2rho0", "relaxed", 2.0))


def tasks(preset: str, settings: list[str], realizations: int, study: Path,
          same_final_density: bool = False):
    """(run folder, scene) of every run. With ``same_final_density`` every case ends at the
    first case's ρ_max (the 2·ρ0 case then has half the compaction ratio)."""
    base = Scene.preset(preset).with_settings(settings)
    rho0 = base.generation.reference_density
    ratio = base.protocol.compaction_ratio
    for name, reference, factor in CASES:
        for seed in range(1, realizations + 1):
            scene = base.with_settings([f'reference="{reference}"',
                                        f"reference_density={rho0 * factor!r}",
                                        f"seed={seed}"]
                                       + ([f"compaction_ratio={ratio / factor!r}"]
                                          if same_final_density else []))
            yield study / name / f"seed{seed}", scene


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("-o", "--output", type=Path, required=True, help="study folder")
    parser.add_argument("--preset", default="paper", help="smoke, small or paper")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="scene override for every run (repeatable)")
    parser.add_argument("--realizations", type=int, default=3)
    parser.add_argument("--same-final-density", action="store_true",
                        help="end every case at the first case's rho_max (the 2 rho0 case "
                             "then compresses by half the ratio)")
    parser.add_argument("--task", type=int, help="run only this run (0-based index)")
    parser.add_argument("--lmp", help="LAMMPS command, e.g. 'mpiexec -n 8 lmp' (default: "
                                      "LAMMPS in-process)")
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument("--settled-only", action="store_true",
                        help="report only frames that settled in every realization")
    parser.add_argument("--load-bearing-only", action="store_true",
                        help="report only frames from the load-bearing density on")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args()
    try:
        todo = list(tasks(args.preset, args.set, args.realizations, args.output,
                          args.same_final_density))
        if args.task is not None:
            if not 0 <= args.task < len(todo):
                raise WadsimError(f"--task must be in [0, {len(todo) - 1}], got {args.task}")
            todo = [todo[args.task]]
        if not args.report_only:
            for out, scene in todo:
                start = time.monotonic()
                run(out, scene, lmp_command=args.lmp, quiet=args.quiet)
                print(f"{out}: done ({time.monotonic() - start:.0f} s)", flush=True)
        if args.task is None:
            report([out for out, _ in todo], args.output / "report",
                   settled_only=args.settled_only, load_bearing_only=args.load_bearing_only)
            print((args.output / "report" / SUMMARY_TXT).read_text(), end="")
    except WadsimError as exc:
        print(f"reproduce_paper: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
