"""Run LAMMPS decks with its Python module or an ``lmp`` executable, and never hide a failure.

Both backends run LAMMPS in a child process whose working directory is the run folder
(this process's working directory never changes) and share one contract (see
:mod:`wadsim.lammps.deck`): the deck runs in its run folder,
writes its thermo to ``THERMO_FILE``, stops cleanly when ``STOP_FILE`` appears, and halts
with an error on NaN/inf. A run either returns a :class:`RunResult` whose thermo is finite,
or raises :class:`~wadsim.errors.LammpsRunError` carrying the LAMMPS ``ERROR:`` line, or
:class:`~wadsim.errors.RunInterrupted` after a requested stop.

The subprocess command comes from the ``lmp_command`` argument or the ``WADSIM_LMP``
environment variable (e.g. ``WADSIM_LMP="mpiexec -n 2 lmp"``), so any LAMMPS build and any
MPI launcher can be used.
"""

from __future__ import annotations

import errno
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
# The plain bar, in notebooks too: tqdm.auto wants ipywidgets there and warns without them.
from tqdm.std import tqdm

from ..errors import DependencyError, InputError, LammpsRunError, RunInterrupted
from .. import layout
from . import deck as deckmod
from .env import import_lammps
from .pymodule import DEPENDENCY_EXIT
from .thermo import first_nonfinite, last_step, read_thermo

LOG_FILE = layout.LOG.name
SCREEN_FILE = layout.SCREEN.name
DECK_FILE = layout.RUNNER_DECK.name
ENV_LMP = "WADSIM_LMP"

_ERROR_LINE = re.compile(r"^ERROR(?: on proc \d+)?:.*$", re.MULTILINE)
_HALT_STEP = re.compile(r"met on step (\d+)")

#: Seconds a subprocess gets to reach its next guard check and write its restart after a
#: stop request, before it is killed.
STOP_GRACE_S = 300.0


@dataclass(frozen=True)
class RunResult:
    """What a successful run left behind.

    Attributes
    ----------
    workdir : Path
        The run folder (LAMMPS' working directory).
    log_path : Path
        LAMMPS log file.
    thermo : pandas.DataFrame
        The thermo table (one row per output step, full precision); empty if the deck
        writes none and ``require_thermo`` was false.
    wall_time_s : float
        Wall-clock duration of the run [s].
    backend : str
        ``"python"`` or ``"subprocess"``.
    """

    workdir: Path
    log_path: Path
    thermo: pd.DataFrame
    wall_time_s: float
    backend: str


def _log_thermo(log_path: Path) -> pd.DataFrame:
    """The thermo output of every run in a LAMMPS log, one table (the LAMMPS package's own
    log reader; columns as LAMMPS names them, ``Step`` as ``step``); empty without any."""
    import_lammps()                      # the package needs its MPI library first
    from lammps.formats import LogFile

    if not log_path.is_file():
        return pd.DataFrame()
    runs = [pd.DataFrame(run) for run in LogFile(str(log_path)).runs]
    thermo = pd.concat(runs, ignore_index=True) if runs else pd.DataFrame()
    return thermo.rename(columns={"Step": "step"})


class _StopSignal(BaseException):
    """Raised in the main thread by the SIGTERM handler during a run."""


