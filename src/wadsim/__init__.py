"""wadsim: uniaxial compression of wads of crimped elastic fibres with LAMMPS.

Reduced units throughout: fibre diameter d = 1 (length), fibre Young's modulus E_f = 1
(stress), fibre mass density 1; time is in units of d·sqrt(ρ_f / E_f).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("wadsim")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0+unknown"

from .errors import (ConsistencyError, DependencyError, FileFormatError,  # noqa: E402
                     InputError, LammpsRunError, PlacementError, RunInterrupted, WadsimError)

__all__ = ["__version__", "WadsimError", "InputError", "DependencyError", "FileFormatError",
           "LammpsRunError", "PlacementError", "RunInterrupted", "ConsistencyError"]
