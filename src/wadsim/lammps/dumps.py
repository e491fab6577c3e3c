"""LAMMPS dump files of a compression run, read at full (float64) precision.

MDAnalysis keeps coordinates as float32 (about 7 digits): in a box of 100 d that is an
error of ~1e-5 d on every position, 1 % of a typical contact overlap of 1e-3 d and far
more for shallow ones. Contact forces are computed from overlaps, so the analysis reads
the same files again here, in float64, and checks they agree with what MDAnalysis holds.

Two kinds of snapshot per frame (see :func:`wadsim.protocol.compression.record_lines`):

``atoms.NNNN.dump``
    ``write_dump custom``: ``ITEM: ATOMS id mol type x y z radius`` (and ``fx fy fz`` with
    ``dump_forces``), sorted by id, %.17g, in a cell whose z range is the punch gap.
``contacts.NNNN.dump``
    ``write_dump local``: :data:`PAIR_COLUMNS` of every bead pair within the pair cutoff
    (``compute pair/local``); the force is the one on ``atom1``.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import FileFormatError
from ..fileio import atomic_write_text


@dataclass(frozen=True)
class AtomsSnapshot:
    """Positions of one frame. ``ids`` are LAMMPS atom IDs (1-based), sorted."""

    step: int
    box: np.ndarray          # (3, 2) lower and upper bounds [d]; z: the punches
    ids: np.ndarray          # (N,) int64
    positions: np.ndarray    # (N, 3) float64 [d]
    forces: np.ndarray | None = None   # (N, 3) net force [E_f·d²], with dump_forces


@dataclass(frozen=True)
class PairsSnapshot:
    """Bead pairs LAMMPS listed in one frame: 0-based atom indices, i < j, the centre
    distance [d] and the force on bead i from bead j [E_f·d²]."""

    step: int
    i: np.ndarray            # (M,) int64
    j: np.ndarray            # (M,) int64
    distance: np.ndarray     # (M,) float64
    force: np.ndarray        # (M, 3) float64, along the line of centres
    tangential: np.ndarray | None = None   # (M, 3) the friction force, with friction


def _header(path: Path, lines: list[str], count_item: str, data_item: str) \
        -> tuple[int, np.ndarray, int, list[str]]:
    """Parse the 9 header lines of a single-frame dump."""
    if len(lines) < 9:
        raise FileFormatError(f"dump file {path} is truncated (header incomplete)")
    try:
        if lines[0].strip() != "ITEM: TIMESTEP" or lines[2].strip() != f"ITEM: {count_item}":
            raise ValueError("unexpected ITEM lines")
        step = int(lines[1])
        count = int(lines[3])
        if not lines[4].startswith("ITEM: BOX BOUNDS"):
            raise ValueError("no BOX BOUNDS")
        box = np.array([[float(v) for v in lines[k].split()[:2]] for k in (5, 6, 7)])
        if not lines[8].startswith(f"ITEM: {data_item} "):
            raise ValueError(f"no 'ITEM: {data_item}' line")
    except (ValueError, IndexError) as exc:
        raise FileFormatError(f"dump file {path} has a malformed header: {exc}") from exc
    return step, box, count, lines[8].split()[2:]


def _read(path: str | os.PathLike, count_item: str, data_item: str):
    path = Path(path)
    try:
        with open(path) as fh:
            head = [fh.readline() for _ in range(9)]
            body = fh.read()
    except OSError as exc:
        raise FileFormatError(f"cannot read dump file {path}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"dump file {path} is not a text dump (binary or damaged: "
                              f"{exc.reason} at byte {exc.start})") from exc
    step, box, count, columns = _header(path, [h for h in head if h], count_item, data_item)
    if body.count("ITEM:"):
        raise FileFormatError(f"dump file {path} holds more than one frame; wadsim writes "
                              "one frame per file")
    if count == 0:
        return step, box, pd.DataFrame(columns=columns, dtype=float)
    try:
        table = pd.read_csv(io.StringIO(body), sep=r"\s+", header=None, names=columns,
                            dtype=np.float64, engine="c")
    except (ValueError, pd.errors.ParserError) as exc:
        raise FileFormatError(f"dump file {path} has a malformed row: {exc}") from exc
    if len(table) != count or table.isna().to_numpy().any():
        raise FileFormatError(f"dump file {path} is truncated or malformed: header says "
                              f"{count} rows, found {len(table)} complete ones")
    return step, box, table


def read_atoms_dump(path: str | os.PathLike) -> AtomsSnapshot:
    """Read an ``atoms.NNNN.dump`` written by a wadsim deck (columns id ... x y z)."""
    step, box, table = _read(path, "NUMBER OF ATOMS", "ATOMS")
    missing = {"id", "x", "y", "z"} - set(table.columns)
    if missing:
        raise FileFormatError(f"dump file {path} lacks columns {sorted(missing)}")
    table = table.sort_values("id", kind="stable")
    ids = table["id"].to_numpy(np.int64)
    forces = None
    if {"fx", "fy", "fz"} <= set(table.columns):
        forces = np.ascontiguousarray(table[["fx", "fy", "fz"]].to_numpy())
    return AtomsSnapshot(step=step, box=box, ids=ids,
                         positions=np.ascontiguousarray(table[["x", "y", "z"]].to_numpy()),
                         forces=forces)


#: Column names of the contacts dump, as the deck writes them (``modify colname``): the two
#: atom IDs, the centre distance and the force on the first atom along the line of
#: centres (``compute pair/local fx fy fz`` gives the central part of a granular force);
#: with friction also the tangential force on the first atom (``p1 p2 p3`` of pair
#: granular).
PAIR_COLUMNS = ("atom1", "atom2", "distance_over_d", "fx_over_Efd2", "fy_over_Efd2",
                "fz_over_Efd2")
TANGENTIAL_COLUMNS = ("ftx_over_Efd2", "fty_over_Efd2", "ftz_over_Efd2")


def read_pairs_dump(path: str | os.PathLike) -> PairsSnapshot:
    """Read a ``contacts.NNNN.dump``; pairs come back with i < j (0-based), the forces
    turned to act on bead i, sorted by (i, j). A pair listed twice is an error."""
    step, _, table = _read(path, "NUMBER OF ENTRIES", "ENTRIES")
    columns = tuple(table.columns)
    if columns not in (PAIR_COLUMNS, PAIR_COLUMNS + TANGENTIAL_COLUMNS):
        raise FileFormatError(f"dump file {path} has columns {list(columns)}, "
                              f"expected {list(PAIR_COLUMNS)} (with friction also "
                              f"{list(TANGENTIAL_COLUMNS)})")
    values = table.to_numpy()
    a = values[:, 0].astype(np.int64) - 1
    b = values[:, 1].astype(np.int64) - 1
    swap = a > b
    i, j = np.where(swap, b, a), np.where(swap, a, b)
    order = np.lexsort((j, i))

    def on_i(block: np.ndarray) -> np.ndarray:
        block = block.copy()
        block[swap] *= -1.0
        return block[order]

    tangential = on_i(values[:, 6:9]) if len(columns) > len(PAIR_COLUMNS) else None
    i, j, force, dist = i[order], j[order], on_i(values[:, 3:6]), values[order, 2]
    if len(i) > 1 and np.any((np.diff(i) == 0) & (np.diff(j) == 0)):
        raise FileFormatError(f"dump file {path} lists a bead pair twice")
    return PairsSnapshot(step=step, i=i, j=j, distance=dist, force=force,
                         tangential=tangential)


def write_atoms_dump(path: str | os.PathLike, step: int, positions: np.ndarray,
                     molecule: np.ndarray, box: np.ndarray) -> Path:
    """Write one frame in the format of ``atoms.NNNN.dump`` (for hand-made frames in tests
    and benchmarks); ``box`` is (3, 2) lower/upper bounds."""
    positions = np.asarray(positions, dtype=float)
    n = len(positions)
    buf = io.StringIO()
    buf.write(f"ITEM: TIMESTEP\n{int(step)}\nITEM: NUMBER OF ATOMS\n{n}\n"
              "ITEM: BOX BOUNDS ff ff ff\n")
    for lo, hi in np.asarray(box, dtype=float):
        buf.write(f"{lo:.17g} {hi:.17g}\n")
    buf.write("ITEM: ATOMS id mol x y z\n")
    np.savetxt(buf, np.column_stack([np.arange(1, n + 1), molecule, positions]),
               fmt=["%d", "%d", "%.17g", "%.17g", "%.17g"])
    return atomic_write_text(path, buf.getvalue())
