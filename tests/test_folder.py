"""A run folder that cannot lie: its inputs are fixed once built, one process holds it at a
time, outputs are written as sets, reports count each realization once, and user errors
are one line (issue: a run folder that cannot lie)."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import warnings

import numpy as np
import pandas as pd
import pytest

import wadsim
from wadsim.errors import FolderInUseError, InputError, PhysicsWarning
from wadsim.rundir import KILLED_LOG_FILE, LOCK_FILE, RunDir
from wadsim.scene import Scene

#: The smoke preset made small (300 d of fibre, 12 d box): seconds a run.
TINY = Scene.preset("smoke").with_settings([
    "box_side=12.0", "total_length=300.0", "onset_density=0.1308", "punch_speed=0.02",
    "relax_steps=3000",
    "compaction_relax_steps=3000", "n_frames=3", "n_compaction_frames=1",
    "compaction_ratio=2.0"])


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "wadsim", *map(str, args)],
                          capture_output=True, text=True, **kw)


def _one_line_error(proc, code=2):
    assert proc.returncode == code, proc.stderr
    assert "Traceback" not in proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("wadsim: error")]
    assert len(errors) == 1, proc.stderr
    return errors[0]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A complete tiny run (copied by the tests that change it)."""
    out = tmp_path_factory.mktemp("finished")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicsWarning)
        wadsim.run(out, TINY, quiet=True)
    return out


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


# -- 1. the folder's identity ----------------------------------------------------------------

@pytest.mark.lammps
@pytest.mark.parametrize("name", ["scene.toml", "wad.data", "in.wad"])
def test_an_input_changed_after_the_build_is_refused_by_run_analyze_and_report(
        finished, tmp_path, name):
    out = _copy(finished, tmp_path / "run")
    path = out / name
    if name == "scene.toml":        # what a user told to "reduce the timestep" would do
        path.write_text(path.read_text().replace("timestep_fraction = 0.1",
                                                 "timestep_fraction = 0.05"))
    else:
        path.write_text(path.read_text()[:-200])       # a truncated file
    for command in (["run", "-o", out], ["analyze", out, "--quiet"],
                    ["report", out, "-o", tmp_path / "figs"]):
        line = _one_line_error(_cli(*command))
        assert f"{name} no longer matches the build record" in line
    assert not (tmp_path / "figs").exists()


@pytest.mark.lammps
def test_a_run_kept_as_its_tables_can_be_reported_but_not_changed(finished, tmp_path):
    """docs/ keeps finished runs as scene.toml, build.json and the CSV tables: report
    reads them; analyze, which needs the raw frames and snapshots, refuses in one line;
    an edited scene.toml is refused still."""
    import shutil

    kept = tmp_path / "kept"
    kept.mkdir()
    for name in ("scene.toml", "build.json", "frames.csv", "results.csv", "segments.csv",
                 "thresholds.csv"):
        shutil.copy(finished / name, kept / name)
    # Tables picked by hand are not the analysis' set: refused, with the way to keep one.
    line = _one_line_error(_cli("report", kept, "-o", tmp_path / "figs"))
    assert "without the manifest" in line and "wadsim archive" in line
    for name in ("crossings.csv", "tables.sha256.json"):     # the whole set, and its list
        shutil.copy(finished / name, kept / name)
    proc = _cli("report", kept, "-o", tmp_path / "figs")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "figs" / "fig4_delta_stress.png").is_file()
    assert "not complete" in _one_line_error(_cli("analyze", kept, "--quiet"))
    scene = kept / "scene.toml"
    scene.write_text(scene.read_text().replace("timestep_fraction = 0.1",
                                               "timestep_fraction = 0.05"))
    line = _one_line_error(_cli("report", kept, "-o", tmp_path / "figs2"))
    assert "scene.toml no longer matches the build record" in line


