"""The run folder: every file a compression run keeps, and the only code that touches them.

Build, run, analysis and report reach a folder through :class:`RunDir` and nothing else:
its paths, the lock, the build record it reads and writes (the record itself, typed, is
:class:`wadsim.record.BuildRecord`), the frames table, completeness, the resume point and
the roll-back of a killed run, and reference sharing. The names of
the files the deck itself writes come from the protocol (:mod:`wadsim.protocol.compression`)
and the runner (:mod:`wadsim.lammps.runner`); this module joins them to a folder.

====================  ====================================================================
``scene.toml``        the fully resolved scene (every key, its value)
``wad.npz``           the generated wad (:meth:`wadsim.fibres.wad.Wad.load`)
``wad.data``          LAMMPS data file
``in.wad``            LAMMPS deck: ``cd OUT && lmp -in in.wad`` (or under ``mpiexec``)
``build.json``        the build record: coefficients, box, frame schedule, estimates,
                      provenance, digests of the inputs (:class:`BuildRecord`)
``thermo.dat``        raw thermo rows of the run (every ``thermo_every`` steps)
``frames.dat``        raw rows of the recorded frames
``frames/``           ``atoms.NNNN.dump`` and ``contacts.NNNN.dump`` of frame NNNN
``checkpoint.NNNN.restart``, ``reference.restart``, ``final.restart``  LAMMPS restarts
``in.resume``         the rest of a killed run's deck, from its newest checkpoint
``log.lammps``        LAMMPS log (``log.killed.N.lammps``: the log of the N-th killed run)
``wadsim.lock``       held by the process running or analysing the folder
``frames.csv``        the frames table (:func:`wadsim.protocol.frames.frames_table`)
``resets.dat``, ``resets.csv``  a relaxed reference's rest-shape resets, one row each
                      (:func:`wadsim.protocol.frames.resets_table`)
``reference_from.json``  where the frames up to ρ0 came from, if from another run's
                      (:meth:`RunDir.take_reference`)
``results.csv``       one row per frame: ρ, S, l_c, ... (:mod:`wadsim.analysis`)
``segments.csv``, ``crossings.csv``, ``thresholds.csv``  the analysis' detail tables
====================  ====================================================================
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import pandas as pd

from .errors import FileFormatError, FolderInUseError, InputError
from .fibres.wad import Wad
from .fileio import atomic_write_set, atomic_write_text, check_manifest, file_digest
from .lammps.deck import THERMO_FILE
from .lammps.runner import LOG_FILE
from .lammps.thermo import read_thermo
from . import layout
from .protocol import compression
from .protocol.frames import frames_table, resets_table
from .scene import Scene

# The names, from the one declared layout (wadsim.layout).
DECK_FILE = layout.DECK.name
RESUME_DECK_FILE = layout.RESUME_DECK.name
WAD_FILE = layout.WAD.name
SCENE_FILE = layout.SCENE.name
BUILD_FILE = layout.BUILD.name
FRAMES_CSV = layout.FRAMES_TABLE.name
RESETS_CSV = layout.RESETS_TABLE.name
RESULTS_CSV = layout.RESULTS.name
SEGMENTS_CSV = layout.SEGMENTS.name
CROSSINGS_CSV = layout.CROSSINGS.name
THRESHOLDS_CSV = layout.THRESHOLDS.name
NONAFFINITY_CSV = layout.NONAFFINITY.name
#: The log of the n-th killed run of a folder (n = 1, 2, ...), kept for a post-mortem.
KILLED_LOG_FILE = layout.KILLED_LOG.format
#: The onset scan's run folder, inside a run folder whose ρ0 it set (reference_over_onset).
ONSET_DIR = layout.ONSET_DIR.name
#: Held by the process that runs or analyses the folder (pid, host, command, since).
LOCK_FILE = layout.LOCK.name
#: Where a run whose frames up to ρ0 were taken from another run's says so
#: (:meth:`RunDir.take_reference`).
REFERENCE_SOURCE_FILE = layout.REFERENCE_SOURCE.name
#: The inputs whose digests the build record keeps: a run's results are theirs alone.
DIGESTED = layout.DIGESTED



# The build record and its provenance live in wadsim.record; the folder reads and writes it.
from .record import RECORD_DIGEST, BuildRecord  # noqa: E402


# -- the folder ----------------------------------------------------------------------------

def _lock_holder(path: Path) -> dict | None:
    """Who holds the lock at ``path``, or None if it is stale (its process is gone, or the
    file was left empty by a writer that died a minute or more ago)."""
    try:
        holder = json.loads(path.read_text() or "{}")
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        holder = {}
    if not isinstance(holder, dict):
        # Not a lock wadsim wrote: held by no process we can name, but not ours to break.
        return {"command": "(a lock file wadsim did not write)", "pid": "?"}
    if not holder:
        try:
            age = datetime.datetime.now().timestamp() - path.stat().st_mtime
        except OSError:
            return None
        return None if age > 60 else {"command": "(starting)"}
    if holder.get("host") == socket.gethostname():
        try:
            os.kill(int(holder["pid"]), 0)
        except ProcessLookupError:
            return None
        except (PermissionError, KeyError, ValueError, TypeError):
            pass
    return holder


class RunDir:
    """One run folder (see the module docstring for its files).

    Reading methods cache what they parse (the frames table until ``frames.dat`` changes),
    so a whole ``wadsim run`` parses each file once.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._record: BuildRecord | None = None
        self._frames: tuple[tuple[int, int], pd.DataFrame] | None = None

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    # -- paths ------------------------------------------------------------------------
    @property
    def deck(self) -> Path:
        return self.path / DECK_FILE

    @property
    def resume_deck(self) -> Path:
        return self.path / RESUME_DECK_FILE

    @property
    def data(self) -> Path:
        return self.path / compression.DATA_FILE

    @property
    def wad_file(self) -> Path:
        return self.path / WAD_FILE

    @property
    def scene_file(self) -> Path:
        return self.path / SCENE_FILE

    @property
    def record_file(self) -> Path:
        return self.path / BUILD_FILE

    @property
    def frames_file(self) -> Path:
        return self.path / compression.FRAMES_FILE

    @property
    def thermo_file(self) -> Path:
        return self.path / THERMO_FILE

    @property
    def frames_dir(self) -> Path:
        return self.path / compression.FRAMES_DIR

    @property
    def onset_dir(self) -> Path:
        return self.path / ONSET_DIR

    @property
    def final_restart(self) -> Path:
        return self.path / compression.FINAL_RESTART

    @property
    def log(self) -> Path:
        return self.path / LOG_FILE

    def snapshot(self, kind: str, k: int) -> Path:
        """``frames/{kind}.NNNN.dump`` of frame ``k`` (kind "atoms" or "contacts", or the
        protocol check's "check_atoms", "check_contacts")."""
        entry = {"atoms": layout.ATOMS_DUMP, "contacts": layout.CONTACTS_DUMP,
                 "check_atoms": layout.CHECK_ATOMS_DUMP,
                 "check_contacts": layout.CHECK_CONTACTS_DUMP}[kind]
        return self.path / entry(k)

    def table(self, name: str) -> Path:
        """A table the run writes (:data:`FRAMES_CSV`, :data:`RESULTS_CSV`, ...)."""
        return self.path / name

    # -- reading -----------------------------------------------------------------------
    def is_built(self) -> bool:
        return self.record_file.is_file()

    def record(self) -> BuildRecord:
        """The build record; FileFormatError if the folder was not built."""
        if self._record is None:
            try:
                text = self.record_file.read_text()
            except OSError as exc:
                raise FileFormatError(f"{self.record_file} is missing: run `python -m wadsim "
                                      f"build ... -o {self.path}` first") from exc
            self._record = BuildRecord.from_json(text, str(self.record_file))
        return self._record

    def scene(self) -> Scene:
        if not self.scene_file.is_file():
            raise FileFormatError(f"{self.scene_file} is missing: {self.path} is an "
                                  "incomplete build; remove it and build again")
        return Scene.load(self.scene_file)

    def wad(self) -> Wad:
        return Wad.load(self.wad_file)

    def raw_frames(self) -> pd.DataFrame:
        """The rows of ``frames.dat`` as written (FileFormatError if missing)."""
        return read_thermo(self.frames_file)

    def frames(self) -> pd.DataFrame:
        """The frames table (:func:`wadsim.protocol.frames.frames_table`)."""
        try:
            stat = self.frames_file.stat()
        except OSError as exc:
            raise FileFormatError(f"{self.frames_file} is missing: the run in {self.path} "
                                  "has recorded no frame") from exc
        key = (stat.st_mtime_ns, stat.st_size)
        if self._frames is None or self._frames[0] != key:
            raw = self.raw_frames()
            try:
                record = self.record()
                table = frames_table(raw, record.side, record.timestep)
            except KeyError as exc:
                raise FileFormatError(f"frames table {self.frames_file}: {exc.args[0]}") \
                    from exc
            self._frames = (key, table)
        return self._frames[1].copy()

    @property
    def check_frames_file(self) -> Path:
        return self.path / compression.CHECK_FRAMES_FILE

    def check_frames(self) -> pd.DataFrame | None:
        """The protocol check's frames (``protocol_check``; the frames table's columns),
        or None for a run without one."""
        if not self.check_frames_file.is_file():
            return None
        try:
            record = self.record()
            return frames_table(read_thermo(self.check_frames_file), record.side,
                                record.timestep)
        except KeyError as exc:
            raise FileFormatError(f"frames table {self.check_frames_file}: {exc.args[0]}") \
                from exc

    def resets(self) -> pd.DataFrame | None:
        """The rest-shape resets of a relaxed reference
        (:func:`wadsim.protocol.frames.resets_table`, with the reference frame's stress),
        or None for a run without them (or written before wadsim recorded them)."""
        path = self.path / compression.RESETS_FILE
        if not path.is_file():
            return None
        frames = self.frames()
        reference = frames.loc[frames["stage"] == "reference", "S_top_over_Ef"]
        try:
            return resets_table(read_thermo(path),
                                float(reference.iloc[0]) if len(reference) else None)
        except KeyError as exc:
            raise FileFormatError(f"resets table {path}: {exc.args[0]}") from exc

    def is_complete(self) -> bool:
        """True if the run recorded every frame, with its snapshots: what is on disk, not
        whether the deck got as far as its final restart."""
        try:
            frames = self.frames()
            if len(frames) != self.record().n_records:
                return False
        except FileFormatError:
            return False
        return all(self.snapshot(kind, int(k)).is_file() for k in frames["frame"]
                   for kind in ("atoms", "contacts"))

    def require_complete(self) -> None:
        if not self.is_complete():
            raise FileFormatError(f"the run in {self.path} is not complete: finish it with "
                                  f"`python -m wadsim run -o {self.path}` first")

    def checkpoints(self) -> list[int]:
        return sorted(int(p.name.split(".")[1]) for p in self.path.glob(layout.CHECKPOINT.glob)
                      if layout.CHECKPOINT.matches(p.name))

    def snapshots(self) -> list[tuple[int, Path]]:
        """(frame index, path) of every snapshot in :attr:`frames_dir`, the protocol
        check's included (``[check_]atoms|contacts.NNNN.dump``), sorted by path."""
        dumps = (layout.ATOMS_DUMP, layout.CONTACTS_DUMP, layout.CHECK_ATOMS_DUMP,
                 layout.CHECK_CONTACTS_DUMP)
        found = []
        for path in sorted(self.frames_dir.glob("*.dump")):
            relative = path.relative_to(self.path).as_posix()
            if any(entry.matches(relative) for entry in dumps):
                found.append((int(path.name.split(".")[1]), path))
        return found

    def resume_point(self) -> int | None:
        """The newest frame with both a complete checkpoint and its row in the frames
        table (checkpoints are renamed into place only once complete), or None."""
        found = self.checkpoints()
        if not found or not self.frames_file.is_file():
            return None
        try:
            recorded = set(self.raw_frames()["frame"].astype(int))
        except (FileFormatError, KeyError):
            return None
        usable = [k for k in found if k in recorded]
        return usable[-1] if usable else None

    def work_until(self, after: int) -> float:
        """The top punch's work [E_f·d³] over frames 0..``after`` (for the energy guards of
        a resumed deck)."""
        raw = self.raw_frames()
        return float(raw.loc[raw["frame"].astype(int) <= after, "work_over_Efd3"].sum())

    # -- writing -----------------------------------------------------------------------
    def create(self) -> bool:
        """Make the folder and its snapshot folder; True if the folder is new."""
        new = not self.path.exists()
        self.frames_dir.mkdir(parents=True, exist_ok=True)
        return new

    def write_build(self, scene: Scene, record: BuildRecord, deck_text: str) -> BuildRecord:
        """The scene, the deck and, last, the record with the digests of the inputs (the
        wad and data file are written before, by their own writers, to :attr:`wad_file`
        and :attr:`data`). Returns the record as written."""
        atomic_write_text(self.deck, deck_text)
        atomic_write_text(self.scene_file, scene.to_toml())
        record = replace(record, inputs_digest={name: file_digest(self.path / name)
                                                for name in DIGESTED})
        atomic_write_text(self.record_file, record.to_json())
        self._record = record
        return record

    def check_inputs(self, archived: bool = False) -> None:
        """Refuse (InputError) a folder whose scene, data file or deck changed after the
        build: its frames, if any, would be labelled with inputs they did not come from.
        ``archived`` accepts a run kept as its tables (scene.toml, build.json and the CSV
        tables, as docs/ keeps them): its data file and deck may be missing, but what is
        there must still match the record."""
        record = self.record()

        def differs(name: str) -> bool:
            path = self.path / name
            if not path.is_file():        # a kept run has no data file or deck
                return not archived or name == SCENE_FILE
            return file_digest(path) != record.inputs_digest.get(name)

        changed = [name for name in DIGESTED if differs(name)]
        if changed:
            raise InputError(
                f"{', '.join(str(self.path / n) for n in changed)} no longer "
                f"{'matches' if len(changed) == 1 else 'match'} the build record "
                f"({self.record_file}): a run's inputs are fixed once built; build into "
                f"another folder, or start over with `python -m wadsim build ... --force "
                f"-o {self.path}`")

    def has_run(self) -> bool:
        """True if a run has recorded anything here (frames, checkpoints, snapshots)."""
        return self.frames_file.is_file() or bool(self.checkpoints()) or \
            (self.frames_dir.is_dir() and any(self.frames_dir.glob("*.dump")))

    def holds_results(self) -> bool:
        """True if the folder holds a run's tables (an archive keeps them without frames):
        a build over them would leave old numbers under a new scene."""
        return bool(layout.owned(self.path, roles=("table",))) if self.path.is_dir() \
            else False

    def clear(self) -> None:
        """Remove every file of this folder that the layout names (:func:`wadsim.layout.
        owned`), the lock aside, and nothing else: files of the user's beside them stay,
        and so do ``frames/`` and the onset folder if they hold any."""
        roles = tuple(r for r in layout.ROLES if r != "lock")
        for path in layout.owned(self.path, roles=roles):
            path.unlink(missing_ok=True)
        if self.frames_dir.is_dir() and not any(self.frames_dir.iterdir()):
            self.frames_dir.rmdir()
        if self.onset_dir.is_dir():
            RunDir(self.onset_dir).clear()
            (self.onset_dir / LOCK_FILE).unlink(missing_ok=True)
            if not any(self.onset_dir.iterdir()):
                self.onset_dir.rmdir()
        self._record, self._frames = None, None

    @contextmanager
    def lock(self, command: str) -> Iterator[None]:
        """Hold the folder for ``command`` (run, analyze): a second process that asks is
        told who holds it (FolderInUseError). A lock left by a process that is gone (same
        host, no such pid) is taken over."""
        path = self.path / LOCK_FILE
        mine = {"pid": os.getpid(), "host": socket.gethostname(), "command": command,
                "since": datetime.datetime.now(datetime.timezone.utc)
                .isoformat(timespec="seconds")}
        # The folders this makes, outermost first: removed again if the command made
        # nothing in them (`analyze typo/path` must not leave typo/ behind).
        made = [p for p in (self.path, *self.path.parents) if not p.exists()][::-1]
        self.path.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
            except FileExistsError:
                holder = _lock_holder(path)
                if holder is None:              # stale: its process is gone
                    path.unlink(missing_ok=True)
                    continue
                raise FolderInUseError(
                    f"{self.path} is in use: `{holder.get('command', '?')}` by pid "
                    f"{holder.get('pid', '?')} on {holder.get('host', '?')} since "
                    f"{holder.get('since', '?')} ({path}); wait for it to finish, or "
                    "remove the lock if that process is gone") from None
            with os.fdopen(fd, "w") as fh:
                json.dump(mine, fh)
            break
        else:       # a stale lock taken over twice and recreated each time: another taker
            raise FolderInUseError(f"{self.path} is being taken by another process ({path}); "
                                   "try again")
        try:
            yield
        finally:
            path.unlink(missing_ok=True)
            for folder in reversed(made):               # innermost first
                if folder.is_dir() and not any(folder.iterdir()):
                    folder.rmdir()

    def write_table(self, name: str, table: pd.DataFrame) -> Path:
        return atomic_write_text(self.table(name), table.to_csv(index=False))

    def write_tables(self, tables: dict[str, pd.DataFrame]) -> None:
        """Write tables as one set: all renamed into place once all are written."""
        atomic_write_set({self.table(name): t.to_csv(index=False)
                          for name, t in tables.items()},
                         manifest=self.path / layout.TABLES_MANIFEST.name)

    def check_tables(self) -> None:
        """Refuse (FileFormatError) analysis tables that are not one whole set: a file its
        manifest lists that is missing or changed, or, in a folder built by a wadsim that
        writes manifests (its record carries a digest), tables without one. Folders from
        before manifests are read as they are."""
        manifest = self.path / layout.TABLES_MANIFEST.name
        if manifest.is_file():
            check_manifest(manifest)
            return
        tables = [e.name for e in layout.ANALYSIS_SET if (self.path / e.name).is_file()]
        if tables and self.is_built() and \
                RECORD_DIGEST in json.loads(self.record_file.read_text() or "{}"):
            raise FileFormatError(f"{self.path} holds {tables[0]} without the manifest "
                                  f"of its set ({manifest.name}): a write that did not finish, "
                                  "or tables picked by hand; analyse the run again, or keep "
                                  "a run's tables with `wadsim archive`")

    def read_table(self, name: str) -> pd.DataFrame:
        path = self.table(name)
        try:
            return pd.read_csv(path)
        except FileNotFoundError as exc:
            raise FileFormatError(f"{path} is missing: run `python -m wadsim run -o "
                                  f"{self.path}` (or analyze) first") from exc
        except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError,
                UnicodeDecodeError) as exc:
            raise FileFormatError(f"cannot read {path}: {exc}") from exc

    @staticmethod
    def _trim_frames(path: Path, after: int) -> int:
        """Keep the rows of frames 0..``after`` (and complete lines only); returns the
        step of the last kept row."""
        lines = path.read_text().splitlines(keepends=True)
        kept = [ln for ln in lines if ln.startswith("#") or
                (ln.strip() and ln.endswith("\n") and int(float(ln.split()[0])) <= after)]
        steps = [int(float(ln.split()[2])) for ln in kept if not ln.startswith("#")]
        atomic_write_text(path, "".join(kept))
        return max(steps, default=0)

    @staticmethod
    def _trim_thermo(path: Path, step: int) -> None:
        """Keep the rows up to ``step`` (comments only where they head a kept row)."""
        rows = path.read_text().splitlines(keepends=True)
        kept, comments = rows[:1], []
        for ln in rows[1:]:
            if ln.startswith("#"):
                comments.append(ln)
            elif ln.strip() and ln.endswith("\n") and int(float(ln.split()[0])) <= step:
                kept += comments + [ln]
                comments = []
        atomic_write_text(path, "".join(kept))

    def roll_back(self, after: int) -> None:
        """Remove what a killed run wrote after frame ``after``'s checkpoint: later rows of
        the frames and thermo files and later snapshots (the resumed run writes them
        again); the killed run's log is kept as :data:`KILLED_LOG_FILE`."""
        step = self._trim_frames(self.frames_file, after)
        if self.thermo_file.is_file():
            self._trim_thermo(self.thermo_file, step)
        # The protocol check's holds repeat steps of the run's own: trim them by their own
        # frames table (a check hold longer than the run's own ends past its checkpoint).
        check_thermo = self.path / compression.CHECK_THERMO_FILE
        if self.check_frames_file.is_file():
            check_step = self._trim_frames(self.check_frames_file, after)
            if check_thermo.is_file():
                self._trim_thermo(check_thermo, check_step)
        for index, path in self.snapshots():
            if index > after:
                path.unlink()
        if self.log.is_file():
            n = 1
            while (self.path / KILLED_LOG_FILE.format(n)).exists():
                n += 1
            self.log.replace(self.path / KILLED_LOG_FILE.format(n))

    # -- a reference shared by two runs ------------------------------------------------
    @property
    def reference_source_file(self) -> Path:
        return self.path / REFERENCE_SOURCE_FILE

    def reference_source(self) -> dict | None:
        """What :meth:`take_reference` recorded (the source run and the frames taken from
        it), or None for a run that made its own reference."""
        path = self.reference_source_file
        if not path.is_file():
            return None
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise FileFormatError(f"cannot read {path}: {exc}") from exc

    def reference_source_path(self) -> Path | None:
        """The folder :meth:`take_reference` took the frames up to ρ0 from (resolved; the
        record keeps it relative to this folder), or None for a run that made its own."""
        taken = self.reference_source()
        return None if taken is None else (self.path / taken["source"]).resolve()

    def reference_index(self) -> int:
        """The index of the frame recorded at ρ0 before any relaxation (stage reference)."""
        return next(f.index for f in self.record().frames if f.stage == "reference")

    def has_reference(self) -> bool:
        """True once the run has recorded its reference frame and written the checkpoint
        after it (which comes after the frame's snapshots and the reference restart)."""
        made = self.checkpoints()
        try:
            recorded = set(self.raw_frames()["frame"].astype(int))
        except (FileFormatError, KeyError):
            return False
        return bool(made) and max(made) >= self.reference_index() and \
            self.reference_index() in recorded

    def in_use(self) -> bool:
        """True while a live process holds the folder (:meth:`lock`)."""
        path = self.path / LOCK_FILE
        return path.is_file() and _lock_holder(path) is not None

    def held_by_another(self) -> dict | None:
        """Who holds the folder, where that is a live process other than this one."""
        path = self.path / LOCK_FILE
        holder = _lock_holder(path) if path.is_file() else None
        if holder is None or (holder.get("pid") == os.getpid()
                              and holder.get("host") == socket.gethostname()):
            return None
        return holder

    def take_reference(self, source: "RunDir") -> int:
        """Start this built, not yet run folder from the frames ``source`` recorded up to
        and including its reference, instead of compacting the same wad again; returns the
        reference's frame index, from whose checkpoint ``wadsim run`` then resumes.

        Allowed only where the two runs reach the reference in the same state: the same
        data file and the same deck commands up to its checkpoint
        (:func:`~wadsim.protocol.compression.deck_through_frame`), which holds for the
        unrelaxed and relaxed runs at ρ0 of one wad (they differ only after it). The
        copied frames are then those this run would have made itself (a resumed run
        repeats a run's frames to the last bit). ``source`` may still be running: what
        it wrote after the reference is left out. :data:`REFERENCE_SOURCE_FILE`, written
        last, records where the frames came from."""
        if self.has_run():
            raise InputError(f"{self.path} already holds a run of its own; a reference is "
                             "taken only into a run not yet started")
        if source.path.resolve() == self.path.resolve():
            raise InputError(f"the reference source is the run itself ({self.path})")
        record, theirs = self.record(), source.record()
        last = self.reference_index()
        if source.reference_index() != last:
            raise InputError(f"{source.path} records its reference as frame "
                             f"{source.reference_index()}, this run as frame {last}: not the "
                             "same schedule up to ρ0")
        data = compression.DATA_FILE
        if record.inputs_digest.get(data) != theirs.inputs_digest.get(data):
            raise InputError(f"{source.path} was built from another wad (its {data} "
                             f"differs): a reference is shared only by runs of one wad")
        ours = record.reference_deck_digest
        if ours is None or theirs.reference_deck_digest is None:
            old = self.path if ours is None else source.path
            raise InputError(f"{old} was built before build records kept the digest of the "
                             "deck up to ρ0: build it again to share its reference")
        if theirs.reference_deck_digest != ours:
            raise InputError(f"{source.path} reaches its reference with other commands "
                             f"than {self.path} (their {DECK_FILE} differ before frame "
                             f"{last + 1}): only runs whose scenes differ after ρ0 share it")
        # A checkpoint is renamed into place after its frame's snapshots, and the
        # reference restart is written just before frame `last`'s checkpoint: once that
        # (or a later one) exists, the restart is whole, and a running source never
        # removes it (it does remove older checkpoints).
        if not source.has_reference():
            raise InputError(f"{source.path} has not yet recorded its reference (frame "
                             f"{last}, with its checkpoint): run it that far first")
        state = source.path / compression.REFERENCE_RESTART
        if not state.is_file():
            raise InputError(f"{source.path} has no {compression.REFERENCE_RESTART}: its "
                             "state at ρ0 is not kept")
        self.frames_dir.mkdir(parents=True, exist_ok=True)
        copied = [(source.frames_file, self.frames_file)]
        for name in (THERMO_FILE, compression.CHECK_FRAMES_FILE,
                     compression.CHECK_THERMO_FILE):
            if (source.path / name).is_file():
                copied.append((source.path / name, self.path / name))
        copied += [(path, self.frames_dir / path.name)
                   for index, path in source.snapshots() if index <= last]
        copied += [(state, self.path / compression.REFERENCE_RESTART),
                   (state, self.path / compression.CHECKPOINT.format(last))]
        for src, dst in copied:            # the checkpoint last: then the frames are whole
            tmp = dst.with_name(f".{dst.name}.tmp")
            shutil.copyfile(src, tmp)
            os.replace(tmp, dst)
        self.roll_back(last)
        atomic_write_text(self.reference_source_file, json.dumps({
            # Relative to this folder, so that the record still points at the source when
            # the study travels (an archive keeps the same case/seed layout).
            "source": os.path.relpath(source.path.resolve(), self.path.resolve()),
            "frames": list(range(last + 1)),
            "source_inputs_digest": theirs.inputs_digest,
            "deck_digest": ours,
            "taken_utc": datetime.datetime.now(datetime.timezone.utc)
            .isoformat(timespec="seconds")}, indent=1) + "\n")
        self._frames = None
        return last
