"""Load the LAMMPS Python module with the MPI library it was linked against.

The PyPI ``lammps`` wheel links ``liblammps.so`` against ``libmpi.so.12`` from the ``mpich``
wheel but does not put that library on the loader path, so a bare ``import lammps`` ends in
``OSError: libmpi.so.12: cannot open shared object file``. Opening libmpi once with
``RTLD_GLOBAL`` before LAMMPS is loaded makes its symbols available to ``liblammps.so``; this
module is the only place in wadsim that does it, so neither users nor tests ever set
``LD_LIBRARY_PATH``.
"""

from __future__ import annotations

import ctypes
import functools
import importlib
import importlib.metadata
from pathlib import Path
from types import ModuleType

from ..errors import DependencyError

_LIBMPI_NAME = "libmpi.so.12"


def find_libmpi() -> Path | None:
    """Return the path of ``libmpi.so.12`` shipped by the ``mpich`` wheel, or ``None``.

    ``None`` means mpich is not installed as a Python package; a LAMMPS built against a
    system MPI may still load, so that is not an error by itself.
    """
    try:
        files = importlib.metadata.files("mpich") or []
    except importlib.metadata.PackageNotFoundError:
        return None
    for entry in files:
        if entry.name == _LIBMPI_NAME:
            path = Path(entry.locate()).resolve()
            if path.is_file():
                return path
    return None


@functools.cache
def import_lammps() -> ModuleType:
    """Import and return the ``lammps`` Python module, preloading mpich's libmpi first.

    Raises
    ------
    DependencyError
        If the ``lammps`` package is missing or its shared library cannot be loaded.
    """
    libmpi = find_libmpi()
    if libmpi is not None:
        try:
            ctypes.CDLL(str(libmpi), mode=ctypes.RTLD_GLOBAL)
        except OSError as exc:
            raise DependencyError(f"cannot load MPI library {libmpi}: {exc}") from exc
    try:
        module = importlib.import_module("lammps")
    except ImportError as exc:
        raise DependencyError(
            "the LAMMPS Python module is not installed: pip install 'lammps[mpi]'") from exc
    try:
        # liblammps.so is opened lazily, on the first instance; fail here, not mid-run.
        probe = module.lammps(cmdargs=["-screen", "none", "-log", "none", "-nocite"])
        probe.close()
    except OSError as exc:
        hint = "" if libmpi else " (mpich is not installed: pip install 'lammps[mpi]')"
        raise DependencyError(f"cannot load the LAMMPS shared library: {exc}{hint}") from exc
    return module


def mpich_version() -> str | None:
    """Version of the ``mpich`` wheel, or ``None`` if it is not installed."""
    try:
        return importlib.metadata.version("mpich")
    except importlib.metadata.PackageNotFoundError:
        return None
