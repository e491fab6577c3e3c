"""The run folder's layout: every file and folder a run may hold, named once, with its role.

The deck writer, the compression blocks, the runner, the run folder, the archive and the
onset take their file names from here, and ``build --force`` and :meth:`RunDir.clear
<wadsim.rundir.RunDir.clear>` remove exactly what an entry names (:func:`owned`): a file
of the user's beside them (``frames/my_overlay.dump``, ``checkpoint.mine.restart``) is not
wadsim's and stays. ``tests/test_layout.py`` fails if a module spells one of these names
itself.

A name is a path relative to the run folder; ``{k}`` stands for a frame index written with
four digits, ``{n}`` for a positive integer.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

#: What an entry is for. ``input``: written by build, digested, read by LAMMPS;
#: ``record``: wadsim's own account of the folder; ``raw output``: written by the deck;
#: ``table``: written by the analysis from the raw output; ``restart``: LAMMPS restarts;
#: ``scratch``: transient files of a running deck; ``log``: what LAMMPS printed;
#: ``lock``: held by a live process; ``folder``: a folder of other entries (or, for the
#: onset, a run folder of its own).
ROLES = ("input", "record", "raw output", "table", "restart", "scratch", "log", "lock",
         "folder")


@dataclass(frozen=True)
class Entry:
    """One file or folder of a run folder."""

    name: str
    role: str
    doc: str

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"role {self.role!r} of {self.name} is not one of {ROLES}")

    @property
    def is_pattern(self) -> bool:
        return "{" in self.name

    @property
    def format(self) -> str:
        """A ``str.format`` template: ``checkpoint.{:04d}.restart`` for ``{k}``."""
        return self.name.replace("{k}", "{:04d}").replace("{n}", "{}")

    def __call__(self, index: int | None = None) -> str:
        """The name (of frame or count ``index``, for a pattern)."""
        if not self.is_pattern:
            return self.name
        if index is None:
            raise ValueError(f"{self.name} needs an index")
        return self.format.format(int(index))

    @property
    def glob(self) -> str:
        """A glob that finds candidates (:meth:`matches` then decides)."""
        return self.name.replace("{k}", "*").replace("{n}", "*")

    def matches(self, relative: str) -> bool:
        """Whether ``relative`` (a POSIX path relative to the run folder) is this entry."""
        if not self.is_pattern:
            return relative == self.name
        parts = [re.escape(p) for p in re.split(r"\{[kn]\}", self.name)]
        holes = re.findall(r"\{([kn])\}", self.name)
        regex = parts[0] + "".join(
            (r"\d{4,}" if hole == "k" else r"[1-9]\d*") + part
            for hole, part in zip(holes, parts[1:]))
        return re.fullmatch(regex, relative) is not None


# -- inputs ----------------------------------------------------------------------------------
SCENE = Entry("scene.toml", "input", "the fully resolved scene")
WAD = Entry("wad.npz", "input", "the wad (wadsim.fibres.wad.Wad.load)")
DATA = Entry("wad.data", "input", "the wad as a LAMMPS data file")
DECK = Entry("in.wad", "input", "the LAMMPS deck (cd OUT && lmp -in in.wad)")
RESUME_DECK = Entry("in.resume", "input", "the deck that resumes a killed run")
RUNNER_DECK = Entry("in.wadsim", "input", "the deck as the runner hands it to LAMMPS")
# -- records ---------------------------------------------------------------------------------
BUILD = Entry("build.json", "record", "the build record: coefficients, box, schedule, cost, "
              "provenance, SHA-256 of the inputs, the onset ρ0 was set from")
REFERENCE_SOURCE = Entry("reference_from.json", "record",
                         "where the frames up to ρ0 came from (run --reference-from)")
# -- raw output of the deck ------------------------------------------------------------------
FRAMES_RAW = Entry("frames.dat", "raw output", "one raw row per recorded frame")
THERMO = Entry("thermo.dat", "raw output", "thermo every thermo_every steps")
RESETS_RAW = Entry("resets.dat", "raw output", "relaxed reference: each rest-shape reset")
CHECK_FRAMES_RAW = Entry("frames_check.dat", "raw output", "the protocol check's frames")
CHECK_THERMO = Entry("thermo_check.dat", "raw output", "the protocol check's thermo")
RELAXED_DATA = Entry("relaxed.data", "raw output",
                     "relaxed reference: the state at ρ0 with its rest shape reset, re-read "
                     "as a data file")
FRAMES_DIR = Entry("frames", "folder", "the snapshots of every frame")
ATOMS_DUMP = Entry("frames/atoms.{k}.dump", "raw output", "the beads of frame k")
CONTACTS_DUMP = Entry("frames/contacts.{k}.dump", "raw output",
                      "bead pairs, distances and forces of frame k")
CONTACTS_PACKED = Entry("frames/contacts.{k}.npz", "table",
                        "an archive's contacts snapshot of frame k, packed (ρ0, a middle "
                        "frame and the last: every bead contact's pair, distance and force)")
ATOMS_PACKED = Entry("frames/atoms.xtc", "table",
                     "an archive's bead positions of the frames its contacts snapshots "
                     "are of, in one XTC file (1e-3 d; each frame's step is its index)")
CHECK_ATOMS_DUMP = Entry("frames/check_atoms.{k}.dump", "raw output",
                         "the protocol check's beads of frame k")
CHECK_CONTACTS_DUMP = Entry("frames/check_contacts.{k}.dump", "raw output",
                            "the protocol check's bead pairs of frame k")
# -- tables of the analysis ------------------------------------------------------------------
FRAMES_TABLE = Entry("frames.csv", "table", "the frames table: ρ, punch stresses, settled")
RESETS_TABLE = Entry("resets.csv", "table", "the rest-shape resets, tabulated")
RESULTS = Entry("results.csv", "table", "one row per frame: ρ, S, l_c, contacts, ...")
SEGMENTS = Entry("segments.csv", "table", "every segment between load-bearing contacts")
CROSSINGS = Entry("crossings.csv", "table", "every fibre crossing of every frame")
THRESHOLDS = Entry("thresholds.csv", "table", "l_c for each load-bearing threshold")
CROSSINGS_PACKED = Entry("crossings.npz", "table",
                         "an archive's crossings: every crossing's fibres, contour "
                         "positions, force and load-bearing flag, packed; l_c and the "
                         "segments are recomputed from it (wadsim.archive.read_segments)")
SEGMENTS_PACKED = Entry("segments.npz", "table",
                        "the segments.csv of an archive made before archives kept the "
                        "crossings, packed (wadsim.archive.read_segments)")
ONSET_RESULT = Entry("onset.json", "table",
                     "an onset scan's onset, read off its frames (wadsim.builder.scan_onset_of)")
NONAFFINITY = Entry("nonaffinity.csv", "table", "per-bead nonaffinity (on request)")
PROFILE = Entry("profile.csv", "table", "density profiles between the punches")
TABLES_MANIFEST = Entry("tables.sha256.json", "record",
                        "the analysis' tables as one set: each one's SHA-256, written last")
# -- restarts --------------------------------------------------------------------------------
CHECKPOINT = Entry("checkpoint.{k}.restart", "restart", "the state after frame k")
CHECKPOINT_TMP = Entry("checkpoint.tmp.restart", "restart",
                       "a checkpoint being written (renamed when whole)")
REFERENCE_RESTART = Entry("reference.restart", "restart", "the state at ρ0")
FINAL_RESTART = Entry("final.restart", "restart", "the state at the end")
PREHOLD_RESTART = Entry("prehold.restart", "restart", "the state before a frame's hold")
INTERRUPT_RESTART = Entry("interrupted.restart", "restart", "written on a stop request")
# -- scratch, logs, lock ---------------------------------------------------------------------
STOP = Entry("wadsim.stop", "scratch", "asks the running deck to stop after its run block")
LOG = Entry("log.lammps", "log", "LAMMPS' log")
SCREEN = Entry("screen.lammps", "log", "what LAMMPS printed")
KILLED_LOG = Entry("log.killed.{n}.lammps", "log", "the log of the n-th killed run")
LOCK = Entry("wadsim.lock", "lock", "present while a process runs or analyses the folder")
ONSET_DIR = Entry("onset", "folder", "the onset scan that sets ρ0 (a run folder of its "
                  "own); until it has run, scene.toml is the scene as given")

ENTRIES = tuple(v for v in dict(globals()).values() if isinstance(v, Entry))
#: The tables one analysis writes as one set, under :data:`TABLES_MANIFEST`.
ANALYSIS_SET = (RESULTS, SEGMENTS, CROSSINGS, THRESHOLDS, NONAFFINITY)
#: The inputs whose digests the build record keeps: a run's results are theirs alone.
DIGESTED = (SCENE.name, DATA.name, DECK.name)


def entry_of(relative: str) -> Entry | None:
    """The entry that names ``relative`` (a POSIX path in a run folder), or None."""
    for entry in ENTRIES:
        if entry.role != "folder" and entry.matches(relative):
            return entry
    return None


def owned(folder: str | Path, roles: tuple[str, ...] = ROLES) -> list[Path]:
    """Every file in ``folder`` (and its ``frames/``) that an entry of ``roles`` names,
    sorted; the onset folder, a run folder of its own, is not descended into."""
    folder = Path(folder)
    found = []
    for entry in ENTRIES:
        if entry.role == "folder" or entry.role not in roles:
            continue
        for path in folder.glob(entry.glob):
            if path.is_file() and entry.matches(path.relative_to(folder).as_posix()):
                found.append(path)
    return sorted(set(found))


def foreign(folder: str | Path) -> list[Path]:
    """Files in ``folder`` (and its ``frames/``) that no entry names: the user's."""
    folder = Path(folder)
    candidates = [p for p in folder.iterdir() if p.is_file()] if folder.is_dir() else []
    frames = folder / FRAMES_DIR.name
    if frames.is_dir():
        candidates += [p for p in frames.iterdir() if p.is_file()]
    return sorted(p for p in candidates
                  if entry_of(p.relative_to(folder).as_posix()) is None)
