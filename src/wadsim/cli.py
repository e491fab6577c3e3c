"""Command line: ``python -m wadsim SUBCOMMAND``.

User errors print one line, no traceback, and exit with one of :data:`EXIT_CODES`
(docs/cli.md is rendered from this parser by :func:`reference_markdown`).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import warnings
from pathlib import Path

from . import __version__, layout
from .errors import (ConsistencyError, DependencyError, FileFormatError, InputError,
                     LammpsRunError, PhysicsWarning, RunInterrupted, WadsimError)

EXIT_OK, EXIT_MISSING, EXIT_BAD_INPUT, EXIT_RUN_FAILED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def _cmd_info(args: argparse.Namespace) -> int:
    from .lammps.doctor import info
    from .lammps.runner import ENV_LMP

    external = args.external or bool(os.environ.get(ENV_LMP))
    text, ok = info(external=external, verbose=args.verbose)
    if args.quiet:          # the verdict, and only the styles that are missing
        lammps, *styles = text.splitlines()[2:]
        missing = [line for line in styles if line.endswith("MISSING")]
        text = "\n".join([lammps + (" with every required style" if ok else ""), *missing])
    print(text)
    if not ok:
        print("wadsim: some required LAMMPS styles are missing (see above)", file=sys.stderr)
    return EXIT_OK if ok else EXIT_MISSING


def _cmd_verify(args: argparse.Namespace) -> int:
    from .fileio import atomic_write_text
    from .verify import SCENES, run_verification

    from .model.calibration import check_bead_spacing

    unknown = [s for s in args.scenes or [] if s not in SCENES]
    if unknown:
        raise InputError(f"unknown scene(s) {unknown}; choose from {sorted(SCENES)}")
    for b in args.bead_spacing:              # all of them before the first run
        check_bead_spacing(b)
    table = run_verification(bead_spacings=args.bead_spacing, scenes=args.scenes,
                             workdir=args.workdir)
    shown = table.assign(passed=table["passed"].map({True: "yes", False: "NO", None: "-"}))
    print(shown.drop(columns=["as_expected"]).to_string(
        index=False, float_format=lambda v: f"{v:.5g}"))
    atomic_write_text(args.output, table.to_csv(index=False))
    bad = table[~table["as_expected"]]
    print(f"\n{len(table)} checks, {len(bad)} not as expected; table written to {args.output}")
    return EXIT_OK if bad.empty else EXIT_MISSING


def _file_of(exc: BaseException) -> str | None:
    """The path a decoding error came from, where a frame of its traceback holds one."""
    tb, found = exc.__traceback__, None
    while tb is not None:
        for value in tb.tb_frame.f_locals.values():
            if isinstance(value, Path) and value.is_file():
                found = str(value)
        tb = tb.tb_next
    return found


def _scene_from_args(args: argparse.Namespace):
    from .scene import Scene

    # A scene file over a preset: the preset first, the file's keys win (as --set's do).
    base = Scene.preset(args.preset) if args.preset else None
    scene = Scene.load(args.scene, base=base) if args.scene else base or Scene()
    return scene.with_settings(args.set or [])


def _cmd_build(args: argparse.Namespace) -> int:
    from .builder import OnsetPending, build_scene

    record = build_scene(_scene_from_args(args), args.output, force=args.force)
    if isinstance(record, OnsetPending):
        if not args.quiet:
            print(record.summary())
        print(f"wrote the onset scan to {record.scan_dir}; `python -m wadsim run -o "
              f"{args.output}` runs it, then the compression it sets rho0 for (by hand: cd "
              f"{record.scan_dir} && lmp -in {layout.DECK.name}, then this build again)")
        return EXIT_OK
    if not args.quiet:
        print(record.summary())
    if args.verbose:
        print(_schedule_table(record.frames))
    deck = layout.DECK.name
    print(f"wrote {args.output}/{deck}; run it with: cd {args.output} && lmp -in {deck}")
    return EXIT_OK


def _cmd_run(args: argparse.Namespace) -> int:
    from .api import run

    given = args.scene or args.preset or args.set
    table = run(args.output, _scene_from_args(args) if given else None,
                backend=args.backend, ranks=args.ranks, quiet=args.quiet,
                reference_from=args.reference_from)
    _print_results(table, args)
    print(f"frames table written to {args.output}/{layout.FRAMES_TABLE.name}, results to "
          f"{args.output}/{layout.RESULTS.name}")
    return EXIT_OK


def _schedule_table(frames) -> str:
    """The frame schedule a build wrote: what ``-v`` adds to build's summary."""
    import pandas as pd

    rows = [{"frame": f.index, "stage": f.stage, "drive": f.drive, "rho_d2": f.density,
             "gap_over_d": f.gap, "ramp_steps": f.ramp_steps, "hold_steps_cap": f.hold_steps}
            for f in frames]
    return pd.DataFrame(rows).to_string(index=False, float_format=lambda v: f"{v:.4g}")


