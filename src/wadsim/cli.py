"""Command line: ``python -m wadsim SUBCOMMAND``.

Exit codes: 0 success; 1 a required LAMMPS feature is missing; 2 bad input or a missing
dependency; 3 a LAMMPS run failed; 130 interrupted. User errors print one line, no traceback.
"""

from __future__ import annotations

import argparse
import os
import sys

from .errors import (DependencyError, FileFormatError, InputError, LammpsRunError,
                     RunInterrupted, WadsimError)

EXIT_OK, EXIT_MISSING, EXIT_BAD_INPUT, EXIT_RUN_FAILED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def _cmd_info(args: argparse.Namespace) -> int:
    from .doctor import info
    from .runner import ENV_LMP

    external = args.external or bool(os.environ.get(ENV_LMP))
    text, ok = info(external=external)
    print(text)
    if not ok:
        print("wadsim: some required LAMMPS styles are missing (see above)", file=sys.stderr)
    return EXIT_OK if ok else EXIT_MISSING


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m wadsim", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="versions, and a check of every LAMMPS style wadsim needs")
    info.add_argument("--external", action="store_true",
                      help="check the lmp executable (WADSIM_LMP or lmp) instead of the "
                           "Python module; implied when WADSIM_LMP is set")
    info.set_defaults(func=_cmd_info)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (InputError, FileFormatError, DependencyError) as exc:
        print(f"wadsim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except LammpsRunError as exc:
        print(f"wadsim: run failed: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except RunInterrupted as exc:
        print(f"wadsim: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except WadsimError as exc:
        print(f"wadsim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
