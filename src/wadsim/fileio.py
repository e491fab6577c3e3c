"""Atomic file writes: a reader never sees half a result.

Each writer writes to a temporary file in the destination folder and renames it over the
target, which POSIX makes atomic on one filesystem. Files get the permissions the user's
umask gives new files (a temporary file is private until renamed), so colleagues who may
read the folder may read its results. :func:`atomic_write_set` writes several files as one
unit: all of them, or (on any failure) none, the previous set staying in place.
"""

from __future__ import annotations

import hashlib
import json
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


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes (hex)."""
    sha = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            sha.update(block)
    return sha.hexdigest()


def text_digest(text: str) -> str:
    """SHA-256 (hex) of a text as written (UTF-8)."""
    return hashlib.sha256(text.encode()).hexdigest()


def _digest(content: str | bytes) -> str:
    return hashlib.sha256(content).hexdigest() if isinstance(content, bytes) \
        else text_digest(content)


def atomic_write_set(texts: dict[str | os.PathLike, str | bytes],
                     manifest: str | os.PathLike | None = None) -> list[Path]:
    """Write every ``path: text`` of ``texts`` (bytes are written as they are); the files
    are renamed into place only once all of them are written, so a failure (a full disk,
    say) leaves the old set whole.

    With ``manifest``, the set is also one a reader can check: the old manifest goes
    first, the files are renamed, and the new manifest (each file's name relative to the
    manifest's folder and its SHA-256) is written last. A kill between two renames leaves
    no manifest beside a mixed set, which :func:`check_manifest` then refuses."""
    temporaries: list[tuple[Path, Path]] = []
    try:
        for path, text in texts.items():
            path = Path(path)
            path.parent.mkdir(parents=True, exist_ok=True)
            temporaries.append((_write_temporary(path, lambda fh, t=text: fh.write(t),
                                                 isinstance(text, bytes)), path))
    except BaseException:
        for tmp, _ in temporaries:
            tmp.unlink(missing_ok=True)
        raise
    if manifest is not None:
        Path(manifest).unlink(missing_ok=True)
    for tmp, path in temporaries:
        os.replace(tmp, path)
    if manifest is not None:
        where = Path(manifest).parent
        atomic_write_text(manifest, json.dumps(
            {Path(p).resolve().relative_to(where.resolve()).as_posix(): _digest(t)
             for p, t in texts.items()}, indent=1, sort_keys=True))
    return [path for _, path in temporaries]


def check_manifest(manifest: str | os.PathLike) -> list[str]:
    """The names a set's manifest lists, once every one of them is there with its
    digest; FileFormatError naming the first that is not (a partial or mixed set)."""
    from .errors import FileFormatError

    manifest = Path(manifest)
    try:
        listed = json.loads(manifest.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FileFormatError(f"cannot read the set's manifest {manifest}: {exc}") from exc
    if not isinstance(listed, dict):
        raise FileFormatError(f"{manifest} is not a manifest (a JSON object of names and "
                              "SHA-256 digests)")
    for name, digest in sorted(listed.items()):
        path = manifest.parent / name
        try:
            ok = file_digest(path) == digest
        except OSError:
            ok = False
        if not ok:
            raise FileFormatError(f"{path} is not the file its set's manifest {manifest.name} "
                                  "lists (missing or changed): a partial or mixed set, as a "
                                  "killed write leaves; write the set again")
    return sorted(listed)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    return atomic_write(path, lambda fh: fh.write(text))