@pytest.mark.lammps
def test_archive_keeps_what_report_reads_and_only_a_finished_run(finished, tmp_path):
    """`wadsim archive` is the kept-as-tables folder above made by a command: the report
    of the archive is the report of the run, byte for byte in its fits and curves."""
    from wadsim import archive
    from wadsim.archive import ARCHIVED_TABLES, PROFILE_CSV

    kept = tmp_path / "kept"
    proc = _cli("archive", finished, "-o", kept)
    assert proc.returncode == 0, proc.stderr
    from wadsim.archive import kept_snapshots
    from wadsim.lammps.dumps import read_atoms_dump, read_pairs_dump
    from wadsim.rundir import RunDir

    run = RunDir(finished)
    frames = run.frames()
    snapshots = kept_snapshots(frames)
    reference = int(frames.loc[frames["stage"] == "reference", "frame"].iloc[0])
    assert snapshots[0] == reference and snapshots[-1] == int(frames["frame"].iloc[-1])
    assert len(snapshots) == 3
    packed = ["crossings.npz", "frames/atoms.xtc",
              *[f"frames/contacts.{k:04d}.npz" for k in snapshots]]
    assert sorted(p.name for p in kept.iterdir()) == \
        sorted([*ARCHIVED_TABLES, PROFILE_CSV, "crossings.npz", "tables.sha256.json",
                "frames"])
    # The archive is one set: its manifest lists every file it keeps.
    from wadsim.fileio import check_manifest

    assert check_manifest(kept / "tables.sha256.json") == \
        sorted([*ARCHIVED_TABLES, PROFILE_CSV, *packed])
    # What is packed is the run's own to float32 (7 digits; 1e-3 d for positions, as
    # XTC keeps them): the crossings, every segment recomputed from them, the contacts
    # and the beads of the kept frames.
    crossings = pd.read_csv(finished / "crossings.csv")
    pd.testing.assert_frame_equal(archive.read_crossings(kept),
                                  crossings[list(archive.ARCHIVED_CROSSING_COLUMNS)],
                                  rtol=1e-6)
    segments = pd.read_csv(finished / "segments.csv")
    recomputed = archive.read_segments(kept)
    assert (recomputed.columns == segments.columns).all()
    assert (recomputed[["frame", "network", "fibre"]].to_numpy()
            == segments[["frame", "network", "fibre"]].to_numpy()).all()
    assert np.allclose(recomputed["length_over_d"], segments["length_over_d"], rtol=0,
                       atol=1e-4)
    positions = archive.read_positions(kept)
    assert sorted(positions) == snapshots
    for k in snapshots:
        pairs, atoms = read_pairs_dump(run.snapshot("contacts", k)), \
            read_atoms_dump(run.snapshot("atoms", k))
        kept_pairs = archive.read_contacts(kept, k)
        assert np.array_equal(kept_pairs.i, pairs.i) and np.array_equal(kept_pairs.j, pairs.j)
        assert np.allclose(kept_pairs.force, pairs.force, rtol=1e-6, atol=0)
        box, xyz = positions[k]
        assert np.allclose(box, atoms.box[:, 1] - atoms.box[:, 0], atol=1e-3)
        assert np.abs(xyz - (atoms.positions - atoms.box[:, 0])).max() <= 0.5e-3 + 1e-5
    # The same bytes again when archived again (fixed zip time stamps), so their
    # digests do not move.
    first = {name: (kept / name).read_bytes() for name in packed}
    assert _cli("archive", finished, "-o", kept).returncode == 0
    assert {name: (kept / name).read_bytes() for name in packed} == first
    wadsim.report([finished], tmp_path / "from_run")
    wadsim.report([kept], tmp_path / "from_archive")
    for name in ("fits.csv", "curves.csv"):
        assert (tmp_path / "from_run" / name).read_text() == \
            (tmp_path / "from_archive" / name).read_text()
    # The profile has a row per frame and slab, and the frames' densities.
    profile = pd.read_csv(kept / PROFILE_CSV)
    frames = pd.read_csv(finished / "frames.csv")
    assert len(profile) == 10 * len(frames)
    assert set(profile["rho_d2"].round(12)) == set(frames["rho_d2"].round(12))
    # Archiving the same build again replaces the tables; another folder's files are kept.
    assert _cli("archive", finished, "-o", kept).returncode == 0
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert "already holds other files" in _one_line_error(_cli("archive", finished,
                                                               "-o", other))
    assert [p.name for p in other.iterdir()] == ["notes.txt"]
    # An archive is not a run: archiving it again is refused (it is not complete), as is
    # a run that has not finished.
    assert "not complete" in _one_line_error(_cli("archive", kept, "-o", tmp_path / "k2"))
    built = tmp_path / "built"
    wadsim.build(TINY, built)
    assert "not complete" in _one_line_error(_cli("archive", built, "-o", tmp_path / "k3"))
    assert not (tmp_path / "k2").exists() and not (tmp_path / "k3").exists()