@contextmanager
def _stop_signals() -> Iterator[None]:
    """Turn SIGTERM into :class:`_StopSignal` while a run is active (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise _StopSignal()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class _Progress:
    """tqdm bar fed from the growing thermo file by a background thread; its total is the
    steps the caller expects (raised to the steps done if the run takes longer)."""

    def __init__(self, thermo_path: Path, total_steps: int | None, quiet: bool):
        self._path = thermo_path
        self._done = threading.Event()
        # delay: runs shorter than a few seconds show nothing; disable=None: off when
        # stderr is not a terminal.
        self._bar = tqdm(total=total_steps or None, unit="step", delay=3.0,
                         disable=True if quiet else None, dynamic_ncols=True,
                         desc="LAMMPS")
        self._first: int | None = None
        self._thread = threading.Thread(target=self._poll, daemon=True)

    def __enter__(self) -> "_Progress":
        self._thread.start()
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self._done.set()
        self._thread.join()
        self._update()
        if exc_type is None and self._bar.n:
            # The run ended: what it did was all there was (holds that settle early end
            # a run short of the estimate), so the bar ends at 100 %, not at 37 %.
            self._bar.total = self._bar.n
            self._bar.refresh()
        self._bar.close()

    @property
    def fraction(self) -> float | None:
        """Steps done over the bar's total (None without a total)."""
        return self._bar.n / self._bar.total if self._bar.total else None

    def _update(self) -> None:
        step = last_step(self._path)
        if step is None:
            return
        if self._first is None:
            self._first = step
        self._bar.n = step - self._first
        if self._bar.total and self._bar.n > self._bar.total:
            self._bar.total = self._bar.n     # an estimate the run outlasted
        self._bar.refresh()

    def _poll(self) -> None:
        while not self._done.wait(0.5):
            self._update()


def _find_error(*texts: str) -> str | None:
    """First LAMMPS ``ERROR`` line in the given texts, with its source location line."""
    for text in texts:
        match = _ERROR_LINE.search(text)
        if match:
            line = match.group(0).strip()
            rest = text[match.end():].lstrip("\n").splitlines()
            if rest and rest[0].strip().startswith("(src"):
                line = f"{line} {rest[0].strip()}"
            return line
    return None


#: How LAMMPS (through the C library's strerror) says that a write found no room.
_NO_SPACE = re.compile(r"No space left on device|Disk quota exceeded|File too large")
_NAMED_FILE = re.compile(r"file\s+['\"]?([^\s'\":]+)")
#: Less free space than this where a run failed: the disk, not the physics, stopped it.
_FULL_DISK_BYTES = 1 << 20


def _raise_if_out_of_space(workdir: Path, error_line: str, *texts: str) -> None:
    """A failed run that found its disk full is an OS error (the file and the cause, exit
    status 2), not a run that blew up: LAMMPS names ENOSPC in the ERROR line of a file it
    could not open, and a write that failed silently leaves the disk (nearly) full."""
    said = next((m for m in (_NO_SPACE.search(t) for t in (error_line, *texts)) if m), None)
    try:
        full = shutil.disk_usage(workdir).free < _FULL_DISK_BYTES
    except OSError:
        full = False
    if said is None and not full:
        return
    named = _NAMED_FILE.search(error_line)
    where = workdir / named.group(1) if named else workdir
    cause = said.group(0) if said else "No space left on device"
    raise OSError(errno.EFBIG if cause == "File too large" else
                  errno.EDQUOT if cause.startswith("Disk quota") else errno.ENOSPC,
                  f"{cause} (LAMMPS stopped: {error_line}); free space and resume with "
                  f"`python -m wadsim run -o {workdir}`", str(where))


#: Why each guard of :mod:`wadsim.lammps.deck` halts a run (``{at}``: " at step N").
_HALT_REASONS = {
    deckmod.NONFINITE_FIX: "kinetic energy or force became NaN/inf{at} (reduce the "
                           "timestep or the loading rate)",
    deckmod.OVERLAP_FORCE_FIX: "a bead was driven into another bead or a wall deeper than "
                               "a sound contact allows{at}, so fibres are passing through "
                               "each other or through a punch (reduce punch_speed or the "
                               "timestep, or raise contact_modulus_scale)",
    deckmod.OVERLAP_FIX: "two beads overlap deeper than a sound contact allows{at}, so "
                         "fibres are passing through each other (reduce punch_speed or the "
                         "timestep, or raise contact_modulus_scale)",
    deckmod.ENERGY_FIX: "the kinetic energy grew beyond the work the punch has done{at}, "
                        "so the integration is creating energy (reduce the timestep)",
    deckmod.PUNCH_FORCE_FIX: "a punch force jumped beyond what the work done on the wad can "
                             "produce{at}, so the integration is creating energy (reduce "
                             "the timestep or punch_speed)",
}


