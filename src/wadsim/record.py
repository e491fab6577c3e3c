"""The build record (``build.json``) and the provenance it carries: what ``build`` made,
typed, with a digest of its own content so that a hand edit is told when it is read.

Pure data and its JSON form; the run folder (:mod:`wadsim.rundir`) reads and writes it.
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import json
import platform
import shlex
import subprocess
import sys
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path

from . import layout
from .errors import DependencyError, FileFormatError
from .fibres.shape import WadShape
from .model.calibration import Coefficients
from .protocol.parameters import Frame


# -- provenance ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Provenance:
    """Where a build came from: enough to say which code made a result, and how."""

    wadsim_version: str
    git_commit: str           # of the wadsim source tree, "+dirty" if it had changes; "" if none
    python_version: str
    lammps_version: str       # of the LAMMPS Python module (the python backend)
    lammps_build: str         # its OS, compiler, MPI support and packages
    command_line: str
    created_utc: str

    @classmethod
    def collect(cls) -> "Provenance":
        from . import __version__

        return cls(wadsim_version=__version__, git_commit=_git_commit(),
                   python_version=platform.python_version(), **_lammps_build(),
                   command_line=shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]])
                   if sys.argv and sys.argv[0] else "",
                   created_utc=datetime.datetime.now(datetime.timezone.utc)
                   .isoformat(timespec="seconds"))


def _git_commit() -> str:
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"],
                              capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return ""
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--", "."],
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return ""
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


#: Asked of the LAMMPS Python module in a child process (:func:`_lammps_build`).
_PROBE = """
import json
from wadsim.lammps.env import import_lammps
lammps = import_lammps()
with lammps.lammps(cmdargs=["-screen", "none", "-log", "none", "-nocite"]) as lmp:
    print(json.dumps({"lammps_version": str(lmp.version()), "lammps_build": " | ".join([
        " ".join(lmp.get_os_info().split()), "MPI" if lmp.has_mpi_support else "serial",
        "packages: " + " ".join(lmp.installed_packages)])}))
