"""A study: cases × realizations of one base scene, each task a wadsim run, kept in a
signac data space.

A study is declared in a TOML file (``study.toml``)::

    seeds = [1, 2, 3]
    ranks = 1                       # MPI ranks of each run (mpiexec -n RANKS lmp)

    [base]                          # a scene, as in a scene file (extends = "..." too)
    extends = "smoke"

    [cases.unrelaxed_rho0]          # typed overrides of the base, one table per case
    [cases.relaxed_rho0]
    reference = "relaxed"

    [share_reference]               # optional: a case's runs take their frames up to ρ0
    relaxed_rho0 = "unrelaxed_rho0" # from the same seed's run of another case

    [onset_scan]                    # optional: how the onset ρ0 follows is measured,
    relaxation = "cundall"          # as overrides of the base's model and protocol
    relax_time = 6000.0

Each task (a case and a seed) is a signac job whose state point is ``{"case", "seed"}``;
its job folder holds the task's whole scene (``scene.toml``, what the run is built from),
and its run folder is ``CASE/seedK`` in the study's folder, named for people (a run
taking its reference from another records that one's path relative to it, and an
archive keeps the same layout, so the record still points right). A task's state is read
from that run folder alone, never from a marker of its own: ``pending`` (not built),
``built`` (built, not started), ``running`` (a live process holds it), ``stopped``
(started, not complete: ``run`` resumes it), ``done`` (complete and analysed), ``stale``
(built from another scene than the study's now). signac (Adorf et al., 2018) is the data space of the field's workflow manager,
signac-flow, whose templates submit each task to Slurm, PBS or LSF
(:mod:`wadsim.study.flow`).
"""

from __future__ import annotations

import os
import sys
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterator

import pandas as pd

from .. import layout
from ..errors import FileFormatError, InputError
from ..fileio import atomic_write_text
from ..rundir import RunDir
from ..scene import Scene, toml_value
from ..validation import reject_unknown

#: The study's declaration in its folder.
STUDY_FILE = "study.toml"
#: A task's scene inside its signac job folder (named as the run folder's own).
TASK_SCENE = layout.SCENE.name
#: Folders of a study folder that are not cases: signac's, the shared onset, the report.
ONSET_FOLDER = "onset"
RESERVED_NAMES = ("workspace", ONSET_FOLDER, "report")
#: Every state a task can be in, in the order a study goes through them.
STATES = ("pending", "built", "running", "stopped", "done", "stale")
_STUDY_KEYS = ("seeds", "ranks", "base", "cases", "share_reference", "onset_scan")


@dataclass(frozen=True)
class Task:
    """One run of a study: its case, seed, whole scene and folders."""

    case: str
    seed: int
    scene: Scene
    folder: Path                 # the signac job's folder
    run_folder: Path             # the run: CASE/seedK in the study's folder
    #: The run folder whose frames up to ρ0 this run takes (``share_reference``), or None.
    reference_from: Path | None = None

    @property
    def statepoint(self) -> dict[str, Any]:
        return {"case": self.case, "seed": self.seed}

    @property
    def run_dir(self) -> RunDir:
        return RunDir(self.run_folder)

    @property
    def scene_file(self) -> Path:
        return self.folder / TASK_SCENE

    def state(self) -> str:
        """The task's state (:data:`STATES`), read from its run folder."""
        run_dir = self.run_dir
        if not run_dir.is_built() and not (run_dir.path / layout.SCENE.name).is_file():
            return "pending"
        if run_dir.in_use():
            return "running"
        built = run_dir.scene()
        wanted = self.scene
        if not wanted.resolved:             # the run measured the onset ρ0 waits for
            built = built.without_onset() if built.resolved else built
        if built != wanted:
            return "stale"
        if run_dir.is_complete() and run_dir.table(layout.RESULTS.name).is_file():
            return "done"
        return "stopped" if run_dir.has_run() else "built"


#: How often a task that shares a reference looks whether its source has recorded it [s].
REFERENCE_POLL_S = 60.0


