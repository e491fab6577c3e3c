"""``wadsim archive``: keep a finished run as the tables a report reads, and the data to check it.

A run folder holds gigabytes of snapshots and restarts; what a study needs to be reported
again, by anyone, is a few tables: the resolved scene, the build record, the frames table,
the analysis' results and thresholds, the relaxed reference's resets where there are any,
the record of the run a reference was taken from where it was, and the density profile of
each frame between the punches (computed here from the atoms snapshots). What an
independent check needs beside them is packed (docs/formats.md, "Archives: packed
tables"):

- ``crossings.npz``: every crossing of every frame (:data:`ARCHIVED_CROSSING_COLUMNS`),
  from which l_c of both networks and every threshold, and the segments
  (:func:`read_segments`), are recomputed;
- ``frames/contacts.NNNN.npz``: the contacts snapshots of ρ0, a middle frame and the last
  (every bead pair's distance and force), what the crossings are merged from;
- ``frames/atoms.xtc``: the bead positions of the same frames, to 1e-3 d.

The beads' fibres and contour positions come from the wad, which the archived scene and
seed generate again bit for bit. :func:`archive_run` writes them into a folder of their
own, all at once or not at all; ``wadsim report`` reads that folder as it reads the run
(:meth:`wadsim.rundir.RunDir.check_inputs` with ``archived``).

Packed tables are NumPy ``.npz`` files, one array per column (floats as float32, integers
in the narrowest type that holds them), written with fixed zip time stamps so that the
same table packs to the same bytes (the same digest) on every machine: NumPy reads them
with no other package (``pd.DataFrame(dict(np.load(path)))``), and they are a sixth of
the CSV's size gzip-compressed. Parquet would be the columnar standard, but pyarrow is a
55 MB dependency for two tables; XTC (GROMACS' compressed trajectory, read by MDAnalysis,
mdtraj and VMD) is the field's own for positions, at a third of float32's size.
"""

from __future__ import annotations

import io
import logging
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd

from . import layout
from .analysis.profile import profile_table
from .analysis.segments import (NETWORKS, SEGMENT_COLUMNS, contact_points,
                                interior_segments)
from .errors import FileFormatError, InputError
from .fileio import atomic_write_set
from .lammps.dumps import PairsSnapshot, read_atoms_dump, read_pairs_dump
from .rundir import (BUILD_FILE, FRAMES_CSV, REFERENCE_SOURCE_FILE, RESETS_CSV,
                     RESULTS_CSV, SCENE_FILE, THRESHOLDS_CSV, RunDir)

log = logging.getLogger(__name__)

#: The tables every archive holds: what ``wadsim report`` reads, and what identifies the run.
ARCHIVED_TABLES = (SCENE_FILE, BUILD_FILE, FRAMES_CSV, RESULTS_CSV, THRESHOLDS_CSV)
#: What an archive keeps of the crossings table: each crossing's fibres, contour
#: positions, net force, bead pairs and load-bearing flag, from which the segments and
#: l_c of every network and threshold are recomputed. The crossing point, the force vector
#: and the deepest overlap, which nothing is recomputed from, stay behind: the first two
#: would more than double the file, the overlap alone is a quarter of it (the positions
#: and the bead pairs' distances of three frames are in ``frames/``).
ARCHIVED_CROSSING_COLUMNS = ("frame", "fibre_a", "fibre_b", "s_a_over_d", "s_b_over_d",
                             "force_over_Efd2", "n_pairs", "load_bearing")
