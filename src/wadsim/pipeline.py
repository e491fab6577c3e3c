"""Run a built compression in LAMMPS, resuming a killed run, and tabulate its frames.

Idempotent: a folder whose frames are complete is not run again (signac-flow style: what
exists on disk decides what runs), and a run that was killed resumes from the checkpoint
of its last recorded frame (:meth:`wadsim.rundir.RunDir.resume_point`), with every later
output of the killed run removed first, so that the folder never mixes frames of two runs.
A scene whose ρ0 follows an onset it does not give runs in two stages here: the onset
scan that :func:`wadsim.builder.build_scene` built, then the compression it builds from
the onset read off that scan (``build`` itself never runs LAMMPS). The analysis of the
frames is the next stage (:mod:`wadsim.analysis`); :func:`wadsim.run` chains both.
"""

from __future__ import annotations

import logging
import os

import pandas as pd

from .builder import OnsetPending, build, build_scene, pending_scene, resume_deck, \
    scan_onset_of
from .errors import FileFormatError, InputError, RunInterrupted, warn_physics
from .fibres.wad import Wad
from .fileio import atomic_write_text
from .lammps.runner import (ENV_LMP, MPI_MIN_BEADS, busy_cores, default_ranks, mpi_command,
                            run_deck)
from .protocol.frames import physics_warnings
from .protocol.onset import Onset
from .rundir import FRAMES_CSV, RESETS_CSV, RunDir
from .validation import check_int
from .scene import Scene

log = logging.getLogger(__name__)


def run_compression(out: str | os.PathLike, scene: Scene | None = None, *,
                    backend: str | None = None, lmp_command: str | None = None,
                    ranks: int | None = None, quiet: bool = False,
                    warn: bool = True,
                    reference_from: str | os.PathLike | None = None) -> pd.DataFrame:
    """Build ``scene`` into ``out`` unless already built, run it unless complete, write the
    frames table ``out/frames.csv`` and return it.

    ``reference_from``: a run of the same wad that reaches ρ0 with the same commands (the
    unrelaxed run beside a relaxed one): a run not yet started here takes its frames up to
    the reference from it and goes on from there
    (:meth:`~wadsim.rundir.RunDir.take_reference`); one that took them before resumes.
    Ignored by a complete run.

    ``ranks``: MPI ranks (``mpiexec -n ranks`` with the ``lmp`` beside this Python).
    ``None`` chooses :func:`~wadsim.lammps.runner.default_ranks` where no backend,
    ``lmp_command`` or ``WADSIM_LMP`` says how to run LAMMPS, and one rank otherwise.

    With ``warn``, frames that are not quasi-static and a reference state that bears no
    load are reported as :class:`~wadsim.errors.PhysicsWarning`.
    """
    run_dir = RunDir(out)
    with run_dir.lock("wadsim run"):
        return _run_locked(run_dir, scene, backend=backend, lmp_command=lmp_command,
                           ranks=ranks, quiet=quiet, warn=warn,
                           reference_from=reference_from)


def _launch(backend, lmp_command, ranks: int | None, n_beads: int):
    """The backend and command to run LAMMPS with, given the caller's choices."""
    chosen = backend is not None or lmp_command is not None or os.environ.get(ENV_LMP)
    if ranks is None:
        ranks = 1 if chosen else default_ranks(n_beads)
        if ranks > 1:
            log.info("running on %d MPI ranks (faster from %s beads on this machine's "
                     "cores; --ranks 1 runs on one)", ranks, f"{n_beads:,}")
        elif not chosen and n_beads >= MPI_MIN_BEADS:
            log.info("running on one MPI rank: other processes keep %d of the %d cores "
                     "busy (--ranks 2 overrides)", busy_cores(), os.cpu_count() or 1)
    ranks = check_int("ranks", ranks, 1, 1024)
    if ranks == 1:
        return backend, lmp_command
    if backend == "python" or lmp_command is not None:
        raise InputError("ranks > 1 runs the lmp beside this Python under its mpiexec; "
                         "for another LAMMPS or launcher give lmp_command (or WADSIM_LMP) "
                         "instead of ranks")
    return "subprocess", mpi_command(ranks)


