"""wadsim: uniaxial compression of wads of crimped elastic fibres with LAMMPS.

The public API is flat (:mod:`wadsim.api`)::

    import wadsim
    scene = wadsim.Scene.preset("smoke")
    results = wadsim.run("runs/smoke", scene)     # build, LAMMPS, analysis: results.csv

Reduced units throughout: fibre diameter d = 1 (length), fibre Young's modulus E_f = 1
(stress), fibre mass density 1; time is in units of τ = d·√(ρ_f / E_f).

The package is laid out by stage, each importing only from the ones before it:
``fibres`` and ``model`` → ``lammps`` → ``protocol`` → ``scene`` → ``rundir`` →
``builder`` → ``pipeline`` → ``analysis`` and ``onset`` → ``study`` → ``api`` → ``cli``. The API's
names are imported on first use, so ``import wadsim`` (and ``python -m wadsim info``)
stays light.
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("wadsim")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0+unknown"

from .errors import (ConsistencyError, DependencyError, FileFormatError,  # noqa: E402
                     InputError, LammpsRunError, PhysicsWarning, PlacementError,
                     RunInterrupted, WadsimError)

_API = {"Scene": "wadsim.scene", "build": "wadsim.api", "run": "wadsim.api",
        "analyze": "wadsim.analysis", "open_run": "wadsim.analysis",
        "report": "wadsim.study.report"}


def __getattr__(name: str):
    if name in _API:
        value = getattr(import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'wadsim' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_API])


__all__ = ["__version__", *_API, "WadsimError", "InputError", "DependencyError",
           "FileFormatError", "LammpsRunError", "PlacementError", "RunInterrupted",
           "ConsistencyError", "PhysicsWarning"]