@pytest.mark.lammps
def test_a_build_over_a_finished_run_is_refused_unless_forced(finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    results = (out / "results.csv").read_bytes()
    other = TINY.with_settings(["punch_speed=0.01"])
    with pytest.raises(InputError, match="holds the frames of a run"):
        wadsim.build(other, out)
    assert (out / "results.csv").read_bytes() == results     # nothing relabelled
    (out / "notes.txt").write_text("mine")
    wadsim.build(other, out, force=True)
    assert RunDir(out).scene() == other
    assert not RunDir(out).has_run() and not (out / "results.csv").exists()
    assert (out / "notes.txt").read_text() == "mine"          # only wadsim's files went


# -- 2. one process at a time ----------------------------------------------------------------

def test_a_second_process_is_told_who_holds_the_folder(tmp_path):
    wadsim.build(TINY, tmp_path)
    holder = subprocess.Popen([sys.executable, "-c",
                               "import sys, time\nfrom wadsim.rundir import RunDir\n"
                               f"with RunDir({str(tmp_path)!r}).lock('wadsim run'):\n"
                               "    print('held', flush=True); time.sleep(60)"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(FolderInUseError, match=f"pid {holder.pid} on"):
            wadsim.run(tmp_path, quiet=True)
        line = _one_line_error(_cli("analyze", tmp_path))
        assert f"`wadsim run` by pid {holder.pid}" in line
    finally:
        holder.kill()
        holder.wait()


def test_a_lock_left_by_a_process_that_is_gone_is_taken_over(tmp_path):
    import socket

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True)
    (tmp_path / LOCK_FILE).write_text(json.dumps({
        "pid": int(dead.stdout), "host": socket.gethostname(), "command": "wadsim run",
        "since": "2026-01-01T00:00:00+00:00"}))
    with RunDir(tmp_path).lock("wadsim analyze"):
        held = json.loads((tmp_path / LOCK_FILE).read_text())
        assert held["pid"] == os.getpid() and held["command"] == "wadsim analyze"
    assert not (tmp_path / LOCK_FILE).exists()


# -- 3. no silent default scene --------------------------------------------------------------

def test_run_without_a_scene_on_an_empty_folder_names_the_preset(tmp_path):
    line = _one_line_error(_cli("run", "-o", tmp_path / "new"))
    assert "--preset" in line and "scene file" in line
    assert not (tmp_path / "new" / "build.json").exists()


# -- 4. outputs as sets ----------------------------------------------------------------------

@pytest.mark.lammps
def test_an_analysis_that_fails_while_writing_leaves_the_previous_set(finished, tmp_path,
                                                                      monkeypatch):
    import wadsim.fileio as fileio

    out = _copy(finished, tmp_path / "run")
    names = ["results.csv", "segments.csv", "crossings.csv", "thresholds.csv"]
    before = {n: (out / n).read_bytes() for n in names}
    real, calls = fileio._write_temporary, []

    def full_disk(path, write, binary):
        calls.append(path)
        if len(calls) == 3:
            raise OSError(28, "No space left on device", str(path))
        return real(path, write, binary)

    monkeypatch.setattr(fileio, "_write_temporary", full_disk)
    with pytest.raises(OSError, match="No space left"):
        wadsim.analyze(out, threshold=0.3)
    assert {n: (out / n).read_bytes() for n in names} == before
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.lammps
def test_a_report_refused_on_its_options_leaves_the_previous_report(finished, tmp_path):
    figs = tmp_path / "figs"
    wadsim.report([finished], figs)
    before = {p.name: p.read_bytes() for p in figs.iterdir()}
    experiment = tmp_path / "exp.csv"
    pd.DataFrame({"rho_over_rho0": [1.0, 2.0, 3.0], "S": [0.0, 1.0, 4.0]}).to_csv(
        experiment, index=False)
    with pytest.raises(InputError, match="0 < lo < hi"):
        wadsim.report([finished], figs, experiment=experiment,
                      experiment_ranges=[(2.0, 1.0)])
    assert {p.name: p.read_bytes() for p in figs.iterdir()} == before


# -- 5. each realization once ----------------------------------------------------------------

@pytest.mark.lammps
def test_a_report_refuses_a_folder_twice_and_a_seed_twice(finished, tmp_path):
    with pytest.raises(InputError, match="is given twice"):
        wadsim.report([finished, finished / "." ], tmp_path / "a")
    twin = _copy(finished, tmp_path / "twin")
    with pytest.raises(InputError, match="the same realization twice"):
        wadsim.report([finished, twin], tmp_path / "b")


def test_cases_that_differ_in_any_key_get_labels_that_say_so():
    from wadsim.study.report import _case_labels

    a = TINY.to_flat()
    b = TINY.with_settings(["damping=0.7"]).to_flat()
    labels = _case_labels([a, b])
    assert labels[0] != labels[1] and "damping = 0.7" in labels[1]
    rho0 = TINY.generation.reference_density
    assert _case_labels([a]) == [f"unrelaxed, rho0·d² = {rho0:.3g}"]


# -- 6. completion is what is on disk --------------------------------------------------------

@pytest.mark.lammps
def test_a_run_with_every_frame_but_no_final_restart_is_complete(finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    (out / "final.restart").unlink()
    log = (out / "log.lammps").read_bytes()
    assert RunDir(out).is_complete()
    wadsim.run(out, quiet=True, analyse=False)                 # nothing to run again
    assert (out / "log.lammps").read_bytes() == log


@pytest.mark.lammps
def test_every_killed_run_keeps_its_own_log(finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    run_dir = RunDir(out)
    for n in (1, 2):
        (out / "log.lammps").write_text(f"log of kill {n}\n")
        run_dir.roll_back(run_dir.resume_point())
        assert (out / KILLED_LOG_FILE.format(n)).read_text() == f"log of kill {n}\n"


# -- 7. contradictory keys -------------------------------------------------------------------

@pytest.mark.parametrize("mapping, names", [
    ({"rho0_d2": 0.1, "reference_density": 0.2}, ("rho0_d2", "reference_density")),
    ({"compaction_ratio": 3.0, "rho_max_d2": 0.3}, ("compaction_ratio", "rho_max_d2")),
    ({"seed": 1, "generation": {"seed": 2}}, ("seed", "[generation] seed")),
])
def test_contradictory_keys_are_refused_with_both_names(mapping, names):
    with pytest.raises(InputError) as err:
        Scene.from_mapping(mapping)
    assert all(n in str(err.value) for n in names)


# -- 8. files and the system -----------------------------------------------------------------

def test_unreadable_inputs_and_outputs_are_one_line(tmp_path):
    binary = tmp_path / "scene.toml"
    binary.write_bytes(b"\xff\xfe\x00bead_spacing = 1\n")
    assert "not UTF-8" in _one_line_error(_cli("build", binary, "-o", tmp_path / "a"))
    a_file = tmp_path / "file"
    a_file.write_text("")
    line = _one_line_error(_cli("build", "--preset", "smoke", "-o", a_file))
    assert str(a_file) in line
    readonly = tmp_path / "ro"
    readonly.mkdir()
    readonly.chmod(0o555)
    try:
        if os.access(readonly, os.W_OK):
            pytest.skip("running as a user who may write anywhere")
        _one_line_error(_cli("build", "--preset", "smoke", "-o", readonly / "x"))
    finally:
        readonly.chmod(0o755)


def test_files_get_the_users_umask(tmp_path):
    old = os.umask(0o022)
    try:
        wadsim.build(TINY, tmp_path)
    finally:
        os.umask(old)
    for name in ("build.json", "scene.toml", "wad.data", "in.wad", "wad.npz"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644, name


def test_a_timestep_near_the_stability_limit_is_warned_about(tmp_path):
    # 0.4·b is the largest timestep the benchmarks ran stably (wadsim.model.calibration.WARNED_TIMESTEP_SHARE)
    with pytest.warns(PhysicsWarning, match="of the stable limit"):
        wadsim.build(TINY.with_settings(["timestep_fraction=0.45"]), tmp_path / "fast")
    with warnings.catch_warnings():
        warnings.simplefilter("error", PhysicsWarning)
        wadsim.build(TINY, tmp_path / "default")                # 0.1·b: no warning
        wadsim.build(TINY.with_settings(["timestep_fraction=0.4"]), tmp_path / "measured")


def test_a_run_refused_at_its_build_leaves_no_folder(tmp_path):
    # The wad cannot reach ρ0 (a reference density below the generated one is refused by
    # the scene; here the generator cannot place the fibre): nothing is left behind.
    from wadsim.errors import PlacementError

    scene = Scene.preset("smoke").with_settings(["persistence_length=5.0",
                                                 "total_length=3000.0", "box_side=25.0",
                                                 "reference_density=0.5",
                                                 "generation_density=0.49",
                                                 "compaction_ratio=1.2"])
    with pytest.raises(PlacementError):
        wadsim.run(tmp_path / "new", scene, quiet=True)
    assert not (tmp_path / "new").exists()