#: A guard halt with the bottom punch below this share of the top one's force, and the
#: walls' friction holding more than half of it, is a jam against the walls.
_JAM_TRANSMISSION = 0.05


def _is_guard_halt(error_line: str) -> bool:
    return any(f"fix-id {fix_id} met" in error_line
               for fix_id in (deckmod.OVERLAP_FIX, deckmod.OVERLAP_FORCE_FIX))


def _friction_jam(thermo_path: Path) -> str | None:
    """Why a run with wall friction stopped, where the walls held the wad: the lateral
    walls' friction screens the punch's load within ~L/(4·μ_wall) of it (Janssen), so the
    punch compacts the layer under it until a bead is driven into another, at the same
    punch position at any speed. None where the last thermo row does not show that."""
    try:
        last = read_thermo(thermo_path).iloc[-1]
    except (OSError, IndexError, ValueError, KeyError):
        return None
    if "S_walls_over_Ef" not in last.index:
        return None
    top, bottom, walls = (float(last[c]) for c in ("S_top_over_Ef", "S_bottom_over_Ef",
                                                   "S_walls_over_Ef"))
    if not (top > 0 and bottom < _JAM_TRANSMISSION * top and walls > 0.5 * top):
        return None
    return ("the run jammed against the walls: their friction holds the wad (the bottom "
            f"punch felt {bottom / top:.0%} of the top one's force, the lateral walls "
            f"{walls / top:.0%}), so the top punch compacted the layer under it until a "
            "bead was driven into another; a slower punch jams at the same place: lower "
            "wall_friction (docs/limits.md)")


def _explain(error_line: str) -> str:
    """A user-facing sentence for the LAMMPS errors that mean a blown-up run."""
    for fix_id, reason in _HALT_REASONS.items():
        if f"fix-id {fix_id} met" in error_line:
            step = _HALT_STEP.search(error_line)
            at = f" at step {step.group(1)}" if step else ""
            return "the run blew up: " + reason.format(at=at)
    if "on or inside fix wall surface" in error_line:
        return ("the run blew up: a bead was pushed into a wall or punch (reduce "
                "punch_speed or the timestep)")
    if "Lost atoms" in error_line:
        return ("the run blew up: atoms were lost (they flew out of the box or their "
                "coordinates became NaN; reduce the timestep or the loading rate)")
    if re.search(r"Bond atoms? .*missing", error_line):
        return ("the run blew up: bond atoms missing (a bond stretched past the "
                "communication cutoff; reduce the timestep or the loading rate)")
    return "LAMMPS stopped with an error"