#: Files a run writes only in some scenes: a relaxed reference's resets, and the record of
#: a reference taken from another run (which run it was).
OPTIONAL_TABLES = (RESETS_CSV, REFERENCE_SOURCE_FILE)
#: Each frame's density profile (:func:`frame_profiles`).
PROFILE_CSV = layout.PROFILE.name
#: Slabs of the gap in the archived profile (scripts/profile_frames.py's default).
PROFILE_SLABS = 10
#: Decimal digits of the archived bead positions [d]: 1e-3 d. They are for geometry,
#: profiles and figures; each contact's overlap (1e-4 to 1e-2 d) is in the contacts
#: snapshots, as its centre distance in float32.
POSITION_DIGITS = 3
#: Zip time stamp of every packed member: a fixed one keeps the bytes reproducible.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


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
    (:data:`ARCHIVED_TABLES`, the :data:`OPTIONAL_TABLES` it has, :data:`PROFILE_CSV`,
    and packed: its crossings, and the contacts and bead positions of the
    :func:`kept_snapshots`), every file renamed into place only once all are written.
    ``dest`` must be new, empty, or an archive of this very build (same build record):
    re-archiving after a new analysis replaces its tables. Returns the files written."""
    run_dir, dest = RunDir(run), Path(dest)
    if not run_dir.is_built():
        raise InputError(f"{run_dir.path} holds no build: archive a finished run folder")
    if not run_dir.is_complete():
        raise InputError(f"the run in {run_dir.path} is not complete: finish it "
                         f"(`python -m wadsim run -o {run_dir.path}`) before archiving it")
    run_dir.check_inputs()
    missing = [name for name in (*ARCHIVED_TABLES, layout.CROSSINGS.name)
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
    crossings = run_dir.read_table(layout.CROSSINGS.name)
    texts[dest / layout.CROSSINGS_PACKED.name] = pack_table(
        crossings[list(ARCHIVED_CROSSING_COLUMNS)] if len(crossings)
        else pd.DataFrame(columns=list(ARCHIVED_CROSSING_COLUMNS)))
    kept = kept_snapshots(run_dir.frames())
    for k in kept:
        texts[dest / layout.CONTACTS_PACKED(k)] = pack_contacts(run_dir.snapshot("contacts", k))
    texts[dest / layout.ATOMS_PACKED.name] = pack_positions(
        {k: run_dir.snapshot("atoms", k) for k in kept})
    texts[dest / PROFILE_CSV] = frame_profiles(run_dir.path).to_csv(index=False)
    written = atomic_write_set(texts, manifest=dest / layout.TABLES_MANIFEST.name)
    log.debug("archived %s in %s (%d tables)", run_dir.path, dest, len(written))
    return written


def kept_snapshots(frames: pd.DataFrame) -> list[int]:
    """The frames whose contacts and atoms snapshots an archive keeps: the reference (ρ0),
    the frame halfway from it to the last, and the last."""
    indices = frames["frame"].astype(int).tolist()
    stages = frames["stage"].tolist()
    start = indices[stages.index("reference")] if "reference" in stages else indices[0]
    after = [k for k in indices if k >= start]
    return sorted({after[0], after[len(after) // 2], after[-1]})


# -- packed tables and snapshots -------------------------------------------------------------

def _narrow(values: np.ndarray) -> np.ndarray:
    """float32 for floats, the narrowest signed integer that holds integers, unicode for
    text: what a table column is packed as."""
    if values.dtype == bool:
        return values
    if np.issubdtype(values.dtype, np.floating):
        return values.astype(np.float32)
    if np.issubdtype(values.dtype, np.integer):
        for kind in (np.int8, np.int16, np.int32):
            info = np.iinfo(kind)
            if not len(values) or (values.min() >= info.min and values.max() <= info.max):
                return values.astype(kind)
        return values.astype(np.int64)
    return values.astype(str)


def pack_arrays(arrays: dict[str, np.ndarray]) -> bytes:
    """``arrays`` as the bytes of a compressed ``.npz`` (what ``np.load`` reads), with
    fixed time stamps: the same arrays give the same bytes."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, values in arrays.items():
            member = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            member.compress_type = zipfile.ZIP_DEFLATED
            with archive.open(member, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asarray(values), allow_pickle=False)
    return buffer.getvalue()


