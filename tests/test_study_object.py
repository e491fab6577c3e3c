"""A study as one object (wadsim.study.study) on signac, and its cluster path on
signac-flow (wadsim.study.flow): tasks, their states read from the run folders, the
submission scripts, and a two-task study run end to end through a kill."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from wadsim.builder import build
from wadsim.errors import InputError
from wadsim.scene import Scene
from wadsim.study.study import Study

#: The smoke wad made small enough for a task in about ten seconds (as test_study's).
TINY = """
seeds = [1, 2]
ranks = {ranks}

[base]
extends = "smoke"
box_side = 12.0
total_length = 300.0
punch_speed = 0.02
relax_steps = 3000
compaction_relax_steps = 3000
n_frames = 4
n_compaction_frames = 1
compaction_ratio = 2.0
reference_density = 0.1
protocol_check = false

[cases.unrelaxed]
"""


def _declaration(tmp_path, ranks: int = 1, extra: str = "") -> Path:
    path = tmp_path / "declared.toml"
    path.write_text(TINY.format(ranks=ranks) + extra)
    return path


def _wadsim(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "wadsim", *map(str, args)],
                          capture_output=True, text=True, timeout=900, cwd=cwd)


def test_a_study_is_its_cases_and_seeds_with_typed_overrides(tmp_path):
    study = Study.load(_declaration(tmp_path, extra='[cases.relaxed]\nreference = "relaxed"\n'))
    assert list(study.cases) == ["unrelaxed", "relaxed"] and study.seeds == (1, 2)
    relaxed = study.scene("relaxed", 2)
    assert relaxed.protocol.reference == "relaxed" and relaxed.generation.seed == 2
    assert relaxed.generation.box_side == 12.0                  # the base's, kept
    assert study.scene("unrelaxed", 1).protocol.reference == "unrelaxed"
    made = study.create(tmp_path / "study")
    assert [(t.case, t.seed) for t in made.tasks()] == \
        [("unrelaxed", 1), ("unrelaxed", 2), ("relaxed", 1), ("relaxed", 2)]
    # Each task's folder is a signac job of state point {case, seed}, holding its scene.
    for task in made.tasks():
        assert Scene.load(task.scene_file) == task.scene
        assert task.folder.name == made._project().open_job(task.statepoint).id
    # The declaration written is the study: a preset that moves on does not move it.
    assert Study.load(tmp_path / "study") == study
    assert study.create(tmp_path / "study").tasks()[0].folder == made.tasks()[0].folder


@pytest.mark.parametrize("text, message", [
    ('[cases.a]\nseed = 3\n[cases."b c"]\n', "case names must be"),
    ("[cases.a]\nbox_sid = 3.0\n", "box_sid"),
    ("[cases.a]\nbox_side = -1.0\n", "box_side must be"),
    ("seeds = [1, 1]\n[cases.a]\n", "seeds must be distinct"),
    ("seeds = [1]\nranks = 0\n[cases.a]\n", "ranks must be an integer"),
    ("seed = [1]\n[cases.a]\n", "seed"),
    ("seeds = [1]\n", "cases must name at least one case"),
])
def test_a_study_that_cannot_run_is_refused_by_name(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        Study.load(path)


def test_a_study_folder_is_never_another_studys(tmp_path):
    study = Study.load(_declaration(tmp_path))
    made = study.create(tmp_path / "study")
    other = Study.load(_declaration(tmp_path, ranks=2))
    with pytest.raises(InputError, match="holds another study"):
        other.create(tmp_path / "study")
    # More realizations of the same study extend it: its tasks so far keep their folders.
    first = {(t.case, t.seed): t.folder for t in made.tasks()}
    more = Study(study.base, study.cases, (1, 2, 3))
    extended = more.create(tmp_path / "study")
    assert Study.load(tmp_path / "study").seeds == (1, 2, 3)
    assert {(t.case, t.seed): t.folder for t in extended.tasks()
            if t.seed in (1, 2)} == first
    # Fewer or other seeds are another study; so are more where rho0 follows an onset
    # measured on the seeds (more seeds would move it).
    with pytest.raises(InputError, match="holds another study .*not more seeds"):
        Study(more.base, more.cases, (2, 3)).create(tmp_path / "study")
    pending = more.base.with_settings(["reference_over_onset=1.5", "generation_density=0.05"])
    Study(pending, more.cases, (1,)).create(tmp_path / "pending")
    with pytest.raises(InputError, match="onset measured on its seeds"):
        Study(pending, more.cases, (1, 2)).create(tmp_path / "pending")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("a user's file")
    with pytest.raises(InputError, match="holds notes.txt, which is not a study"):
        study.create(tmp_path / "mine")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "a user's file"
    with pytest.raises(InputError, match="not a study folder|cannot read the study"):
        Study.load(tmp_path / "mine")


#: The cheap scan of the L_p = 25 d study's onset (docs/bench/onset/scans/
#: lp25_box125_affine_b1): Cundall holds of at most 6,000 tau at dt 0.2.
CUNDALL_SCAN = """
[onset_scan]
relaxation = "cundall"
relax_time = 6000.0
timestep_fraction = 0.2
stall_wave_periods = 0.0
"""


def test_the_onset_is_measured_by_the_declared_scan_on_the_bases_wad(tmp_path, monkeypatch):
    """``[onset_scan]`` overrides the base's holds for the scans alone: the scans get
    the base's wad (every generation key) with those holds, the tasks keep the base's
    holds and take the onset measured."""
    import wadsim.onset

    text = TINY.format(ranks=1).replace("reference_density = 0.1",
                                        "reference_over_onset = 1.5\n"
                                        "generation_density = 0.05") + CUNDALL_SCAN
    path = tmp_path / "declared.toml"
    path.write_text(text)
    study = Study.load(path)
    scan = study.scan_base()
    assert scan.generation == study.base.generation
    assert (scan.protocol.relaxation, scan.protocol.relax_time,
            scan.model.timestep_fraction) == ("cundall", 6000.0, 0.2)
    assert study.scene("unrelaxed", 1).protocol == study.base.protocol

    scanned = []

    def fake_measure_onset(scene, out, seeds, **options):
        scanned.append(scene)
        Path(out).mkdir(parents=True)
        pd.DataFrame({"seed": seeds, "onset_density": [0.06, 0.07],
                      "onset_lower": [0.05, 0.06]}).to_csv(Path(out) / "onset.csv",
                                                           index=False)

    monkeypatch.setattr(wadsim.onset, "measure_onset", fake_measure_onset)
    made = study.create(tmp_path / "study")
    # Before the onset no task can start: a submission says so rather than send nothing.
    proc = _wadsim("study", "submit", tmp_path / "study", "--pretend", "--scheduler", "slurm")
    assert proc.returncode != 0 and "study onset" in proc.stderr and not proc.stdout
    assert made.measure_onset(quiet=True) == 0.07            # the largest, as without it
    assert scanned == [scan]
    task = made.tasks()[0]
    assert task.scene.generation.reference_density == pytest.approx(1.5 * 0.07)
    assert task.scene.protocol.relaxation == study.base.protocol.relaxation
    # The declaration written keeps the scan: the same study when loaded again.
    assert Study.load(tmp_path / "study") == study
    with pytest.raises(InputError, match="onset_scan may set model and protocol keys only"):
        Study(study.base, study.cases, study.seeds, onset_scan={"box_side": 13.0})
    with pytest.raises(InputError, match="onset_scan is for a base whose rho0 follows"):
        Study(Scene.preset("smoke"), study.cases, study.seeds,
              onset_scan={"relax_time": 6000.0})


def test_task_states_are_read_from_the_run_folders(tmp_path):
    study = Study.load(_declaration(tmp_path)).create(tmp_path / "study")
    first, second = study.tasks()
    assert [t.state() for t in study.tasks()] == ["pending", "pending"]
    build(first.scene, first.run_dir.path)
    assert first.state() == "built"
    with first.run_dir.lock("a test"):              # a live process holds it
        assert Study.load(tmp_path / "study").tasks()[0].state() == "running"
    first.run_dir.frames_file.write_text("# frame\n")  # started, not complete
    assert first.state() == "stopped"
    # A folder built from another scene than the study's is stale: not done, not resumed.
    build(second.scene.with_settings(["seed=7"]), second.run_dir.path)
    assert second.state() == "stale"
    with pytest.raises(InputError, match="built from another scene"):
        list(study.run([second]))
    table = study.status()
    assert table[["case", "seed", "state"]].values.tolist() == \
        [["unrelaxed", 1, "stopped"], ["unrelaxed", 2, "stale"]]


def test_the_cluster_script_runs_each_task_under_the_studys_ranks(tmp_path):
    """signac-flow's Slurm template, as ``submit --pretend`` prints it (no scheduler on
    this machine): one job per task not done, as many tasks (MPI ranks) as the study
    asks, the task's own command, and a wall time from the task's build estimate."""
    study = Study.load(_declaration(tmp_path, ranks=4)).create(tmp_path / "study")
    first, second = study.tasks()
    record = build(first.scene, first.run_dir.path)
    proc = _wadsim("study", "submit", tmp_path / "study", "--pretend", "--scheduler", "slurm")
    assert proc.returncode == 0, proc.stderr
    scripts = proc.stdout.split("#!/bin/bash")[1:]
    assert len(scripts) == 2
    by_job = {re.search(r"-j ([0-9a-f]{32})", s).group(1): s for s in scripts}
    assert set(by_job) == {first.folder.name, second.folder.name}
    for task in (first, second):
        script = by_job[task.folder.name]
        assert "#SBATCH --ntasks=4" in script
        assert "-m wadsim.study.flow run -o compress" in script
        assert f"{task.scene_file} -o {task.run_dir.path} --quiet --ranks 4" in script
        assert f"cd {tmp_path / 'study'}" in script
    # Built: three times build's estimate over the ranks, at least 15 min; not built: 24 h.
    hours = max(0.25, 3.0 * record.estimated_wall_s / 3600 / 4)
    minutes = round(hours * 60)
    assert f"#SBATCH -t {minutes // 60:02d}:{minutes % 60:02d}:00" in by_job[first.folder.name]
    assert "#SBATCH -t 24:00:00" in by_job[second.folder.name]
    lsf = _wadsim("study", "submit", tmp_path / "study", "--pretend", "--scheduler", "lsf")
    assert lsf.returncode == 0 and lsf.stdout.count("#BSUB -n 4") == 2


@pytest.mark.lammps
@pytest.mark.slow
def test_a_two_task_study_runs_end_to_end_through_a_kill(tmp_path):
    """init, a run stopped in its first task, the second task run as a cluster job runs
    it (signac-flow's own entry point), the study run again (the first resumes), report."""
    from wadsim.lammps.deck import STOP_FILE
    from wadsim.protocol.compression import CHECKPOINT

    folder = tmp_path / "study"
    assert _wadsim("study", "init", folder, "--file", _declaration(tmp_path)).returncode == 0
    study = Study.load(folder)
    first, second = study.tasks()
    proc = subprocess.Popen([sys.executable, "-m", "wadsim", "study", "run", str(folder),
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    checkpoint = first.run_dir.path / CHECKPOINT.format(1)
    deadline = time.monotonic() + 300
    while not checkpoint.is_file() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    (first.run_dir.path / STOP_FILE).touch()
    proc.communicate(timeout=300)
    assert proc.returncode != 0                     # interrupted, not passed off as done
    assert [t.state() for t in study.tasks()] == ["stopped", "pending"]
    job = subprocess.run([sys.executable, "-m", "wadsim.study.flow", "run", "-o", "compress",
                          "-j", second.folder.name], cwd=folder, capture_output=True,
                         text=True, timeout=900)
    assert job.returncode == 0, job.stderr
    assert [t.state() for t in study.tasks()] == ["stopped", "done"]
    again = _wadsim("study", "run", folder, "--quiet")
    assert again.returncode == 0, again.stderr
    status = _wadsim("study", "status", folder)
    assert status.returncode == 0 and "2 done" in status.stdout
    report = _wadsim("study", "report", folder, "-o", tmp_path / "report",
                     "--include-unsettled")
    assert report.returncode == 0, report.stderr
    used = pd.read_csv(tmp_path / "report" / "runs.csv")
    assert sorted(used["run"]) == sorted(str(t.run_dir.path) for t in study.tasks())


def test_a_shared_reference_waits_for_its_source_and_is_passed_to_the_run(tmp_path):
    shared = '[cases.relaxed]\nreference = "relaxed"\n[share_reference]\nrelaxed = "unrelaxed"\n'
    study = Study.load(_declaration(tmp_path, extra=shared))
    assert study.share_reference == {"relaxed": "unrelaxed"}
    made = study.create(tmp_path / "study")
    assert Study.load(tmp_path / "study") == study
    tasks = {(t.case, t.seed): t for t in made.tasks()}
    taker, source = tasks[("relaxed", 2)], tasks[("unrelaxed", 2)]
    assert taker.reference_from == source.run_dir.path
    assert made.run_command(taker)[-2:] == ["--reference-from", str(source.run_dir.path)]
    assert tasks[("unrelaxed", 1)].reference_from is None
    # signac-flow submits only what may run: the source has not recorded ρ0 yet.
    proc = _wadsim("study", "submit", tmp_path / "study", "--pretend", "--scheduler", "slurm")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("#!/bin/bash") == 2 and "--reference-from" not in proc.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.format(ranks=1) + '[share_reference]\nunrelaxed = "nope"\n')
    with pytest.raises(InputError, match="share_reference maps a case"):
        Study.load(bad)