def _print_results(table, args: argparse.Namespace) -> None:
    """The results table: its main columns, every column with ``-v``, none with ``-q``."""
    if args.quiet:
        return
    if args.verbose:
        print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
        return
    columns = ["frame", "stage", "rho_d2", "S_top_over_Ef", "S_bottom_over_Ef", "settled",
               "hold_end", "n_load_contacts", "lc_over_d", "n_geom_contacts",
               "lc_geom_over_d"]
    # With a protocol check, its uncertainty beside the values it belongs to.
    for column, after in (("S_protocol_uncertainty_over_Ef", "S_bottom_over_Ef"),
                          ("lc_protocol_uncertainty_over_d", "lc_over_d")):
        if column in table and table[column].notna().any():
            columns.insert(columns.index(after) + 1, column)
    shown = table[[c for c in columns if c in table]]
    print(shown.to_string(index=False, float_format=lambda v: f"{v:.4g}"))


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .analysis import DEFAULT_FLOOR_FRACTION, DEFAULT_THRESHOLD, analyze

    table = analyze(args.output,
                    threshold=DEFAULT_THRESHOLD if args.threshold is None else args.threshold,
                    floor_fraction=DEFAULT_FLOOR_FRACTION if args.floor_fraction is None
                    else args.floor_fraction,
                    verbose=not args.quiet and sys.stderr.isatty(),
                    distributions=args.distributions)
    _print_results(table, args)
    beside = [layout.SEGMENTS, layout.CROSSINGS, layout.THRESHOLDS] + \
        ([layout.NONAFFINITY] if args.distributions else [])
    print(f"results written to {args.output}/{layout.RESULTS.name} "
          f"({', '.join(e.name for e in beside)} beside it)")
    return EXIT_OK


def _cmd_onset(args: argparse.Namespace) -> int:
    from .onset import ONSET_CSV, measure_onset, onset_summary

    table = measure_onset(_scene_from_args(args), args.output, seeds=args.seeds,
                          max_density=args.max_density, min_density=args.min_density,
                          ranks=args.ranks, quiet=args.quiet)
    if not args.quiet:
        print(table.drop(columns=["run"]).to_string(index=False,
                                                     float_format=lambda v: f"{v:.4g}"))
        print(onset_summary(table))
    print(f"onset table written to {args.output}/{ONSET_CSV}, the scans beside it")
    return EXIT_OK


def _cmd_report(args: argparse.Namespace) -> int:
    from .study.report import CYCLES_CSV, SUMMARY_TXT, report

    ranges = [tuple(r) for r in args.experiment_range or []]
    report(args.runs, args.output, experiment=args.experiment, experiment_ranges=ranges,
           include_unsettled=args.include_unsettled, load_bearing_only=args.load_bearing_only)
    if not args.quiet:
        print((Path(args.output) / SUMMARY_TXT).read_text(), end="")
    cycles = ", the cycles (cycles.csv)" if (Path(args.output) / CYCLES_CSV).is_file() else ""
    print(f"fits, figures{cycles} and the runs used (runs.csv) written to {args.output}")
    return EXIT_OK