def read_arrays(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The arrays of a packed file, in the order they were packed."""
    try:
        with np.load(path, allow_pickle=False) as packed:
            return {name: packed[name] for name in packed.files}
    except FileNotFoundError as exc:
        raise FileFormatError(f"{path} is missing") from exc
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise FileFormatError(f"cannot read the packed file {path}: {exc}") from exc


def pack_table(table: pd.DataFrame) -> bytes:
    """A table as a packed ``.npz``, one array per column (:func:`_narrow`)."""
    return pack_arrays({str(c): _narrow(table[c].to_numpy()) for c in table.columns})


def read_packed_table(path: str | os.PathLike) -> pd.DataFrame:
    """A table that :func:`pack_table` packed, with the types ``pd.read_csv`` gives its
    CSV: float64, int64, bool and text."""
    def widened(values: np.ndarray) -> np.ndarray:
        if values.dtype == bool:
            return values
        if np.issubdtype(values.dtype, np.floating):
            return values.astype(np.float64)
        if np.issubdtype(values.dtype, np.integer):
            return values.astype(np.int64)
        return values.astype(object)

    return pd.DataFrame({name: widened(values) for name, values in read_arrays(path).items()})


def pack_contacts(dump: str | os.PathLike) -> bytes:
    """A contacts snapshot (``frames/contacts.NNNN.dump``) packed as the analysis reads
    it (:func:`wadsim.lammps.dumps.read_pairs_dump`): its step, the 0-based bead indices
    i < j, the centre distance and the force on bead i (and the tangential force, with
    friction), in float32."""
    snap = read_pairs_dump(dump)
    arrays = {"step": np.int64(snap.step), "i": snap.i.astype(np.int32),
              "j": snap.j.astype(np.int32), "distance": snap.distance.astype(np.float32),
              "force": snap.force.astype(np.float32)}
    if snap.tangential is not None:
        arrays["tangential"] = snap.tangential.astype(np.float32)
    return pack_arrays(arrays)


def read_contacts(folder: str | os.PathLike, k: int) -> PairsSnapshot:
    """Frame ``k``'s packed contacts snapshot of the archive ``folder``, as the snapshot
    the analysis reads from a run's dump (values to float32 precision)."""
    arrays = read_arrays(Path(folder) / layout.CONTACTS_PACKED(k))
    tangential = arrays.get("tangential")
    return PairsSnapshot(step=int(arrays["step"]), i=arrays["i"].astype(np.int64),
                         j=arrays["j"].astype(np.int64),
                         distance=arrays["distance"].astype(np.float64),
                         force=arrays["force"].astype(np.float64),
                         tangential=None if tangential is None
                         else tangential.astype(np.float64))


def pack_positions(dumps: dict[int, str | os.PathLike]) -> bytes:
    """The bead positions of the atoms snapshots ``{frame: dump}``, in atom-ID order, as
    one XTC file (:data:`POSITION_DIGITS`; each frame's step and time are its index, its
    box the punch gap's)."""
    from MDAnalysis.lib.formats.libmdaxdr import XTCFile

    with tempfile.TemporaryDirectory() as scratch:
        path = Path(scratch) / layout.ATOMS_PACKED.name.split("/")[-1]
        with XTCFile(str(path), "w") as xtc:
            for k, dump in sorted(dumps.items()):
                snap = read_atoms_dump(dump)
                lower = snap.box[:, 0]
                positions = (snap.positions - lower).astype(np.float32)
                box = np.diag(snap.box[:, 1] - lower).astype(np.float32)
                xtc.write(positions, box, int(k), float(k), 10.0 ** POSITION_DIGITS)
        return path.read_bytes()


def read_positions(folder: str | os.PathLike) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """``{frame: (box lengths [d], positions [d])}`` of the archive ``folder``'s
    ``frames/atoms.xtc``, positions in atom-ID order measured from the box's lower corner
    (the bottom punch at z = 0), to 1e-3 d."""
    from MDAnalysis.lib.formats.libmdaxdr import XTCFile

    path = Path(folder) / layout.ATOMS_PACKED.name
    if not path.is_file():
        raise FileFormatError(f"{path} is missing")
    try:
        with XTCFile(str(path)) as xtc:
            return {int(frame.step): (frame.box.diagonal().astype(np.float64),
                                      frame.x.astype(np.float64)) for frame in xtc}
    except (OSError, RuntimeError, EOFError) as exc:
        raise FileFormatError(f"cannot read {path}: {exc}") from exc


def read_crossings(folder: str | os.PathLike) -> pd.DataFrame:
    """The archive ``folder``'s crossings of every frame (:data:`ARCHIVED_CROSSING_COLUMNS`;
    contour positions and forces to float32 precision)."""
    table = read_packed_table(Path(folder) / layout.CROSSINGS_PACKED.name)
    table["load_bearing"] = table["load_bearing"].astype(bool)
    return table


def read_segments(folder: str | os.PathLike) -> pd.DataFrame:
    """The segments of every frame of the archive ``folder`` (the columns of the run's
    ``segments.csv``): recomputed from its crossings, the load-bearing ones for the
    ``load`` network and all of them for the ``geometric`` one, as the analysis does;
    or, for an archive made before archives kept the crossings, its packed
    ``segments.npz``."""
    folder = Path(folder)
    packed = folder / layout.SEGMENTS_PACKED.name
    if packed.is_file() and not (folder / layout.CROSSINGS_PACKED.name).is_file():
        return read_packed_table(packed)
    crossings = read_crossings(folder)
    parts = []
    for frame, rows in crossings.groupby("frame", sort=True):
        for network in NETWORKS:
            chosen = rows[rows["load_bearing"]] if network == "load" else rows
            parts.append(interior_segments(*contact_points(chosen))
                         .assign(frame=int(frame), network=network))
    columns = ["frame", "network", *SEGMENT_COLUMNS]
    return pd.concat(parts, ignore_index=True)[columns] if parts \
        else pd.DataFrame(columns=columns)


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
