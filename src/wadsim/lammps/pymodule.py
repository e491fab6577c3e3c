"""``python -m wadsim.lammps.pymodule -in DECK -log LOG [--parent PID]``: an ``lmp`` made of
the LAMMPS Python module, for the runner's ``python`` backend.

It runs in the run folder as its own process (the runner starts it there), so nothing
changes the working directory of the process that asked for the run. With ``--parent``
it dies with that process (Linux ``PR_SET_PDEATHSIG``): a killed ``wadsim run`` leaves no
LAMMPS behind that would go on writing into a folder about to be resumed.

Exit status: 0 done; 1 LAMMPS stopped with an error (its ``ERROR`` line is in the log and
on stderr); :data:`DEPENDENCY_EXIT` the LAMMPS module cannot load.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import signal
import sys

from ..errors import DependencyError
from .env import import_lammps

_PR_SET_PDEATHSIG = 1
DEPENDENCY_EXIT = 2


def _die_with(parent: int) -> None:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):   # not Linux: the runner's own kill is all there is
        return
    if os.getppid() != parent:          # the parent died before prctl took effect
        sys.exit(1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m wadsim.lammps.pymodule")
    parser.add_argument("-in", dest="deck", required=True)
    parser.add_argument("-log", dest="log", required=True)
    parser.add_argument("--parent", type=int)
    args = parser.parse_args(argv)
    if args.parent is not None:
        _die_with(args.parent)
    try:
        lammps = import_lammps()
    except DependencyError as exc:
        print(f"wadsim: {exc}", file=sys.stderr)
        return DEPENDENCY_EXIT
    try:
        with lammps.lammps(cmdargs=["-log", args.log, "-nocite"]) as lmp:
            lmp.file(args.deck)
    # LAMMPS reports every error of the deck as a plain Exception carrying its message.
    except Exception as exc:  # noqa: BLE001
        message = str(exc).strip()
        print(message if message.startswith("ERROR") else f"ERROR: {message}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
