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

Every run is a ``wadsim run`` folder (``study/<case>/seed<k>``): a complete one is skipped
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

from wadsim import run
from wadsim.archive import archive_run
from wadsim.errors import WadsimError
from wadsim.onset import measure_onset, onset_summary
from wadsim.protocol.onset import combined_onset
from wadsim.rundir import RunDir
from wadsim.study.report import SUMMARY_TXT, report
from wadsim.scene import PRESETS, Scene

#: (folder, reference state, ρ0 as a multiple of the preset's)
CASES = (("unrelaxed_rho0", "unrelaxed", 1.0), ("relaxed_rho0", "relaxed", 1.0),
         ("relaxed_2rho0", "relaxed", 2.0))


def seeds(realizations: int) -> list[int]:
    return list(range(1, realizations + 1))


def base_scene(preset: str, settings: list[str], realizations: int, study: Path,
               quiet: bool = False) -> Scene:
    """The preset with the settings; an onset it sets ρ0 from but does not give is
    measured on every realization first (the largest is used)."""
    base = Scene.preset(preset).with_settings(settings)
    if base.resolved:
        return base
    table = measure_onset(base, study / "onset", seeds=seeds(realizations), quiet=quiet)
    if not quiet:
        print(onset_summary(table), flush=True)
    found = table.dropna(subset=["onset_density"])
    if len(found) < len(table):
        raise WadsimError("some realizations carry no load by the onset scan's end "
                          f"(see {study / 'onset' / 'onset.csv'}): no common rho0")
    return base.with_onset(combined_onset(found)["max"])


def tasks(base: Scene, realizations: int, study: Path, same_final_density: bool = False,
          cases: list[str] | None = None):
    """(run folder, scene) of every run of ``cases`` (folder names of :data:`CASES`; all by
    default). With ``same_final_density`` every case ends at the first case's ρ_max (the
    2·ρ0 case then has half the compaction ratio)."""
    rho0 = base.generation.reference_density
    onset_ratio = base.generation.reference_over_onset
    ratio = base.protocol.compaction_ratio
    for name, reference, factor in CASES:
        if cases is not None and name not in cases:
            continue
        # ρ0 stays a multiple of the onset where it was one (build.json records it).
        reference_key = f"reference_density={rho0 * factor!r}" if onset_ratio is None \
            else f"reference_over_onset={onset_ratio * factor!r}"
        for seed in seeds(realizations):
            scene = base.with_settings([f'reference="{reference}"', reference_key,
                                        f"seed={seed}"]
                                       + ([f"compaction_ratio={ratio / factor!r}"]
                                          if same_final_density else []))
            yield study / name / f"seed{seed}", scene


def shared_reference(study: Path, out: Path) -> Path | None:
    """The run whose frames up to ρ0 the run ``out`` can take (``--share-reference``): the
    unrelaxed run of its seed for a relaxed run at ρ0 (they part only after ρ0, which
    :meth:`~wadsim.rundir.RunDir.take_reference` checks); None for the other cases."""
    if out.parent.name != "relaxed_rho0":
        return None
    return study / "unrelaxed_rho0" / out.name


def wait_for_reference(source: Path, out: Path, poll_s: float = 60.0,
                       quiet: bool = False) -> None:
    """Wait while ``source`` is running towards its reference; a run that needs no
    reference from it (it has one, or is complete) does not wait."""
    here, there = RunDir(out), RunDir(source)
    if here.is_built() and (here.is_complete() or here.reference_source() is not None):
        return
    told = False
    while not (there.is_built() and there.has_reference()):
        if not there.in_use():
            raise WadsimError(f"{source} has not recorded its reference and is not "
                              f"running: run its task first (--share-reference)")
        if not quiet and not told:
            print(f"{out}: waiting for {source} to record its reference", flush=True)
            told = True
        time.sleep(poll_s)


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
        base = base_scene(args.preset, args.set, args.realizations, args.output,
                          quiet=args.quiet)
        if args.onset_only:
            return 0
        todo = list(tasks(base, args.realizations, args.output, args.same_final_density,
                          args.cases))
        if args.task is not None:
            wrong = [k for k in args.task if not 0 <= k < len(todo)]
            if wrong:
                raise WadsimError(f"--task must be in [0, {len(todo) - 1}], got {wrong[0]}")
            todo = [todo[k] for k in args.task]
        for out, scene in todo:
            if not args.report_only:
                source = shared_reference(args.output, out) if args.share_reference \
                    else None
                if source is not None:
                    wait_for_reference(source, out, quiet=args.quiet)
                start = time.monotonic()
                run(out, scene, lmp_command=args.lmp, quiet=args.quiet,
                    reference_from=source)
                print(f"{out}: done ({time.monotonic() - start:.0f} s)", flush=True)
            if args.archive is not None:
                kept = args.archive / out.relative_to(args.output)
                archive_run(out, kept)
                print(f"{out}: tables kept in {kept}", flush=True)
        if args.task is None:
            report([out for out, _ in todo], args.output / "report",
                   include_unsettled=args.include_unsettled,
                   load_bearing_only=args.load_bearing_only)
            print((args.output / "report" / SUMMARY_TXT).read_text(), end="")
    except WadsimError as exc:
        print(f"reproduce_paper: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
