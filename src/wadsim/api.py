"""The public API, flat: ``wadsim.Scene``, ``wadsim.build``, ``wadsim.run``,
``wadsim.analyze``, ``wadsim.report``, ``wadsim.open_run`` and the errors.

Units are reduced throughout: fibre diameter d = 1 (length), fibre Young's modulus E_f = 1
(stress), fibre mass density ρ_f = 1; time in τ = d·√(ρ_f/E_f). Densities are ρ·d² (fibre
length per volume), lengths l/d, stresses S/E_f; every table names its units in its
column names (``rho_d2``, ``lc_over_d``, ``S_over_Ef``, ...).
"""

from __future__ import annotations

import os

import pandas as pd

from .analysis import DEFAULT_FLOOR_FRACTION, DEFAULT_THRESHOLD, analyze, open_run
from .builder import build_scene as build
from .pipeline import run_compression
from .scene import Scene, require_scene
from .study.report import report


def run(out: str | os.PathLike, scene: Scene | None = None, *, backend: str | None = None,
        lmp_command: str | None = None, ranks: int | None = None, quiet: bool = False,
        analyse: bool = True,
        threshold: float = DEFAULT_THRESHOLD,
        floor_fraction: float = DEFAULT_FLOOR_FRACTION,
        reference_from: str | os.PathLike | None = None) -> pd.DataFrame:
    """Build ``scene`` into the folder ``out`` unless it is built, run its compression in
    LAMMPS unless it is complete (a killed run resumes from its last recorded frame), and
    analyse every frame (:func:`analyze`, with ``threshold`` and ``floor_fraction``).

    Returns the results table (``results.csv``: one row per frame; ρ·d², S/E_f, l_c/d,
    ...), or with ``analyse=False`` the frames table (``frames.csv``). Frames that did not
    settle and a reference state that bears no load are reported as
    :class:`~wadsim.errors.PhysicsWarning`. ``backend``: ``"python"`` (the LAMMPS Python
    module, in a child process) or ``"subprocess"`` (``lmp_command``, ``WADSIM_LMP`` or the
    ``lmp`` beside this Python, e.g. under ``mpiexec``). ``ranks``: MPI ranks; by default
    2 for wads of 10,000 beads or more where 2 cores are free (measured faster), else 1.
    ``reference_from``: the run folder of the same wad's unrelaxed run (or another that
    reaches ρ0 with the same commands), whose frames up to the reference a run not yet
    started takes instead of compacting the wad again
    (:func:`~wadsim.pipeline.run_compression`).
    """
    require_scene(scene, optional=True)
    frames = run_compression(out, scene, backend=backend, lmp_command=lmp_command,
                             ranks=ranks, quiet=quiet, warn=not analyse,
                             reference_from=reference_from)
    if not analyse:
        return frames
    return analyze(out, threshold=threshold, floor_fraction=floor_fraction)


__all__ = ["Scene", "build", "run", "analyze", "open_run", "report"]