def _wait_for_reference(source: RunDir, task: Task, quiet: bool) -> None:
    """Wait while ``source`` is running towards the reference ``task`` takes from it."""
    told = False
    while not (source.is_built() and source.has_reference()):
        if not source.in_use():
            raise InputError(f"{source.path} has not recorded its reference and is not "
                             f"running: run its task before ({task.case}, seed {task.seed})")
        if not quiet and not told:
            print(f"{task.run_dir.path}: waiting for {source.path} to record its reference",
                  flush=True)
            told = True
        time.sleep(REFERENCE_POLL_S)


@dataclass(frozen=True)
class Study:
    """Cases × realizations of a base scene (see the module docstring).

    ``cases`` maps a case's name to its overrides of ``base``: scene keys and values of
    their own types (numbers, strings, booleans), never ``key=value`` strings; a key the
    base sets and a case must leave unset belongs out of the base. ``seeds`` are the realizations; ``ranks`` the MPI ranks of each run."""

    base: Scene
    cases: dict[str, dict[str, Any]]
    seeds: tuple[int, ...]
    ranks: int = 1
    share_reference: dict[str, str] = field(default_factory=dict)
    #: Overrides of the base's model and protocol for the onset scans (``[onset_scan]``):
    #: an onset belongs to the way it was measured, so a study whose ρ0 must stand at the
    #: same multiple of the onset as another study's declares that study's scan holds.
    onset_scan: dict[str, Any] = field(default_factory=dict)
    folder: Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not self.cases:
            raise InputError("cases must name at least one case")
        for name in self.cases:
            if not name or name[0] == "." or not all(c.isalnum() or c in "_-." for c in name):
                raise InputError(f"case names must be letters, digits, _, - and . (not "
                                 f"first), got {name!r}")
            if name in RESERVED_NAMES:
                raise InputError(f"case names must not be {', '.join(RESERVED_NAMES)} (folders "
                                 f"of the study itself), got {name!r}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise InputError(f"seeds must be distinct integers, at least one, got "
                             f"{list(self.seeds)}")
        if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in self.seeds):
            raise InputError(f"seeds must be integers >= 0, got {list(self.seeds)}")
        if isinstance(self.ranks, bool) or not isinstance(self.ranks, int) or \
                not 1 <= self.ranks <= 100_000:
            raise InputError(f"ranks must be an integer in [1, 100000], got {self.ranks!r}")
        for name in self.cases:               # every case's scene must be valid now
            self.scene(name, self.seeds[0])
        if self.onset_scan:
            if self.base.resolved:
                raise InputError("onset_scan is for a base whose rho0 follows an onset it "
                                 "does not give (reference_over_onset without "
                                 "onset_density): this base gives rho0")
            if self.scan_base().generation != self.base.generation:
                raise InputError("onset_scan may set model and protocol keys only: the "
                                 "onset belongs to the base's wad, whose generation keys "
                                 "it must leave as they are")
        for taker, source in self.share_reference.items():
            if taker not in self.cases or source not in self.cases or taker == source:
                raise InputError(f"share_reference maps a case to another case of the study "
                                 f"({', '.join(self.cases)}), got {taker!r} = {source!r}")

    # -- declaration ------------------------------------------------------------------
    @classmethod
    def from_mapping(cls, mapping: dict[str, Any], folder: Path | None = None) -> "Study":
        reject_unknown("study", mapping, _STUDY_KEYS)
        base = mapping.get("base", {})
        extends = base.get("extends") if isinstance(base, dict) else None
        if not isinstance(base, dict):
            raise InputError("base must be a table of scene keys")
        start = Scene.preset(extends) if extends else Scene()
        base_scene = Scene.from_mapping({k: v for k, v in base.items() if k != "extends"},
                                        base=start)
        cases = mapping.get("cases", {})
        if not isinstance(cases, dict) or not all(isinstance(v, dict) for v in cases.values()):
            raise InputError("cases must be tables, one per case: [cases.NAME]")
        seeds = mapping.get("seeds", [1])
        if not isinstance(seeds, list):
            raise InputError(f"seeds must be a list of integers, got {seeds!r}")
        shared = mapping.get("share_reference", {})
        if not isinstance(shared, dict):
            raise InputError("share_reference must be a table: TAKER = \"SOURCE\"")
        scan = mapping.get("onset_scan", {})
        if not isinstance(scan, dict):
            raise InputError("onset_scan must be a table of model and protocol keys")
        return cls(base_scene, {k: dict(v) for k, v in cases.items()}, tuple(seeds),
                   mapping.get("ranks", 1), dict(shared), dict(scan), folder)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Study":
        """A study from its file, or from the folder that holds its ``study.toml``."""
        path = Path(path)
        file = path / STUDY_FILE if path.is_dir() else path
        try:
            mapping = tomllib.loads(file.read_text(encoding="utf-8"))
        except OSError as exc:
            raise InputError(f"cannot read the study {file}: {exc.strerror}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise FileFormatError(f"{file} is not valid TOML: {exc}") from exc
        return cls.from_mapping(mapping, file.parent if path.is_dir() else None)

    def to_toml(self) -> str:
        """The declaration, the base written out whole (so that a preset that moves on
        does not move the study)."""
        lines = [f"seeds = {toml_value(list(self.seeds))}", f"ranks = {self.ranks}", "",
                 "[base]"]
        lines += [f"{k} = {toml_value(v)}" for k, v in self.base.to_flat().items()
                  if v is not None]
        for name, overrides in self.cases.items():
            lines += ["", f"[cases.{name}]"]
            lines += [f"{k} = {toml_value(v)}" for k, v in overrides.items()
                      if v is not None]
            cleared = [k for k, v in overrides.items() if v is None]
            if cleared:
                raise InputError(f"case {name}: clearing {cleared} cannot be written to "
                                 "TOML; give the base without them instead")
        if self.share_reference:
            lines += ["", "[share_reference]"]
            lines += [f"{k} = {toml_value(v)}" for k, v in self.share_reference.items()]
        if self.onset_scan:
            lines += ["", "[onset_scan]"]
            lines += [f"{k} = {toml_value(v)}" for k, v in self.onset_scan.items()]
        return "\n".join(lines) + "\n"

    # -- tasks -------------------------------------------------------------------------
    def scene(self, case: str, seed: int) -> Scene:
        """The task's whole scene: the base, the case's overrides, the seed; where ρ0 is a
        multiple of an onset the scene does not give, the study's shared onset once it has
        been measured (:meth:`measure_onset`)."""
        if case not in self.cases:
            raise InputError(f"case must be one of {', '.join(self.cases)}, got {case!r}")
        scene = Scene.from_mapping({**self.cases[case], "seed": seed}, base=self.base)
        if not scene.resolved:
            onset = self.shared_onset()
            if onset is not None:
                scene = scene.with_onset(onset)
        return scene

    # -- the shared onset --------------------------------------------------------------
    @property
    def onset_folder(self) -> Path | None:
        return None if self.folder is None else self.folder / ONSET_FOLDER

    def needs_onset(self) -> bool:
        """True while ρ0 waits for an onset no task's scene gives and none is measured."""
        return not self.base.resolved and self.shared_onset() is None

    def shared_onset(self) -> float | None:
        """The onset every task's ρ0 follows where the base does not give one: the largest
        of the realizations' (from there on every realization carries load), so that all
        runs' frames lie at the same densities. None until measured."""
        from ..onset import ONSET_CSV
        from ..protocol.onset import combined_onset

        if self.onset_folder is None or not (self.onset_folder / ONSET_CSV).is_file():
            return None
        table = pd.read_csv(self.onset_folder / ONSET_CSV)
        found = table.dropna(subset=["onset_density"])
        if found.empty or len(found) < len(table) or \
                sorted(table["seed"].astype(int)) != sorted(self.seeds):
            raise InputError(f"{self.onset_folder / ONSET_CSV} is not an onset of every seed "
                             "of the study (a seed carries no load by its scan's end, or the "
                             "scans are another seeds'): no common rho0")
        return combined_onset(found)["max"]

    def scan_base(self) -> Scene:
        """The scene whose onset scans (:meth:`Scene.onset_scan`) measure the onset: the
        base with the ``onset_scan`` overrides (its holds, timestep), the same wad."""
        return Scene.from_mapping(self.onset_scan, base=self.base) if self.onset_scan \
            else self.base

    def measure_onset(self, *, quiet: bool = False, **run_options) -> float:
        """Scan every seed's wad (``wadsim onset`` of :meth:`scan_base`, in ``onset/``, on
        the study's ranks), then write every task's scene with the shared onset; returns
        it."""
        from ..onset import measure_onset

        if self.base.resolved:
            raise InputError("the study's base gives rho0: there is no onset to measure")
        measure_onset(self.scan_base(), self.onset_folder, seeds=list(self.seeds),
                      quiet=quiet, **{"ranks": self.ranks, **run_options})
        onset = self.shared_onset()
        self.create(self.folder)               # the tasks' scenes now carry it
        return onset

    def _project(self):
        import signac

        if self.folder is None:
            raise InputError("the study has no folder: create it with Study.create(folder)")
        try:
            return signac.get_project(str(self.folder), search=False)
        except LookupError as exc:
            raise InputError(f"{self.folder} is not a study folder (no signac project): "
                             "create it with `python -m wadsim study init`") from exc

    def create(self, folder: str | os.PathLike) -> "Study":
        """Make ``folder`` this study's: its declaration, a signac project, and a job per
        task holding the task's scene. A folder of the same study is opened as it is; one
        of another study is refused (its runs would be relabelled)."""
        import signac

        folder = Path(folder)
        text = self.to_toml()
        file = folder / STUDY_FILE
        if file.is_file():
            existing = Study.load(folder)
            if existing != self:
                why = self._cannot_extend(existing)
                if why:
                    raise InputError(f"{folder} holds another study ({file} differs{why}): "
                                     "create this one in another folder")
                atomic_write_text(file, text)       # more realizations of the same study
        else:
            # A folder of a study's own layout from before its declaration was kept (the
            # runs of scripts/reproduce_paper.py) is taken: its runs become the tasks, and
            # one built from another scene shows as stale. Anything else is not.
            own = set(self.cases) | set(RESERVED_NAMES)
            foreign = [p.name for p in folder.iterdir() if p.name not in own] \
                if folder.is_dir() else []
            if foreign:
                raise InputError(f"{folder} holds {foreign[0]}, which is not a study's: "
                                 "create the study in a new folder")
            folder.mkdir(parents=True, exist_ok=True)
            atomic_write_text(file, text)
        project = signac.init_project(str(folder))
        study = replace(self, folder=folder)
        for case in self.cases:
            for seed in self.seeds:
                job = project.open_job({"case": case, "seed": seed}).init()
                scene_file = Path(job.fn(TASK_SCENE))
                scene_text = study.scene(case, seed).to_toml()
                if not scene_file.is_file() or scene_file.read_text() != scene_text:
                    atomic_write_text(scene_file, scene_text)
        return study

    def _cannot_extend(self, existing: "Study") -> str:
        """Why this study is not ``existing`` with more realizations ("" where it is: the
        same cases, base, ranks, shared references and onset scans, and every seed of
        ``existing`` among more). Adding seeds keeps every run made; it shifts the task
        numbers of the later cases. A ρ0 that follows an onset measured on the study's
        seeds would move with new seeds, so such a study is not extended."""
        if replace(existing, seeds=self.seeds) != self or \
                not set(existing.seeds) < set(self.seeds):
            return (": other cases, base, ranks, shared references or onset scans, or not "
                    "more seeds")
        if not self.base.resolved:
            return (": its rho0 follows the onset measured on its seeds "
                    f"{list(existing.seeds)}, which more seeds would move")
        return ""

    def tasks(self) -> list[Task]:
        """Every task, case by case, seed by seed."""
        project = self._project()

        def run_folder(case, seed):
            return self.folder / case / f"seed{seed}"

        def source(case, seed):
            shared = self.share_reference.get(case)
            return None if shared is None else run_folder(shared, seed)

        return [Task(case, seed, self.scene(case, seed),
                     Path(project.open_job({"case": case, "seed": seed}).path),
                     run_folder(case, seed), source(case, seed))
                for case in self.cases for seed in self.seeds]

    def task(self, case: str, seed: int) -> Task:
        for task in self.tasks():
            if task.case == case and task.seed == seed:
                return task
        raise InputError(f"the study has no task ({case}, seed {seed}): seeds are "
                         f"{list(self.seeds)}")

    def status(self) -> pd.DataFrame:
        """One row per task: case, seed, state, run folder."""
        return pd.DataFrame([{"case": t.case, "seed": t.seed, "state": t.state(),
                              "run": str(t.run_dir.path)} for t in self.tasks()])

    def run_command(self, task: Task) -> list[str]:
        """The command that runs ``task`` where it is (a cluster job runs this)."""
        command = [sys.executable, "-m", "wadsim", "run", str(task.scene_file), "-o",
                   str(task.run_dir.path), "--quiet"]
        shared = [] if task.reference_from is None else \
            ["--reference-from", str(task.reference_from)]
        return command + ["--ranks", str(self.ranks)] + shared

    def run(self, tasks: list[Task] | None = None, *, quiet: bool = False,
            lmp_command: str | None = None) -> Iterator[Task]:
        """Run ``tasks`` (default: every one not done) here, one after the other; yields
        each as it ends. A stale task is refused: its folder holds another scene's run.
        A task that shares a reference runs after its source has recorded it (declare the
        source's case first), or the run says why not. The shared onset, where ρ0 waits
        for one, is measured first. ``lmp_command`` (e.g. ``mpiexec -n 8 lmp``) replaces
        the study's ranks."""
        from ..analysis import analyze
        from ..pipeline import run_compression

        if self.needs_onset():
            self.measure_onset(quiet=quiet)
            if tasks is not None:               # their scenes now carry the onset
                tasks = [self.task(t.case, t.seed) for t in tasks]
        for task in self.tasks() if tasks is None else tasks:
            state = task.state()
            if state == "done":
                continue
            if state == "stale":
                raise InputError(f"task ({task.case}, seed {task.seed}) was built from "
                                 f"another scene ({task.run_dir.path}): the study's "
                                 "declaration changed; make a new study for the new scene")
            if task.reference_from is not None and state in ("pending", "built"):
                _wait_for_reference(RunDir(task.reference_from), task, quiet)
            run_compression(task.run_dir.path, task.scene,
                            ranks=None if lmp_command else self.ranks,
                            lmp_command=lmp_command, quiet=quiet, warn=False,
                            reference_from=task.reference_from)
            analyze(task.run_dir.path)
            yield task

    def archive(self, dest: str | os.PathLike, tasks: list[Task] | None = None) -> list[Path]:
        """Keep the tables of ``tasks`` (default: every one), which must be done, in
        ``dest/CASE/seedK`` (``wadsim archive``; the study's own layout, so that a shared
        reference's record still points at its source); returns the archive folders."""
        from ..archive import archive_run

        kept = []
        for task in self._all_done(tasks):
            folder = Path(dest) / task.case / f"seed{task.seed}"
            archive_run(task.run_dir.path, folder)
            kept.append(folder)
        return kept

    def report(self, out: str | os.PathLike, tasks: list[Task] | None = None,
               **options) -> pd.DataFrame:
        """``wadsim report`` of ``tasks`` (default: every one), which must be done: each
        case's realizations are grouped by their scene, as the report does."""
        from .report import report

        return report([t.run_dir.path for t in self._all_done(tasks)], out, **options)

    def _all_done(self, tasks: list[Task] | None) -> list[Task]:
        tasks = self.tasks() if tasks is None else tasks
        for task in tasks:
            state = task.state()
            if state != "done":
                raise InputError(f"task ({task.case}, seed {task.seed}) is {state}, not done "
                                 f"({task.run_dir.path}): run it first")
        return tasks