def _read_text(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


class LammpsRunner(ABC):
    """Runs a deck in a run folder; subclasses provide the backend.

    Parameters
    ----------
    quiet : bool
        Never show a progress bar (it is also hidden when stderr is not a terminal).
    """

    backend: str = ""

    def __init__(self, *, quiet: bool = False):
        self.quiet = quiet

    def run(self, deck: deckmod.Deck | str | os.PathLike, workdir: str | os.PathLike, *,
            total_steps: int | None = None, require_thermo: bool | None = None,
            append_thermo: bool = False) -> RunResult:
        """Run ``deck`` (a :class:`~wadsim.lammps.deck.Deck` or any LAMMPS input file) in
        ``workdir``.

        A :class:`~wadsim.lammps.deck.Deck` is written to ``workdir/in.wadsim`` first and
        supplies ``total_steps`` for the progress bar. The thermo file of an earlier run is
        removed first, unless ``append_thermo`` (a resumed deck appends to it). The thermo
        comes from wadsim's full-precision ``THERMO_FILE`` when the deck writes one, else
        from the LAMMPS log (any input file's ``thermo`` output, columns as LAMMPS names
        them). ``require_thermo`` (default: for a :class:`Deck`) makes a missing thermo
        file an error.

        Raises
        ------
        LammpsRunError
            LAMMPS failed, lost atoms or bonds, or wrote NaN/inf thermo, or no thermo.
        RunInterrupted
            Ctrl-C or SIGTERM stopped the run; the restart it wrote is attached.
        """
        workdir = Path(workdir).resolve()
        workdir.mkdir(parents=True, exist_ok=True)
        if require_thermo is None:
            require_thermo = isinstance(deck, deckmod.Deck)
        if isinstance(deck, deckmod.Deck):
            total_steps = deck.total_steps if total_steps is None else total_steps
            deck_path = deck.write(workdir / DECK_FILE)
        else:
            deck_path = Path(deck).resolve()
            if not deck_path.is_file():
                raise InputError(f"deck file {deck_path} does not exist")
        stop_path = workdir / deckmod.STOP_FILE
        stop_path.unlink(missing_ok=True)
        thermo_path = workdir / deckmod.THERMO_FILE
        if not append_thermo:
            thermo_path.unlink(missing_ok=True)
        log_path = workdir / LOG_FILE

        start = time.monotonic()
        started_at = time.time()
        stopped = False
        with _Progress(thermo_path, total_steps, self.quiet), _stop_signals():
            try:
                failure = self._execute(deck_path, workdir, log_path, stop_path)
            except (KeyboardInterrupt, _StopSignal):
                stopped = True
                failure = None
        wall = time.monotonic() - start
        # A stop file that outlived the run is a user's request (``touch RUN/wadsim.stop``):
        # the deck saw it, wrote its restart and jumped to its end without an error.
        stopped = stopped or (failure is None and stop_path.is_file())
        stop_path.unlink(missing_ok=True)

        if stopped:
            restart = workdir / deckmod.INTERRUPT_RESTART
            fresh = restart.is_file() and restart.stat().st_mtime >= started_at - 1
            step = last_step(thermo_path)
            raise RunInterrupted(
                f"run in {workdir} stopped on request"
                + (f" after step {step}" if step is not None else "")
                + (f"; restart written to {restart}" if fresh else "; no restart written"),
                restart_path=restart if fresh else None)

        screen = _read_text(workdir / SCREEN_FILE)
        log_text = _read_text(log_path)
        error_line = _find_error(failure or "", log_text, screen)
        if failure is not None or error_line is not None:
            error_line = error_line or (failure.strip().splitlines() or [""])[-1]
            _raise_if_out_of_space(workdir, error_line, failure or "", screen)
            jam = _friction_jam(thermo_path) if _is_guard_halt(error_line) else None
            raise LammpsRunError(
                f"{jam or _explain(error_line)}: {error_line} (log: {log_path})",
                error_line=error_line, log_path=log_path, step=last_step(thermo_path))

        thermo = self._checked_thermo(thermo_path, log_path, require_thermo)
        return RunResult(workdir=workdir, log_path=log_path, thermo=thermo,
                         wall_time_s=wall, backend=self.backend)

    @staticmethod
    def _checked_thermo(thermo_path: Path, log_path: Path, required: bool) -> pd.DataFrame:
        if not thermo_path.is_file():
            if required:
                raise LammpsRunError(
                    f"LAMMPS finished but wrote no thermo file {thermo_path.name} "
                    f"(log: {log_path})", log_path=log_path)
            thermo = _log_thermo(log_path)
        else:
            thermo = read_thermo(thermo_path)
        if required and thermo.empty:
            raise LammpsRunError(f"LAMMPS finished but {thermo_path} has no rows",
                                 log_path=log_path)
        bad = first_nonfinite(thermo)
        if bad is not None:
            step, column, value = bad
            raise LammpsRunError(
                f"the run blew up: thermo column '{column}' is {value} at step {step} "
                f"(log: {log_path})", log_path=log_path, step=step)
        return thermo

    @abstractmethod
    def _execute(self, deck_path: Path, workdir: Path, log_path: Path,
                 stop_path: Path) -> str | None:
        """Run LAMMPS; return an error text on failure, ``None`` on success.

        Must let ``KeyboardInterrupt``/``_StopSignal`` propagate only after LAMMPS stopped.
        """


def _split(command: str, name: str) -> list[str]:
    """A command line split like a shell would, or one line naming what cannot be."""
    try:
        return shlex.split(command)
    except ValueError as exc:          # an unbalanced quote, say
        raise InputError(f"{name} {command!r} cannot be split like a shell command "
                         f"line ({exc}): check its quotes") from None


def default_lmp_command() -> list[str]:
    """``WADSIM_LMP`` split like a shell would, else the ``lmp`` next to this Python."""
    env = os.environ.get(ENV_LMP, "").strip()
    if env:
        return _split(env, ENV_LMP)
    beside = Path(sys.executable).parent / "lmp"
    if beside.is_file():
        return [str(beside)]
    found = shutil.which("lmp")
    if found:
        return [found]
    raise DependencyError(
        "no LAMMPS executable: install wadsim (it brings lmp) or set WADSIM_LMP, "
        "e.g. WADSIM_LMP='mpiexec -n 4 /path/to/lmp'")


#: Wads of at least this many beads run on 2 MPI ranks by default where 2 cores are there:
#: measured 1.3x (10,000 beads) and 1.7x (50,000) the atom-steps/s of one rank on the
#: project's 2-core machine (docs/benchmarks.md, scripts/bench_throughput.py); smaller wads
#: spend the time on communication.
MPI_MIN_BEADS = 10_000


def busy_cores() -> int:
    """Cores this machine's other processes keep busy: its 1-minute load average,
    rounded (0 where the system does not tell)."""
    try:
        return int(round(os.getloadavg()[0]))
    except (AttributeError, OSError):
        return 0


def default_ranks(n_beads: int, cores: int | None = None, busy: int | None = None) -> int:
    """MPI ranks for a wad of ``n_beads`` on a machine of ``cores`` (default: this one's)
    of which ``busy`` are taken by other work (default: :func:`busy_cores`): 2 from
    :data:`MPI_MIN_BEADS` on where 2 cores are free, else 1.

    Free cores, not all cores: two 2-rank runs started side by side on 2 cores put four
    busy-polling MPI ranks on two cores and ran at a third of the speed of two 1-rank runs
    (measured on the L_p = 25 d scene, 39,000 beads: 1,500 against ~4,600 steps/min each,
    docs/attribution.md)."""
    cores = (os.cpu_count() or 1) if cores is None else cores
    busy = busy_cores() if busy is None else busy
    return 2 if n_beads >= MPI_MIN_BEADS and cores - busy >= 2 else 1


def mpi_command(ranks: int) -> list[str]:
    """``mpiexec -n ranks lmp``, both beside this Python (the lammps[mpi] wheel's MPICH)."""
    here = Path(sys.executable).parent
    tools = [here / "mpiexec", here / "lmp"]
    missing = [t for t in tools if not t.is_file()]
    if missing:
        raise DependencyError(f"{missing[0]} not found: install wadsim with its lammps[mpi] "
                              "dependency, or give the command in WADSIM_LMP")
    return [str(tools[0]), "-n", str(int(ranks)), str(tools[1])]


class _ChildProcessRunner(LammpsRunner):
    """Runs LAMMPS as a child process whose working directory is the run folder, so the
    deck's relative paths land there and this process's own directory never changes.

    The child is started in its own session, so a Ctrl-C at the terminal reaches only
    Python, which then asks the deck to stop through the stop file; a second Ctrl-C, or a
    deck that does not stop within ``STOP_GRACE_S``, kills it.
    """

    @abstractmethod
    def _command(self, deck_path: Path, log_path: Path) -> list[str]:
        """The command line that runs ``deck_path`` and logs to ``log_path``."""

    #: The program as messages name it.
    name: str = "LAMMPS"

    def _failure(self, returncode: int, screen_path: Path) -> str:
        return f"{self.name} exited with status {returncode}"

    def _execute(self, deck_path, workdir, log_path, stop_path):
        args = self._command(deck_path, log_path)
        screen_path = workdir / SCREEN_FILE
        with open(screen_path, "wb") as screen:
            try:
                proc = subprocess.Popen(args, cwd=workdir, stdout=screen,
                                        stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        start_new_session=True)
            except OSError as exc:
                raise DependencyError(f"cannot start LAMMPS ({shlex.join(args)}): {exc}") \
                    from exc
            try:
                while proc.poll() is None:
                    try:
                        proc.wait(0.2)
                    except subprocess.TimeoutExpired:
                        pass
            except (KeyboardInterrupt, _StopSignal):
                stop_path.touch()
                try:
                    proc.wait(STOP_GRACE_S)
                except (KeyboardInterrupt, _StopSignal, subprocess.TimeoutExpired):
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
                raise
        return None if proc.returncode == 0 else self._failure(proc.returncode, screen_path)


class PythonModuleRunner(_ChildProcessRunner):
    """Runs the deck with the LAMMPS Python module (``python -m wadsim.lammps.pymodule``),
    in a child process that dies with this one; needs no ``lmp`` executable."""

    backend = "python"
    name = "python -m wadsim.lammps.pymodule"

    def _command(self, deck_path, log_path):
        return [sys.executable, "-m", "wadsim.lammps.pymodule", "-in", str(deck_path),
                "-log", str(log_path), "--parent", str(os.getpid())]

    def _failure(self, returncode, screen_path):
        if returncode == DEPENDENCY_EXIT:
            lines = _read_text(screen_path).strip().splitlines()
            raise DependencyError(lines[-1] if lines else "cannot load the LAMMPS module")
        return super()._failure(returncode, screen_path)


class SubprocessRunner(_ChildProcessRunner):
    """Runs ``lmp -in DECK`` (or any launcher, e.g. ``mpiexec -n 2 lmp``) as a subprocess."""

    backend = "subprocess"

    def __init__(self, lmp_command: str | list[str] | None = None, *, quiet: bool = False):
        super().__init__(quiet=quiet)
        if lmp_command is None:
            self.command = default_lmp_command()
        elif isinstance(lmp_command, str):
            self.command = _split(lmp_command, "lmp_command")
        else:
            self.command = list(lmp_command)
        if not self.command:
            raise InputError("lmp_command is empty")
        self.name = shlex.join(self.command)

    def _command(self, deck_path, log_path):
        return [*self.command, "-in", str(deck_path), "-log", str(log_path), "-nocite"]


def make_runner(backend: str | None = None, *, lmp_command: str | list[str] | None = None,
                quiet: bool = False) -> LammpsRunner:
    """The runner for ``backend`` (``"python"`` or ``"subprocess"``).

    With ``backend=None`` the subprocess backend is used when ``lmp_command`` is given or
    ``WADSIM_LMP`` is set, the Python module otherwise.
    """
    if backend is None:
        backend = "subprocess" if (lmp_command or os.environ.get(ENV_LMP)) else "python"
    if backend == "python":
        if lmp_command:
            raise InputError("lmp_command applies only to backend='subprocess'")
        return PythonModuleRunner(quiet=quiet)
    if backend == "subprocess":
        return SubprocessRunner(lmp_command, quiet=quiet)
    raise InputError(f"backend must be 'python' or 'subprocess', got {backend!r}")


def run_deck(deck: deckmod.Deck | str | os.PathLike, workdir: str | os.PathLike, *,
             backend: str | None = None, lmp_command: str | list[str] | None = None,
             quiet: bool = False, total_steps: int | None = None,
             require_thermo: bool | None = None, append_thermo: bool = False) -> RunResult:
    """Run ``deck`` in ``workdir`` with the chosen backend; see :meth:`LammpsRunner.run`."""
    runner = make_runner(backend, lmp_command=lmp_command, quiet=quiet)
    return runner.run(deck, workdir, total_steps=total_steps, require_thermo=require_thermo,
                      append_thermo=append_thermo)