def _cmd_study(args: argparse.Namespace) -> int:
    from .study.study import STUDY_FILE, Study

    if args.action == "init":
        if not args.declaration:
            raise InputError("study init needs --file STUDY.toml, the study's declaration")
        study = Study.load(args.declaration).create(args.folder)
        print(f"study of {len(study.cases)} cases x {len(study.seeds)} seeds in "
              f"{args.folder} ({STUDY_FILE}, a signac project, a job per task); "
              f"`python -m wadsim study run {args.folder}` runs it here, `study submit` on "
              "a cluster")
        return EXIT_OK
    study = Study.load(args.folder)
    if args.action == "status":
        table = study.status()
        if not args.quiet:
            print(table.to_string(index=False))
        counts = table["state"].value_counts()
        print(", ".join(f"{counts[s]} {s}" for s in counts.index))
        return EXIT_OK
    if args.action == "onset":
        onset = study.measure_onset(quiet=args.quiet)
        print(f"shared onset {onset:.4g} (the largest of the seeds', {study.onset_folder}); "
              "every task's scene now carries it")
        return EXIT_OK
    if args.action == "run":
        chosen = [t for t in study.tasks()
                  if (args.case is None or t.case == args.case)
                  and (args.seed is None or t.seed == args.seed)]
        if not chosen:
            raise InputError(f"no task has case {args.case!r} and seed {args.seed!r}")
        for task in study.run(chosen, quiet=args.quiet):
            print(f"task {task.case} seed {task.seed}: {task.state()} ({task.run_dir.path})")
        return EXIT_OK
    if args.action == "submit":
        from .study.flow import submit

        text = submit(args.folder, scheduler=args.scheduler, pretend=args.pretend)
        print(text, end="")
        return EXIT_OK
    if not args.output:
        raise InputError("study report needs -o OUT, the folder for its fits and figures")
    study.report(args.output, include_unsettled=args.include_unsettled)
    print(f"report of the study's done tasks written to {args.output}")
    return EXIT_OK


def _cmd_archive(args: argparse.Namespace) -> int:
    from .archive import archive_run

    written = archive_run(args.run, args.output)
    print(f"{args.run} kept as {len(written)} tables in {args.output} "
          f"({', '.join(p.name for p in written)}); `python -m wadsim report` reads it")
    return EXIT_OK


