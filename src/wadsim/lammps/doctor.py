"""``wadsim info``: versions, and whether the LAMMPS in use has every style wadsim needs."""

from __future__ import annotations

import platform
import re
import subprocess
from dataclasses import dataclass

from .. import __version__
from ..errors import DependencyError
from .env import import_lammps, mpich_version
from .runner import default_lmp_command

#: (category, style) pairs wadsim's decks rely on. Categories are LAMMPS' own names.
REQUIRED_STYLES: tuple[tuple[str, str], ...] = (
    ("atom", "bpm/sphere"),
    ("pair", "granular"),
    ("bond", "bpm/rotational"),
    ("angle", "cosine/shift"),
    ("fix", "wall/gran"),
    ("fix", "wall/gran/region"),
    ("fix", "damping/cundall"),
    ("fix", "halt"),
    ("fix", "print"),
    ("compute", "pair/local"),
)

# Section titles of ``lmp -h`` for each category.
_HELP_SECTIONS = {"atom": "Atom styles", "pair": "Pair styles", "bond": "Bond styles",
                  "angle": "Angle styles", "fix": "Fix styles", "compute": "Compute styles",
                  "region": "Region styles"}


@dataclass(frozen=True)
class LammpsReport:
    """What one LAMMPS build offers: where it is, its version, MPI, and each style's status."""

    source: str
    version: str
    mpi: str
    styles: dict[tuple[str, str], bool]

    @property
    def ok(self) -> bool:
        return all(self.styles.values())


def inspect_module() -> LammpsReport:
    """Report on the in-process LAMMPS (the ``lammps`` Python module)."""
    lammps = import_lammps()
    with lammps.lammps(cmdargs=["-screen", "none", "-log", "none", "-nocite"]) as lmp:
        styles = {(cat, name): bool(lmp.has_style(cat, name)) for cat, name in REQUIRED_STYLES}
        version = str(lmp.version())
        mpi = "MPI" if lmp.has_mpi_support else "serial (no MPI)"
    mpich = mpich_version()
    if mpich:
        mpi = f"MPICH {mpich} (mpich wheel)"
    return LammpsReport(f"python module {lammps.__file__}", version, mpi, styles)


def parse_help(text: str) -> tuple[str, str, dict[str, set[str]]]:
    """Version line, MPI line and ``{section title: styles}`` from ``lmp -h`` output."""
    version = re.search(r"Large-scale Atomic/Molecular Massively Parallel Simulator - (.+)",
                        text)
    mpi = re.search(r"^MPI v[\d.]+: (.+)$", text, re.MULTILINE)
    sections: dict[str, set[str]] = {}
    current: set[str] | None = None
    for line in text.splitlines():
        header = re.match(r"^\* (.+?):?\s*$", line)
        if header:
            current = sections.setdefault(header.group(1).rstrip(":"), set())
        elif current is not None and line.strip():
            if line.startswith(("List of", "Available", "Installed")):
                current = None
            else:
                current.update(line.split())
    return (version.group(1).strip() if version else "unknown",
            mpi.group(1).strip() if mpi else "unknown", sections)


def inspect_executable(command: list[str] | None = None) -> LammpsReport:
    """Report on an external LAMMPS executable (default: ``WADSIM_LMP`` or ``lmp``)."""
    command = command or default_lmp_command()
    try:
        proc = subprocess.run([*command, "-h"], capture_output=True, text=True, timeout=120,
                              stdin=subprocess.DEVNULL)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise DependencyError(f"cannot run {' '.join(command)} -h: {exc}") from exc
    version, mpi, sections = parse_help(proc.stdout)
    if not sections:
        raise DependencyError(f"{' '.join(command)} -h listed no styles "
                              f"(exit status {proc.returncode}); is it LAMMPS?")
    styles = {(cat, name): name in sections.get(_HELP_SECTIONS[cat], set())
              for cat, name in REQUIRED_STYLES}
    return LammpsReport(f"executable {' '.join(command)}", version, mpi, styles)


def format_report(report: LammpsReport) -> str:
    lines = [f"LAMMPS  {report.version}", f"  from  {report.source}", f"  MPI   {report.mpi}"]
    for (cat, name), present in report.styles.items():
        lines.append(f"  {cat + ' ' + name:28s} {'ok' if present else 'MISSING'}")
    return "\n".join(lines)


#: The distributions whose versions ``info -v`` lists (what a bug report needs).
REPORTED_PACKAGES = ("numpy", "scipy", "pandas", "MDAnalysis", "statsmodels",
                     "piecewise-regression", "matplotlib", "lammps", "mpich")


def package_versions(names: tuple[str, ...] = REPORTED_PACKAGES) -> list[str]:
    """``name version`` lines of the installed distributions (``not installed`` where not)."""
    from importlib import metadata

    lines = []
    for name in names:
        try:
            version = metadata.version(name)
        except metadata.PackageNotFoundError:
            version = "not installed"
        lines.append(f"  {name:22s} {version}")
    return lines


def info(external: bool, verbose: bool = False) -> tuple[str, bool]:
    """Text of ``wadsim info`` and whether every required style is present.

    ``external`` checks the executable the subprocess backend would start instead of the
    in-process module; ``verbose`` adds the versions of the packages wadsim uses.
    """
    head = [f"wadsim  {__version__}", f"python  {platform.python_version()}"]
    report = inspect_executable() if external else inspect_module()
    tail = ["packages", *package_versions()] if verbose else []
    return "\n".join([*head, format_report(report), *tail]), report.ok
