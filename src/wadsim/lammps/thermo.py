"""Read the thermo file a wadsim deck writes (see :mod:`wadsim.lammps.deck`)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import FileFormatError


def read_thermo(path: str | os.PathLike) -> pd.DataFrame:
    """Return the thermo table at ``path``, one row per output step.

    The first line names the columns (``# step ke ...``). A restarted run appends to the
    same file, so repeated steps are possible; the last row of each step wins.

    Raises
    ------
    FileFormatError
        If the file is missing, has no header, or a row has the wrong number of fields.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise FileFormatError(f"cannot read thermo file {path}: {exc.strerror}") from exc
    lines = text.splitlines()
    if not lines or not lines[0].startswith("#"):
        raise FileFormatError(f"thermo file {path} has no '# name ...' header line")
    names = lines[0].lstrip("#").split()
    rows = [line.split() for line in lines[1:] if line.strip() and not line.startswith("#")]
    if rows and not text.endswith("\n"):
        rows.pop()  # a row still being written by a live run
    for i, row in enumerate(rows, start=2):
        if len(row) != len(names):
            raise FileFormatError(
                f"thermo file {path} line {i}: {len(row)} fields, header names {len(names)}")
    try:
        values = np.array(rows, dtype=float).reshape(len(rows), len(names))
    except ValueError as exc:
        raise FileFormatError(f"thermo file {path}: non-numeric value ({exc})") from exc
    frame = pd.DataFrame(values, columns=names)
    if "step" in frame:
        frame["step"] = frame["step"].astype(np.int64)
        frame = frame.drop_duplicates("step", keep="last").reset_index(drop=True)
    return frame


def first_nonfinite(frame: pd.DataFrame) -> tuple[int, str, float] | None:
    """``(step, column, value)`` of the first NaN or infinite entry, or ``None``."""
    values = frame.to_numpy(dtype=float)
    bad = ~np.isfinite(values)
    if not bad.any():
        return None
    row, col = np.argwhere(bad)[0]
    step = int(frame["step"].iloc[row]) if "step" in frame else int(row)
    return step, frame.columns[col], float(values[row, col])


def last_step(path: str | os.PathLike) -> int | None:
    """Step of the last complete row of a (possibly growing) thermo file, cheaply."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 4096))
            tail = fh.read().decode(errors="replace")
    except OSError:
        return None
    complete = tail.rsplit("\n", 1)[0] if "\n" in tail else ""
    for line in reversed(complete.splitlines()):
        token = line.split(maxsplit=1)[0] if line.strip() else ""
        if token and not token.startswith("#"):
            try:
                return int(float(token))
            except ValueError:
                return None
    return None