"""


@functools.lru_cache(maxsize=1)
def _lammps_build() -> dict[str, str]:
    """The LAMMPS module's version and build, asked in a child process: starting LAMMPS
    starts MPI, which under some limits (a file-size ulimit, a missing network device)
    aborts its process with pages of errors; a build must not die of recording a version.
    Where the child fails, the version comes from the module alone and the build says
    why it is not known. Once per process."""
    try:
        child = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True,
                               text=True, timeout=120)
        if child.returncode == 0:
            return json.loads(child.stdout.strip().splitlines()[-1])
        why = (child.stderr.strip().splitlines() or [f"exit {child.returncode}"])[-1]
    except (OSError, subprocess.TimeoutExpired, json.JSONDecodeError, IndexError) as exc:
        why = str(exc)
    from .lammps.env import import_lammps

    try:
        version = str(getattr(import_lammps(), "__version__", "unknown"))
    except DependencyError as exc:
        return {"lammps_version": "unavailable", "lammps_build": str(exc)}
    return {"lammps_version": version,
            "lammps_build": f"not probed (starting LAMMPS failed: {why[:200]})"}


# -- the build record ----------------------------------------------------------------------

@dataclass(frozen=True)
class BuildRecord:
    """What ``build`` made (``build.json``): every quantity the later stages need, once.

    Lengths in d, densities in d⁻², energies in E_f·d³, times in s (wall clock).
    """

    n_fibres: int
    n_beads: int
    side: float                   # L, the box side between the lateral walls
    top_start: float              # top punch position at the start (the first gap)
    total_length: float           # fibre contour length of the wad
    reference_density: float      # ρ0·d²
    start_density: float          # ρ·d² of the wad between the punches at the start
    frames: tuple[Frame, ...]     # the schedule
    n_records: int                # recorded frames, the relaxed frame included
    coefficients: Coefficients    # the calibrated model; the run's one source of them
    energy_floor: float           # the energy guards' allowance (initial energy + margin)
    total_steps: int              # every hold to its end
    expected_steps: int           # holds taking the measured fraction of their steps
    estimated_wall_s: float       # of expected_steps, one core of the project's machine
    max_wall_s: float             # of total_steps
    estimated_memory_mib: float
    shape: WadShape               # the wad's sharpest bend, closest pair, fitted L_p
    provenance: Provenance
    inputs_digest: dict[str, str]  # SHA-256 of scene.toml, wad.data and in.wad as built
    # The load-bearing onset ρ0 was set from (reference_over_onset): the scan's onset
    # (wadsim.protocol.onset.Onset fields, with "source": "scan of this wad" and "scan",
    # its folder) or {"density": ..., "source": "given"}; None for a ρ0 given directly.
    onset: dict | None = None
    # SHA-256 of the deck's commands up to the reference's checkpoint
    # (wadsim.protocol.compression.deck_through_frame): two runs of one wad with the same
    # digest reach ρ0 in the same state, so one may take its reference from the other.
    # None in records written before it.
    reference_deck_digest: str | None = None

    @property
    def timestep(self) -> float:
        return self.coefficients.timestep

    def summary(self) -> str:
        """One paragraph: the wad, the schedule, the expected cost."""
        def when(h: float) -> str:
            return f"{h:.0f} s" if h < 120 else f"{h / 60:.0f} min" if h < 7200 else \
                f"{h / 3600:.1f} h"

        ramps = sum(f.ramp_steps for f in self.frames)
        holds = self.total_steps - ramps
        share = (self.expected_steps - ramps) / holds if holds else 1.0
        return (f"{self.n_fibres} fibres, {self.n_beads} beads, box "
                f"{self.side:.4g} x {self.side:.4g} x {self.top_start:.4g} d; "
                f"rho·d² {self.start_density:.4g} -> rho0 {self.reference_density:.4g} -> "
                f"{self.frames[-1].density:.4g} in {len(self.frames)} frames; "
                f"~{self.expected_steps} steps, about {when(self.estimated_wall_s)} on one "
                f"core here if holds last {share:.0%} of their length, as measured for "
                "this kind of hold, "
                f"{when(self.estimated_wall_s * SHARED_CORE_SLOWDOWN)} beside another run "
                f"(at most {self.total_steps} steps, {when(self.max_wall_s)}, if no hold "
                f"ends early), ~{self.estimated_memory_mib:.0f} MiB; fibres: sharpest bend "
                f"{self.shape.max_bend_deg:.3g} deg, closest pair that may touch "
                f"{self.shape.closest_pair_over_d:.4g} d, fitted L_p "
                f"{self.shape.persistence_length_fit:.3g} d\nreference: "
                f"{self._reference_summary()}")

    def _reference_summary(self) -> str:
        from .protocol.onset import contacts_per_fibre, load_bearing_outlook

        mean_length = self.total_length / self.n_fibres
        if not self.onset:
            return load_bearing_outlook(self.reference_density, mean_length)
        onset = self.onset
        bracket = "" if "lower" not in onset else " (at or below it: the scan carried load " \
            "from its first frame)" if onset["lower"] is None else \
            f" (in ({onset['lower']:.4g}, {onset['density']:.4g}])"
        if onset.get("settled") is False:
            bracket += ", where the scan's hold did not settle (the wad crept: this reference " \
                "must settle with load for itself)"
        return (f"rho0 = {self.reference_density / onset['density']:.3g} x the load-bearing "
                f"onset {onset['density']:.4g}{bracket}, {onset['source']} (the density "
                "from which the wad carried load from punch to punch at every denser "
                "frame); "
                f"{contacts_per_fibre(self.reference_density, mean_length):.3g} contacts "
                "per fibre at rho0 (random-contact law)")

    def to_json(self) -> str:
        """The record, with the SHA-256 of its own content (:func:`_record_digest`) so that
        a hand edit of any value is told when it is read."""
        data = asdict(self)
        return json.dumps({**data, RECORD_DIGEST: _record_digest(data)}, indent=1)

    @classmethod
    def from_json(cls, text: str, where: str = layout.BUILD.name) -> "BuildRecord":
        try:
            data = json.loads(text)
            if not isinstance(data, dict):
                raise TypeError(f"a JSON {type(data).__name__}, not an object")
            digest = data.pop(RECORD_DIGEST, None)
            # Records written before the digest have none and are read as they are.
            if digest is not None and digest != _record_digest(data):
                raise FileFormatError(
                    f"{where} was changed after the build (its content no longer matches "
                    f"its {RECORD_DIGEST}): a run's record is fixed once built; build the "
                    "run again rather than editing it")
            missing = {f.name for f in fields(cls) if f.default is MISSING} - set(data)
            if missing:
                raise KeyError(", ".join(sorted(missing)))
            data["frames"] = tuple(Frame(**f) for f in data["frames"])
            data["coefficients"] = Coefficients.from_dict(data["coefficients"])
            data["provenance"] = Provenance(**data["provenance"])
            data["shape"] = WadShape(**data["shape"])
            return cls(**{f.name: data[f.name] for f in fields(cls) if f.name in data})
        except json.JSONDecodeError as exc:
            raise FileFormatError(f"{where} is not valid JSON: {exc}") from exc
        except (KeyError, TypeError) as exc:
            raise FileFormatError(f"{where} is not a build record of this wadsim "
                                  f"(missing or unexpected: {exc}); build the run again") \
                from exc


#: How much slower a run is while another busy process shares the project's 2-core
#: machine: one rank measured 1.8-2.2 M atom-steps/s beside a second run against 3.0 M
#: alone (docs/benchmarks.md; 1.81 M for the punch run of docs/attribution.md beside the
#: tests, 2026-12-22). The build's estimate is for a run alone; its summary gives both.
SHARED_CORE_SLOWDOWN = 1.5


#: The build record's key for the SHA-256 of the rest of it.
RECORD_DIGEST = "record_digest"


def _record_digest(data: dict) -> str:
    """SHA-256 of a record's content, its keys sorted (JSON numbers round-trip exactly)."""
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
