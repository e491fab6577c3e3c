"""The paper's study: three cases × realizations, each a resumable wadsim run, then the report.

Cases (paper, Figs. 2 and 4): unrelaxed at ρ0, relaxed at ρ0, relaxed at 2·ρ0, with ρ0 the
preset's reference density (2.93e-3 d⁻² for ``paper``). Realization k uses seed k.

A scene that puts ρ0 at a multiple of the load-bearing onset (``reference_over_onset``,
the ``smoke`` and ``paper_loaded`` presets) keeps it so: where it does not give
``onset_density``, the onset is first measured on every realization (``study/onset``,
``wadsim onset``) and the largest, from which every realization carries load, is the
one all runs share, so that their frames lie at the same densities.

    python scripts/reproduce_paper.py -o study --preset paper_loaded --onset-only

    python scripts/reproduce_paper.py -o study --preset paper             # everything, here
    python scripts/reproduce_paper.py -o study --preset paper --task 4    # one run (0..8)
    python scripts/reproduce_paper.py -o study --preset paper --task 1 4 --share-reference
    python scripts/reproduce_paper.py -o study --preset paper --report-only
    python scripts/reproduce_paper.py -o study --preset paper --report-only --archive kept

The study is a :class:`wadsim.study.study.Study` (``python -m wadsim study`` runs the same
object from a declaration file, and submits it to a cluster); this script declares the
paper's three cases for it. Every run is a ``wadsim run`` folder (``study/<case>/seed<k>``):
a complete one is skipped
and a killed one resumes from its last checkpoint, so the study can be stopped and started
again at will, or split into one cluster job per run (``--task``, e.g. a Slurm job array;
``--lmp "mpiexec -n 8 lmp"`` runs each under MPI). The report goes to ``study/report``.
``--archive DIR`` keeps each finished run's tables in ``DIR/<case>/seed<k>`` (``wadsim
archive``): what ``wadsim report`` needs, without snapshots or restarts, to commit.

``--share-reference`` lets each relaxed run at ρ0 start from the frames up to ρ0 of the
unrelaxed run of its seed (the same wad, the same commands up to there) instead of
compacting the wad again: the two cases then share their reference, as in the paper, and
the relaxed run costs a third less at the fair scale. Its task may be started beside the
unrelaxed one's: it waits until that run has recorded its reference.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from wadsim.errors import WadsimError
from wadsim.scene import PRESETS, Scene
from wadsim.study.report import SUMMARY_TXT
from wadsim.study.study import Study

#: (case, reference state, ρ0 as a multiple of the preset's)
CASES = (("unrelaxed_rho0", "unrelaxed", 1.0), ("relaxed_rho0", "relaxed", 1.0),
         ("relaxed_2rho0", "relaxed", 2.0))


def paper_study(base: Scene, realizations: int, same_final_density: bool = False,
                cases: list[str] | None = None, share_reference: bool = False) -> Study:
    """The paper's cases of ``base`` (those named in ``cases``; all by default) with seeds
    1..``realizations``. ρ0 stays a multiple of the onset where it was one (the 2ρ0 case
    doubles the multiple). With ``same_final_density`` every case ends at the first case's
    ρ_max (the 2·ρ0 case then has half the compaction ratio); with ``share_reference``
    the relaxed runs at ρ0 take their seed's unrelaxed reference."""
    g, ratio = base.generation, base.protocol.compaction_ratio
    declared = {}
    for name, reference, factor in CASES:
        if cases is not None and name not in cases:
            continue
        overrides = {"reference": reference}
        if factor != 1.0:
            if g.reference_over_onset is None:
                overrides["reference_density"] = g.reference_density * factor
            else:
                overrides["reference_over_onset"] = g.reference_over_onset * factor
            if same_final_density:
                overrides["compaction_ratio"] = ratio / factor
        declared[name] = overrides
    shared = {"relaxed_rho0": "unrelaxed_rho0"} if share_reference and \
        {"relaxed_rho0", "unrelaxed_rho0"} <= set(declared) else {}
    return Study(base, declared, tuple(range(1, realizations + 1)), share_reference=shared)


def main() -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("-o", "--output", type=Path, required=True, help="study folder")
    parser.add_argument("--preset", default="paper",
                        help=", ".join(PRESETS))
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="scene override for every run (repeatable)")
    parser.add_argument("--realizations", type=int, default=3)
    parser.add_argument("--same-final-density", action="store_true",
                        help="end every case at the first case's rho_max (the 2 rho0 case "
                             "then compresses by half the ratio)")
    parser.add_argument("--cases", nargs="+", choices=[c[0] for c in CASES],
                        help="run only these cases (default: all three)")
    parser.add_argument("--task", type=int, nargs="+", metavar="N",
                        help="run only these runs (0-based indices), one after the other")
    parser.add_argument("--lmp", help="LAMMPS command, e.g. 'mpiexec -n 8 lmp' (default: "
                                      "LAMMPS in-process)")
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument("--onset-only", action="store_true",
                        help="only measure the onset the runs share (before --task jobs)")
    parser.add_argument("--include-unsettled", action="store_true",
                        help="also report the frames that did not settle in every "
                             "realization (left out by default)")
    parser.add_argument("--load-bearing-only", action="store_true",
                        help="report only frames from the load-bearing density on")
    parser.add_argument("--archive", type=Path, metavar="DIR",
                        help="keep each finished run's tables (as `wadsim archive` does) in "
                             "DIR/<case>/seed<k>, e.g. under docs/ to commit; with "
                             "--report-only, every run of the study (all must be complete)")
    parser.add_argument("--share-reference", action="store_true",
                        help="each relaxed run at rho0 takes the frames up to rho0 from the "
                             "unrelaxed run of its seed instead of compacting the same wad "
                             "again (it waits while that run is still on its way there)")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args()
    try:
        base = Scene.preset(args.preset).with_settings(args.set)
        study = paper_study(base, args.realizations, args.same_final_density, args.cases,
                            args.share_reference).create(args.output)
        if study.needs_onset():
            study.measure_onset(quiet=args.quiet)
        if args.onset_only:
            return 0
        todo = study.tasks()
        if args.task is not None:
            wrong = [k for k in args.task if not 0 <= k < len(todo)]
            if wrong:
                raise WadsimError(f"--task must be in [0, {len(todo) - 1}], got {wrong[0]}")
            todo = [todo[k] for k in args.task]
        for task in todo:
            if not args.report_only:
                start = time.monotonic()
                list(study.run([task], quiet=args.quiet, lmp_command=args.lmp))
                print(f"{task.run_dir.path}: done ({time.monotonic() - start:.0f} s)",
                      flush=True)
            if args.archive is not None:
                kept, = study.archive(args.archive, [task])
                print(f"{task.run_dir.path}: tables kept in {kept}", flush=True)
        if args.task is None:
            study.report(args.output / "report", include_unsettled=args.include_unsettled,
                         load_bearing_only=args.load_bearing_only)
            print((args.output / "report" / SUMMARY_TXT).read_text(), end="")
    except WadsimError as exc:
        print(f"reproduce_paper: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
