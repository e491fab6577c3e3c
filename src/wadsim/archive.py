"""``wadsim archive``: keep a finished run as the tables a report reads.

A run folder holds gigabytes of snapshots and restarts; what a study needs to be reported
again, by anyone, is a few tables: the resolved scene, the build record, the frames table,
the analysis' results and thresholds, its segments and crossings (compressed), the
contacts snapshots of ρ0, a middle frame and the last (compressed), the relaxed
reference's resets where there are any, the record of the run a reference was taken from
where it was, and the density profile of each frame between the punches (computed here
from the atoms snapshots, which the archive leaves behind). :func:`archive_run` copies
them into a folder of their own, all at once or not at all; ``wadsim report`` reads that folder as it
reads the run (:meth:`wadsim.rundir.RunDir.check_inputs` with ``archived``).
"""

from __future__ import annotations

import gzip
import logging
import os
from pathlib import Path

import pandas as pd

from . import layout
from .analysis.profile import profile_table
from .errors import InputError
from .fileio import atomic_write_set
from .lammps.dumps import read_atoms_dump
from .rundir import (BUILD_FILE, FRAMES_CSV, REFERENCE_SOURCE_FILE, RESETS_CSV,
                     RESULTS_CSV, SCENE_FILE, SEGMENTS_CSV, THRESHOLDS_CSV, RunDir)

log = logging.getLogger(__name__)

#: The tables every archive holds: what ``wadsim report`` reads, and what identifies the run.
ARCHIVED_TABLES = (SCENE_FILE, BUILD_FILE, FRAMES_CSV, RESULTS_CSV, THRESHOLDS_CSV)
#: The analysis' per-segment and per-crossing tables, kept gzip-compressed (a fifth to a
#: seventh of their size): the crossings are what an independent check recomputes l_c
#: from (the load-bearing crossings' contour positions along each fibre).
COMPRESSED_TABLES = {SEGMENTS_CSV: layout.SEGMENTS_GZ.name,
                     layout.CROSSINGS.name: layout.CROSSINGS_GZ.name}
#: Files a run writes only in some scenes: a relaxed reference's resets, and the record of
#: a reference taken from another run (which run it was).
OPTIONAL_TABLES = (RESETS_CSV, REFERENCE_SOURCE_FILE)
#: Each frame's density profile (:func:`frame_profiles`).
PROFILE_CSV = layout.PROFILE.name
#: Slabs of the gap in the archived profile (scripts/profile_frames.py's default).
PROFILE_SLABS = 10


def frame_profiles(run: str | os.PathLike, n_slabs: int = PROFILE_SLABS) -> pd.DataFrame:
    """Each recorded frame's density in ``n_slabs`` slabs between the punches, and its
    centre of mass (:func:`wadsim.analysis.profile.profile_table`), read from the run's
    atom snapshots: whether the wad was compressed homogeneously (docs/onset.md)."""
    if isinstance(n_slabs, bool) or not isinstance(n_slabs, int) or n_slabs < 1:
        raise InputError(f"n_slabs must be an integer >= 1, got {n_slabs!r}")
    run_dir = RunDir(run)
    record, frames = run_dir.record(), run_dir.frames()
    heights = [read_atoms_dump(run_dir.snapshot("atoms", int(k))).positions[:, 2]
               for k in frames["frame"]]
    return profile_table(frames, heights, record.side, record.total_length / record.n_beads,
                         n_slabs)


def archive_run(run: str | os.PathLike, dest: str | os.PathLike) -> list[Path]:
    """Copy the tables of the complete, analysed run ``run`` into ``dest``
    (:data:`ARCHIVED_TABLES`, the :data:`OPTIONAL_TABLES` it has, and
    :data:`PROFILE_CSV`), every file renamed into place only once all are written.
    ``dest`` must be new, empty, or an archive of this very build (same build record):
    re-archiving after a new analysis replaces its tables. Returns the files written."""
    run_dir, dest = RunDir(run), Path(dest)
    if not run_dir.is_built():
        raise InputError(f"{run_dir.path} holds no build: archive a finished run folder")
    if not run_dir.is_complete():
        raise InputError(f"the run in {run_dir.path} is not complete: finish it "
                         f"(`python -m wadsim run -o {run_dir.path}`) before archiving it")
    run_dir.check_inputs()
    missing = [name for name in (*ARCHIVED_TABLES, *COMPRESSED_TABLES)
               if not (run_dir.path / name).is_file()]
    if missing:
        raise InputError(f"{run_dir.path} lacks {', '.join(missing)}: analyse it first "
                         f"(`python -m wadsim analyze {run_dir.path}`)")
    run_dir.check_tables()
    _check_destination(run_dir, dest)
    names = list(ARCHIVED_TABLES) + [n for n in OPTIONAL_TABLES
                                     if (run_dir.path / n).is_file()]
    texts: dict[Path, str | bytes] = {dest / name: (run_dir.path / name).read_text()
                                      for name in names}
    for name, packed in COMPRESSED_TABLES.items():
        texts[dest / packed] = compress((run_dir.path / name).read_bytes())
    for k in kept_snapshots(run_dir.frames()):
        texts[dest / layout.CONTACTS_DUMP_GZ(k)] = compress(
            run_dir.snapshot("contacts", k).read_bytes())
    texts[dest / PROFILE_CSV] = frame_profiles(run_dir.path).to_csv(index=False)
    written = atomic_write_set(texts, manifest=dest / layout.TABLES_MANIFEST.name)
    log.debug("archived %s in %s (%d tables)", run_dir.path, dest, len(written))
    return written


def kept_snapshots(frames: pd.DataFrame) -> list[int]:
    """The frames whose contacts snapshot an archive keeps: the reference (ρ0), the frame
    halfway from it to the last, and the last: every bead contact's pair, distance and
    force, against which the crossings table (and l_c, recomputed from its contour
    positions) can be checked; the beads' fibres come from the wad, which the archived
    scene and seed generate again bit for bit. The atoms snapshots, ten times larger,
    are left behind."""
    indices = frames["frame"].astype(int).tolist()
    stages = frames["stage"].tolist()
    start = indices[stages.index("reference")] if "reference" in stages else indices[0]
    after = [k for k in indices if k >= start]
    return sorted({after[0], after[len(after) // 2], after[-1]})


def compress(data: bytes) -> bytes:
    """gzip of ``data`` with no time stamp and no file name in its header, so that the same
    table compresses to the same bytes (and the same digest) on every machine."""
    return gzip.compress(data, compresslevel=9, mtime=0)


def _check_destination(run_dir: RunDir, dest: Path) -> None:
    if dest.resolve() == run_dir.path.resolve():
        raise InputError(f"the archive of {run_dir.path} must be another folder")
    if dest.exists() and not dest.is_dir():
        raise InputError(f"{dest} is a file: the archive needs a folder")
    if not dest.is_dir() or not any(dest.iterdir()):
        return
    record = dest / BUILD_FILE
    if not record.is_file() or record.read_text() != run_dir.record_file.read_text():
        raise InputError(f"{dest} already holds other files: archive into a new folder "
                         "(it may only replace an archive of this very build)")