def _add_scene_arguments(parser: argparse.ArgumentParser) -> None:
    from .presets import PRESETS

    parser.add_argument("scene", nargs="?", help="scene file (TOML)")
    parser.add_argument("--preset", help=", ".join(PRESETS))
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override a scene key (repeatable), e.g. --set persistence_length=20")
    parser.add_argument("-o", "--output", required=True, help="output folder")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m wadsim",
        description="Build, run and analyse the compression of a wad of crimped fibres.",
        epilog="exit codes: " + "; ".join(f"{code} {meaning.split(':')[0].split(' (')[0]}"
                                          for code, meaning in EXIT_CODES)
               + ". Every subcommand's options: python -m wadsim SUBCOMMAND --help; all "
                 "of them in docs/cli.md.")
    parser.add_argument("--version", action="version", version=f"wadsim {__version__}")
    # -q/-v on every subcommand: quiet hides progress bars and the log, verbose shows more.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true",
                        help="no progress bars, summaries or tables: only where the output "
                             "went, warnings and errors")
    common.add_argument("-v", "--verbose", action="store_true",
                        help="more detail: build's frame schedule, every column of a "
                             "results table, info's package versions, debug log lines")
    sub = parser.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", parents=[common],
                          help="versions, and a check of every LAMMPS style wadsim needs")
    info.add_argument("--external", action="store_true",
                      help="check the lmp executable (WADSIM_LMP or lmp) instead of the "
                           "Python module; implied when WADSIM_LMP is set")
    info.set_defaults(func=_cmd_info)
    verify = sub.add_parser("verify", parents=[common],
                            help="run the fibre-model verification scenes against "
                            "beam theory and Hertz contact")
    verify.add_argument("--bead-spacing", type=float, nargs="+", default=[0.5, 1.0],
                        help="bead spacings b/d to verify (default: 0.5 1.0)")
    verify.add_argument("--scenes", nargs="+", help="run only these scenes")
    verify.add_argument("-o", "--output", default="verification.csv",
                        help="CSV file for the table (default: verification.csv)")
    verify.add_argument("--workdir", help="keep the LAMMPS runs in this folder")
    verify.set_defaults(func=_cmd_verify)
    build = sub.add_parser("build", parents=[common],
                           help="generate a wad and write the LAMMPS inputs of its "
                                f"compression run (then: cd OUT && lmp -in "
                                f"{layout.DECK.name})")
    _add_scene_arguments(build)
    build.add_argument("--force", action="store_true",
                       help="the folder holds a run: remove that run's files and build anew")
    build.set_defaults(func=_cmd_build)
    run = sub.add_parser("run", parents=[common],
                         help="build (if needed) and run a compression; skips a complete run")
    _add_scene_arguments(run)
    run.add_argument("--backend", choices=["python", "subprocess"],
                     help="LAMMPS through its Python module (default) or as an "
                          "lmp/WADSIM_LMP subprocess")
    run.add_argument("--ranks", type=int,
                     help="MPI ranks (mpiexec -n RANKS lmp); default: 2 for wads of "
                          "10,000 beads or more where 2 cores are there, else 1")
    run.add_argument("--reference-from", metavar="RUN",
                     help="take the frames up to rho0 from RUN, a run of the same wad that "
                          "reaches rho0 with the same commands (a relaxed run from the "
                          "unrelaxed one), instead of compacting the wad again")
    run.set_defaults(func=_cmd_run)
    onset = sub.add_parser("onset", parents=[common],
                           help="measure the density from which the scene's wad carries "
                                "load from punch to punch (a compaction of the wad)")
    _add_scene_arguments(onset)
    onset.add_argument("--seeds", type=int, nargs="+",
                       help="realizations to measure (default: the scene's seed)")
    onset.add_argument("--ranks", type=int, help="MPI ranks, as for run")
    onset.add_argument("--max-density", type=float, metavar="RHO_D2",
                       help="end the scan at this rho·d² (default: 8x the generation "
                            "density): frames cost, and an onset expected low needs no "
                            "dense ones")
    onset.add_argument("--min-density", type=float, metavar="RHO_D2",
                       help="start the scan at this rho·d² (default: 1.1x the generation "
                            "density), squeezing the wad there in one ramp: the frames of "
                            "a pile below the onset hold to their caps")
    onset.set_defaults(func=_cmd_onset)
    analyze = sub.add_parser("analyze", parents=[common],
                             help="load-bearing contacts, segment lengths l_c and stress of "
                                  "every frame of a complete run")
    analyze.add_argument("output", help="run folder (as given to build/run -o)")
    analyze.add_argument("--threshold", type=float,
                         help="a crossing carries load above this fraction of the frame's "
                              "mean crossing force (default 0.05)")
    analyze.add_argument("--floor-fraction", type=float,
                         help="and above this fraction of the mean crossing force of the "
                              "reference frame (default 0.01)")
    analyze.add_argument("--distributions", action="store_true",
                         help=f"also write {layout.NONAFFINITY.name}: each bead's "
                              "nonaffinity in each "
                              "frame (a row per bead and frame)")
    analyze.set_defaults(func=_cmd_analyze)
    rep = sub.add_parser("report", parents=[common],
                         help="combine runs into cases, fit l_c(rho) and S(rho) regimes, "
                              "draw Figs. 2 and 4")
    rep.add_argument("runs", nargs="+", help="run folders (realizations are grouped by scene)")
    rep.add_argument("-o", "--output", required=True, help="folder for fits.csv and figures")
    rep.add_argument("--experiment", help="CSV of measured stress: columns rho_over_rho0, S "
                                          "(and S_err)")
    rep.add_argument("--experiment-range", nargs=2, type=float, action="append",
                     metavar=("LO", "HI"), help="fit the experiment's n over this range of "
                                                "rho/rho0 (repeatable)")
    rep.add_argument("--include-unsettled", action="store_true",
                     help="also fit and draw the frames that did not settle in every "
                          "realization (drawn hollow; by default they are left out)")
    rep.add_argument("--load-bearing-only", action="store_true",
                     help="fit and draw only the frames from the density on where the bottom "
                          "punch carries at least half of the top punch's force")
    rep.set_defaults(func=_cmd_report)
    study = sub.add_parser("study", parents=[common],
                           help="a study of cases x realizations in a signac data space: "
                                "init, status, run here, submit to a cluster (signac-flow), "
                                "report")
    study.add_argument("action", choices=["init", "status", "onset", "run", "submit",
                                          "report"],
                       help="init: make FOLDER the study of --file; status: each task's "
                            "state; onset: measure the onset every task's rho0 follows, where "
                            "the base does not give it (run does it first); run: run the "
                            "tasks not done, here; submit: one cluster job per task not "
                            "done; report: fit the done tasks")
    study.add_argument("folder", help="the study's folder")
    study.add_argument("--file", dest="declaration", metavar="STUDY_TOML",
                       help="init: the study's declaration (seeds, ranks, [base], [cases.NAME])")
    study.add_argument("--case", help="run: only this case's tasks")
    study.add_argument("--seed", type=int, help="run: only this seed's tasks")
    study.add_argument("--scheduler", choices=["slurm", "pbs", "lsf"],
                       help="submit: this scheduler's template (default: the cluster's, as "
                            "signac-flow detects it)")
    study.add_argument("--pretend", action="store_true",
                       help="submit: print the job scripts, submit nothing")
    study.add_argument("-o", "--output", help="report: folder for fits.csv and figures")
    study.add_argument("--include-unsettled", action="store_true",
                       help="report: also fit the frames that did not settle")
    study.set_defaults(func=_cmd_study)
    keep = sub.add_parser("archive", parents=[common],
                          help="keep a finished, analysed run as its tables (scene, build "
                               "record, frames, results, segments, thresholds, profile): "
                               "what report needs, without snapshots or restarts")
    keep.add_argument("run", help="run folder (complete and analysed)")
    keep.add_argument("-o", "--output", required=True,
                      help="folder for the tables (new, or an archive of this build)")
    keep.set_defaults(func=_cmd_archive)
    return parser


