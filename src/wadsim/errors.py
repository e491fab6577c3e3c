"""Exception hierarchy of wadsim.

Every error that wadsim raises on purpose derives from :class:`WadsimError`, so callers
(and the command line) can tell a user's mistake or a failed simulation from a bug.
"""

from __future__ import annotations

from pathlib import Path


class WadsimError(Exception):
    """Base class of all errors raised by wadsim."""


class InputError(WadsimError, ValueError):
    """A parameter is missing, of the wrong type or outside its allowed range."""


class DependencyError(WadsimError, ImportError):
    """A required package (lammps, mpich, ...) is missing or cannot be loaded."""


class FileFormatError(WadsimError):
    """A file wadsim should read is missing, truncated or not in the expected format."""


class PlacementError(WadsimError):
    """The generator could not place the requested fibre length under its constraints."""


class LammpsRunError(WadsimError):
    """A LAMMPS run failed, blew up or produced non-finite output.

    Attributes
    ----------
    error_line : str or None
        The ``ERROR:`` line LAMMPS printed, when there was one.
    log_path : Path or None
        The LAMMPS log (or captured screen output) of the failed run.
    step : int or None
        The last timestep known to have completed, when known.
    """

    def __init__(self, message: str, *, error_line: str | None = None,
                 log_path: Path | None = None, step: int | None = None):
        super().__init__(message)
        self.error_line = error_line
        self.log_path = log_path
        self.step = step


class RunInterrupted(WadsimError):
    """A run was stopped on request (Ctrl-C or SIGTERM) after writing a restart file.

    Attributes
    ----------
    restart_path : Path or None
        Restart file the deck wrote when it stopped; ``None`` if LAMMPS had to be killed
        before it could write one.
    """

    def __init__(self, message: str, *, restart_path: Path | None = None):
        super().__init__(message)
        self.restart_path = restart_path


class ConsistencyError(WadsimError):
    """Two independent computations of the same quantity disagree (e.g. contact forces
    recomputed from a snapshot against the forces LAMMPS dumped for it)."""


class PhysicsWarning(UserWarning):
    """A result that is computed correctly but is not what its name promises: frames that
    did not settle (not quasi-static), a reference state that bears no load."""


def warn_physics(message: str) -> None:
    """Warn a :class:`PhysicsWarning` at the caller's line outside wadsim (the script or
    notebook cell that asked), not at the package's line that noticed."""
    import sys
    import warnings
    from pathlib import Path

    here = Path(__file__).resolve().parent
    level, frame = 2, sys._getframe(1)     # stacklevel 2 is warn_physics's caller
    while frame is not None and Path(frame.f_code.co_filename).resolve().is_relative_to(here):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, PhysicsWarning, stacklevel=level)


class FolderInUseError(InputError):
    """Another process holds the run folder (its lock file names the process)."""