def _run_locked(run_dir: RunDir, scene: Scene | None, *, backend, lmp_command, ranks,
                quiet, warn, reference_from=None) -> pd.DataFrame:
    out = run_dir.path
    if run_dir.is_built():
        run_dir.check_inputs()
        # A scene whose onset build measured is the one it was given with that onset.
        if scene is not None and run_dir.scene() != scene and \
                (scene.resolved or run_dir.scene().without_onset() != scene):
            raise InputError(f"{out} already holds a different scene; choose another output "
                             "folder, or start over with `python -m wadsim build ... --force`")
    else:
        scene = scene if scene is not None else pending_scene(run_dir)
        if scene is None:
            raise InputError(f"{out} holds no build: give a scene file or --preset (e.g. "
                             f"`python -m wadsim run --preset smoke -o {out}`)")
        if isinstance(build_scene(scene, out), OnsetPending):
            # The onset stage: the scan of this very wad, then the compression built
            # from the onset read off it.
            log.info("rho0 is %g x the load-bearing onset, which the scene does not give: "
                     "measuring it by a compaction of this wad in %s",
                     scene.generation.reference_over_onset, run_dir.onset_dir)
            run_compression(run_dir.onset_dir, scene.onset_scan(), backend=backend,
                            lmp_command=lmp_command, ranks=ranks, quiet=quiet, warn=False)
            build_scene(scene, out)
    record = run_dir.record()
    if not run_dir.is_complete():
        if reference_from is not None:
            _take_reference(run_dir, RunDir(reference_from))
        log.info(record.summary())
        after = run_dir.resume_point()
        if after is None:
            deck, steps = run_dir.deck, record.total_steps
        else:
            run_dir.roll_back(after)
            text, steps = resume_deck(run_dir, after)
            deck = atomic_write_text(run_dir.resume_deck, text)
            log.info("resuming %s from the checkpoint of frame %d", out, after)
        # The bar counts to the expected steps (holds end once frames settle), not to the
        # upper bound every hold would take.
        expected = round(steps * record.expected_steps / max(record.total_steps, 1))
        backend, lmp_command = _launch(backend, lmp_command, ranks, record.n_beads)
        try:
            run_deck(deck, run_dir.path, backend=backend, lmp_command=lmp_command,
                     quiet=quiet, total_steps=expected, append_thermo=after is not None)
        except RunInterrupted as exc:
            if run_dir.is_complete():  # the stop came after the last frame was recorded
                return _finish(run_dir, warn)
            raise RunInterrupted(f"{exc}; `python -m wadsim run -o {out}` resumes it from "
                                 "its last recorded frame",
                                 restart_path=exc.restart_path) from exc
        if not run_dir.is_complete():
            raise FileFormatError(f"the run in {out} ended without recording all "
                                  f"{record.n_records} frames")
    return _finish(run_dir, warn)


def _take_reference(run_dir: RunDir, source: RunDir) -> None:
    """Seed ``run_dir`` with ``source``'s frames up to ρ0, unless it was seeded from that
    run before (then it resumes)."""
    taken = run_dir.reference_source_path()
    if taken is not None:
        if taken != source.path.resolve():
            raise InputError(f"{run_dir.path} took its reference from {taken}, "
                             f"not from {source.path}")
        return
    if not source.is_built():
        raise InputError(f"reference_from: {source.path} holds no build")
    source.check_inputs()
    last = run_dir.take_reference(source)
    log.info("frames 0-%d (up to the reference) taken from %s", last, source.path)


def _finish(run_dir: RunDir, warn: bool) -> pd.DataFrame:
    """The frames table of a complete run, written beside it with its resets."""
    table = run_dir.frames()
    run_dir.write_table(FRAMES_CSV, table)
    resets = run_dir.resets()
    if resets is not None:
        run_dir.write_table(RESETS_CSV, resets)
    if warn:
        for message in physics_warnings(table):
            warn_physics(message)
    return table


def scan_onset(scene: Scene, out: str | os.PathLike, wad: Wad | None = None, *,
               max_density: float | None = None, min_density: float | None = None,
               backend: str | None = None, lmp_command: str | None = None,
               ranks: int | None = None, quiet: bool = True) -> Onset | None:
    """Run ``scene``'s onset scan (:meth:`~wadsim.scene.Scene.onset_scan`, from
    ``min_density`` and up to ``max_density`` if given) in the run folder ``out``, on ``wad`` if given (else on
    the wad the scene generates; a complete scan there is read, not run again), and
    return its onset, or None when the wad is not load-bearing at the scan's densest
    frame."""
    scan = scene.onset_scan(max_density, min_density)
    run_dir = RunDir(out)
    if not run_dir.is_built():
        build(scan, out, wad=wad)
    run_compression(out, scan, backend=backend, lmp_command=lmp_command, ranks=ranks,
                    quiet=quiet, warn=False)
    return scan_onset_of(run_dir)
