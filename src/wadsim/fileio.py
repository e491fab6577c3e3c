"""Atomic file writes: a reader never sees half a result.

Each writer writes to a temporary file in the destination folder and renames it over the
target, which POSIX makes atomic on one filesystem. Files get the permissions the user's
umask gives new files (a temporary file is private until renamed), so colleagues who may
read the folder may read its results. :func:`atomic_write_set` writes several files as one
unit: all of them, or (on any failure) none, the previous set staying in place.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO


def atomic_write(path: str | os.PathLike, write: Callable[[IO], None], *,
                 binary: bool = False) -> Path:
    """Call ``write(fh)`` on a temporary file next to ``path``, then rename it to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _write_temporary(path, write, binary)
    try:
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write_temporary(path: Path, write: Callable[[IO], None], binary: bool) -> Path:
    """``write`` into a new temporary file beside ``path``, flushed to disk, with the
    permissions of a new file under the umask; returns its path."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb" if binary else "w") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Path(tmp)


def atomic_write_set(texts: dict[str | os.PathLike, str]) -> list[Path]:
    """Write every ``path: text`` of ``texts``; the files are renamed into place only once
    all of them are written, so a failure (a full disk, say) leaves the old set whole."""
    temporaries: list[tuple[Path, Path]] = []
    try:
        for path, text in texts.items():
            path = Path(path)
            path.parent.mkdir(parents=True, exist_ok=True)
            temporaries.append((_write_temporary(path, lambda fh, t=text: fh.write(t),
                                                 False), path))
    except BaseException:
        for tmp, _ in temporaries:
            tmp.unlink(missing_ok=True)
        raise
    for tmp, path in temporaries:
        os.replace(tmp, path)
    return [path for _, path in temporaries]


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    return atomic_write(path, lambda fh: fh.write(text))
