"""A study on signac-flow: each task one cluster job, ``mpiexec -n RANKS lmp`` inside.

signac-flow's FlowProject reads the study's signac data space (:mod:`wadsim.study.study`);
its one operation, ``compress``, runs a task with ``python -m wadsim run`` and is
complete when the task is ``done`` (the run folder's own completeness, no marker). Its
submission templates (Slurm, PBS, LSF and named clusters) turn the operation's
directives (``np``: the study's ranks; ``walltime``: from the task's build estimate) into
the scheduler's header. On a cluster, ``python -m wadsim study submit STUDY`` submits every
task not done; ``--pretend`` prints the scripts instead, and ``--scheduler`` picks a
template where flow does not detect the cluster (as on a machine without the scheduler,
where the scripts can still be checked).
"""

from __future__ import annotations

import contextlib
import io
import os
import shlex
import sys
from pathlib import Path

from flow import FlowProject
from flow.environment import (DefaultLSFEnvironment, DefaultPBSEnvironment,
                              DefaultSlurmEnvironment)
from flow.scheduling.lsf import LSFScheduler
from flow.scheduling.pbs import PBSScheduler
from flow.scheduling.slurm import SlurmScheduler

from ..errors import InputError
from ..rundir import RunDir
from .study import Study, Task

#: Wall time asked per task beyond ``build``'s estimate: the estimate was 0.38–0.91 of the
#: measured time here (docs/benchmarks.md), and a job killed at its limit resumes anyway.
WALLTIME_SAFETY = 3.0
#: The wall time [h] asked for a task whose scene is not built yet (no estimate).
DEFAULT_WALLTIME_H = 24.0


class StudyProject(FlowProject):
    """The FlowProject of a study folder."""


def _task(job) -> Task:
    study = Study.load(job.project.path)
    return study.task(job.statepoint["case"], int(job.statepoint["seed"]))


def _ranks(job) -> int:
    return Study.load(job.project.path).ranks


def _walltime_h(job) -> float:
    """``build``'s estimate of the task on one core, times the safety factor, over the
    ranks (a model: the measured 2-rank speed-up here was 1.3–1.7, docs/benchmarks.md)."""
    run_dir = _task(job).run_dir
    if not run_dir.is_built():
        return DEFAULT_WALLTIME_H
    record = run_dir.record()
    return max(0.25, WALLTIME_SAFETY * record.estimated_wall_s / 3600 / _ranks(job))


def _reference_ready(job) -> bool:
    """A task waits for the study's shared onset where ρ0 follows one
    (``wadsim study onset``), and one that shares a reference until its source has
    recorded it."""
    study = Study.load(job.project.path)
    if study.needs_onset():
        return False
    task = study.task(job.statepoint["case"], int(job.statepoint["seed"]))
    if task.reference_from is None or task.state() in ("stopped", "done"):
        return True
    source = RunDir(task.reference_from)
    return source.is_built() and source.has_reference()


@StudyProject.pre(_reference_ready)
@StudyProject.post(lambda job: _task(job).state() == "done")
@StudyProject.operation(cmd=True, directives={"np": _ranks, "walltime": _walltime_h})
def compress(job):
    """Build (if needed), run and analyse the task's compression."""
    study = Study.load(job.project.path)
    return shlex.join(study.run_command(_task(job)))


def _quiet(scheduler):
    """``scheduler`` as it runs where there is no queue to ask (``--pretend`` on a
    machine without it): no jobs queued, scripts printed, nothing submitted."""

    class Pretend(scheduler):
        @classmethod
        def is_present(cls):
            return True

        def jobs(self):
            return iter(())

    return Pretend


_SCHEDULERS = {"slurm": (DefaultSlurmEnvironment, SlurmScheduler),
               "pbs": (DefaultPBSEnvironment, PBSScheduler),
               "lsf": (DefaultLSFEnvironment, LSFScheduler)}


def _environment(scheduler: str | None, pretend: bool):
    if scheduler is None:
        return None                          # flow detects the cluster it runs on
    if scheduler not in _SCHEDULERS:
        raise InputError(f"scheduler must be one of {', '.join(_SCHEDULERS)}, got "
                         f"{scheduler!r}")
    environment, scheduler_type = _SCHEDULERS[scheduler]
    if not pretend:
        return environment
    return type(f"Pretend{environment.__name__}", (environment,),
                {"scheduler_type": _quiet(scheduler_type)})


#: How a cluster job calls this module back (the submitted script's ``run -o compress``).
ENTRYPOINT = {"executable": sys.executable, "path": "-m wadsim.study.flow"}


def flow_project(folder: str | os.PathLike, environment=None) -> StudyProject:
    """The FlowProject of the study in ``folder`` (flow detects the environment where
    ``environment`` is None)."""
    folder = Path(folder)
    Study.load(folder)._project()           # a study folder, or a clear error
    return StudyProject.get_project(str(folder), search=False, environment=environment,
                                    entrypoint=ENTRYPOINT)


def submit(folder: str | os.PathLike, *, scheduler: str | None = None,
           pretend: bool = False, **options) -> str:
    """Submit every task of the study in ``folder`` that is not done, one cluster job
    each (signac-flow's ``submit``; ``options`` go to it, e.g. ``bundle_size``,
    ``hold``). With ``pretend``, nothing is submitted and the scripts are returned.
    Refused while ρ0 waits for the study's onset: no task could start, and flow would
    submit nothing without saying why."""
    if Study.load(folder).needs_onset():
        raise InputError(f"{folder}: rho0 follows an onset not measured yet, so no task can "
                         f"start: run `python -m wadsim study onset {folder}` first (on a "
                         "cluster, in a job of its own), then submit")
    project = flow_project(folder, _environment(scheduler, pretend))
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        project.submit(pretend=pretend, **options)
    return printed.getvalue()


if __name__ == "__main__":          # what a submitted job runs, in the study's folder
    flow_project(os.getcwd()).main()