EXIT_CODES = ((EXIT_OK, "success"),
              (EXIT_MISSING, "a check failed: a required LAMMPS style is missing, a "
                             "verification is not as expected, or the analysis disagrees with "
                             "LAMMPS' own contact forces"),
              (EXIT_BAD_INPUT, "bad input, a missing dependency, an unreadable, truncated or "
                               "changed file, a folder in use, a full disk"),
              (EXIT_RUN_FAILED, "a LAMMPS run failed (it blew up: NaN, lost atoms, fibres "
                                "passing through each other, energy from nowhere)"),
              (EXIT_INTERRUPTED, "interrupted (Ctrl-C or SIGTERM); a run resumes with "
                                 "`run -o OUT`"))


def reference_markdown() -> str:
    """Every subcommand, its arguments and the exit codes, as Markdown (docs/cli.md's),
    rendered from the parser itself so that the page cannot drift from the code."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {a.dest: a.help for a in sub._choices_actions}
    common = {"-q", "-v", "-h"}          # every subcommand's; listed once, first

    def row(action) -> str:
        flags = ", ".join(f"`{f}`" for f in action.option_strings) or f"`{action.dest}`"
        if action.metavar and action.option_strings:
            flags += f" `{action.metavar}`"
        meaning = (action.help or "").replace("|", "\\|")
        if action.choices and not isinstance(action.choices, dict):
            meaning += f" (one of {', '.join(map(str, action.choices))})"
        if action.required and action.option_strings:
            meaning += " (required)"
        return f"| {flags} | {meaning} |"

    first = next(iter(sub.choices.values()))
    lines = ["### Every subcommand", "", "| argument | meaning |", "|---|---|",
             *(row(a) for a in first._actions if set(a.option_strings) & common - {"-h"}),
             ""]
    for name, command in sub.choices.items():
        lines += [f"### `{name}`", "", f"{helps[name]}.", "", "| argument | meaning |",
                  "|---|---|"]
        for action in command._actions:
            if set(action.option_strings) & common:
                continue
            lines.append(row(action))
        lines.append("")
    lines += ["### Exit codes", "", "| code | meaning |", "|---|---|",
              *(f"| {code} | {meaning} |" for code, meaning in EXIT_CODES), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logger = logging.getLogger("wadsim")
    logger.setLevel(logging.WARNING if args.quiet else
                    logging.DEBUG if args.verbose else logging.INFO)
    if not logger.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("wadsim: %(message)s"))
        logger.addHandler(handler)
    # Warnings are a result's caveats: one line each, after the result they qualify.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PhysicsWarning)
        try:
            return _dispatch(args)
        finally:
            for w in caught:
                kind = "warning" if issubclass(w.category, PhysicsWarning) \
                    else w.category.__name__
                print(f"wadsim: {kind}: {w.message}", file=sys.stderr)


def _dispatch(args: argparse.Namespace) -> int:
    try:
        return args.func(args)
    except (InputError, FileFormatError, DependencyError) as exc:
        print(f"wadsim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ConsistencyError as exc:
        print(f"wadsim: check failed: {exc}", file=sys.stderr)
        return EXIT_MISSING
    except LammpsRunError as exc:
        print(f"wadsim: run failed: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except RunInterrupted as exc:
        print(f"wadsim: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        # Outside a LAMMPS run (which stops at its next check and says so): tables are
        # written as whole sets, so an interrupted build or analysis left none half-written.
        print("wadsim: interrupted; tables are written as whole sets, so none was left "
              "half-written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except WadsimError as exc:
        print(f"wadsim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except UnicodeDecodeError as exc:
        # The decoder does not know the file; the innermost frame that read does.
        print(f"wadsim: error: {_file_of(exc) or 'a file'} is not UTF-8 text ({exc.reason} "
              f"at byte {exc.start})", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        # A full disk, a read-only folder, -o naming a file: the cause and the file.
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"wadsim: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
