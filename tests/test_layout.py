"""The run folder's one declared layout (wadsim.layout): names spelled nowhere else, and
``clear``/``build --force`` remove exactly what it names, never a user's file."""

from __future__ import annotations

import ast
import json
import os
import re
from pathlib import Path

import pytest

import wadsim
from wadsim import layout
from wadsim.builder import build
from wadsim.errors import FolderInUseError, InputError
from wadsim.rundir import RunDir
from wadsim.scene import Scene

PACKAGE = Path(wadsim.__file__).parent


def _docstrings(tree) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                ids.add(id(body[0].value))
    return ids


def _spelled(name: str) -> re.Pattern:
    """A layout name as it would be spelled in code: not part of a longer name."""
    literal = re.escape(name.split("/")[-1]).replace(r"\{k\}", r"(\d{4}|\{k[^}]*\})") \
        .replace(r"\{n\}", r"(\d+|\{[^}]*\})")
    return re.compile(rf"(?<![\w.-]){literal}(?![\w-])")


def test_no_module_spells_a_run_folder_name_but_the_layout():
    """Every string in the package's code (docstrings aside: they explain) that contains a
    file name of the layout is a spelling outside it, and fails here."""
    names = [e.name for e in layout.ENTRIES if e.role != "folder"]
    patterns = {name: _spelled(name) for name in names}
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "layout.py":
            continue
        tree = ast.parse(path.read_text())
        skip = _docstrings(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                    and id(node) not in skip:
                for name, pattern in patterns.items():
                    if pattern.search(node.value):
                        found.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: {name}")
    assert not found, "file names spelled outside wadsim/layout.py:\n" + "\n".join(found)


def test_patterns_match_their_own_names_and_nothing_else():
    assert layout.CHECKPOINT(7) == "checkpoint.0007.restart"
    assert layout.CHECKPOINT.matches("checkpoint.0007.restart")
    for other in ("checkpoint.mine.restart", "checkpoint.7.restart", "checkpoint.tmp.restart"):
        assert not layout.CHECKPOINT.matches(other)
    assert layout.entry_of("checkpoint.tmp.restart") is layout.CHECKPOINT_TMP
    assert layout.entry_of("frames/atoms.0012.dump") is layout.ATOMS_DUMP
    assert layout.entry_of("frames/check_contacts.0003.dump") is layout.CHECK_CONTACTS_DUMP
    assert layout.entry_of("frames/my_overlay.dump") is None
    assert layout.KILLED_LOG.matches("log.killed.3.lammps")
    assert not layout.KILLED_LOG.matches("log.killed.0.lammps")
    # Every name is declared once.
    names = [e.name for e in layout.ENTRIES]
    assert len(names) == len(set(names))


@pytest.fixture
def built(tmp_path):
    out = tmp_path / "run"
    build(Scene.preset("smoke").with_settings(["seed=2"]), out)
    return out


def _users_files(out: Path) -> list[Path]:
    (out / "frames").mkdir(exist_ok=True)
    mine = [out / "frames" / "my_overlay.dump", out / "checkpoint.mine.restart",
            out / "notes.txt", out / "results.old.csv"]
    for path in mine:
        path.write_text("the user's\n")
    return mine


def test_force_removes_what_the_layout_names_and_leaves_the_users_files(built):
    mine = _users_files(built)
    # A run's traces that the layout names: a checkpoint, a frame dump, a table, a log.
    for name in (layout.CHECKPOINT(0), layout.ATOMS_DUMP(0), layout.RESULTS.name,
                 layout.KILLED_LOG(1), layout.FRAMES_RAW.name):
        (built / name).write_text("wadsim's\n")
    with pytest.raises(InputError, match="holds the frames of a run"):
        build(Scene.preset("smoke").with_settings(["seed=3"]), built)
    build(Scene.preset("smoke").with_settings(["seed=3"]), built, force=True)
    assert all(p.read_text() == "the user's\n" for p in mine)
    assert not (built / layout.CHECKPOINT(0)).exists()
    assert not (built / layout.ATOMS_DUMP(0)).exists()
    assert not (built / layout.RESULTS.name).exists()
    assert RunDir(built).scene().generation.seed == 3
    assert sorted(p.name for p in layout.foreign(built)) == sorted(p.name for p in mine)


def test_force_honours_a_live_lock(built):
    # A live process (pytest's parent) holds the folder.
    (built / layout.LOCK.name).write_text(json.dumps(
        {"pid": os.getppid(), "host": os.uname().nodename, "command": "wadsim run"}))
    (built / layout.FRAMES_RAW.name).write_text("0 1 2\n")
    with pytest.raises(FolderInUseError, match="in use"):
        build(Scene.preset("smoke").with_settings(["seed=3"]), built, force=True)
    assert (built / layout.FRAMES_RAW.name).read_text() == "0 1 2\n"
    assert RunDir(built).scene().generation.seed == 2


def test_a_lock_of_the_wrong_shape_is_told_not_traced(built):
    (built / layout.LOCK.name).write_text("[1, 2, 3]")
    with pytest.raises(FolderInUseError, match="did not write"):
        build(Scene.preset("smoke"), built, force=True)


def test_force_refuses_a_folder_wadsim_never_built(tmp_path):
    out = tmp_path / "theirs"
    out.mkdir()
    for name in (layout.FRAMES_RAW.name, layout.LOG.name, layout.RESULTS.name):
        (out / name).write_text("the user's\n")
    with pytest.raises(InputError, match="not built by wadsim"):
        build(Scene.preset("smoke"), out, force=True)
    assert all((out / n).read_text() == "the user's\n"
               for n in (layout.FRAMES_RAW.name, layout.LOG.name, layout.RESULTS.name))


def test_a_build_over_an_archive_is_refused_so_old_results_get_no_new_label(built):
    """An archive holds a run's tables and no frames; a build over it would keep its
    results.csv under the new scene."""
    (built / layout.RESULTS.name).write_text("frame,rho_d2\n0,0.1\n")
    with pytest.raises(InputError, match="tables of a run"):
        build(Scene.preset("smoke").with_settings(["seed=5"]), built)
    build(Scene.preset("smoke").with_settings(["seed=5"]), built, force=True)
    assert not (built / layout.RESULTS.name).exists()


def test_a_hand_edited_build_record_is_told_when_read(built):
    """build.json carries the SHA-256 of its own content: a changed box side or onset
    would otherwise be analysed into new densities without a word."""
    from wadsim.errors import FileFormatError

    path = built / layout.BUILD.name
    record = json.loads(path.read_text())
    assert RunDir(built).record().side == record["side"]
    record["side"] = record["side"] * 1.01
    path.write_text(json.dumps(record, indent=1))
    with pytest.raises(FileFormatError, match="changed after the build"):
        RunDir(built).record()
    path.write_text("[1, 2]")
    with pytest.raises(FileFormatError, match="not a build record"):
        RunDir(built).record()


def test_api_misuse_is_one_line(tmp_path):
    import wadsim

    with pytest.raises(InputError, match=r"Scene.preset\('smoke'\)"):
        wadsim.run(tmp_path / "a", "smoke")
    with pytest.raises(InputError, match="got a dict"):
        wadsim.build({"seed": 1}, tmp_path / "b")
    with pytest.raises(InputError, match="list of run folders"):
        wadsim.report(str(tmp_path / "a"), tmp_path / "figs")
    with pytest.raises(InputError, match="need an experiment file"):
        wadsim.report([tmp_path / "a"], tmp_path / "figs", experiment_ranges=[(1.0, 2.0)])
    with pytest.raises(InputError, match="rho_max_d2 must be a number"):
        Scene.preset("smoke").with_settings(["reference_density=0.2", "rho_max_d2=abc"])
    assert not any(tmp_path.iterdir())          # nothing written by any of them


def test_analyze_on_a_mistyped_path_leaves_no_folder(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "wadsim", "analyze",
                           str(tmp_path / "typo" / "path")], capture_output=True, text=True)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "typo").exists()


def test_a_table_set_killed_between_two_renames_is_refused(built, monkeypatch):
    """The analysis writes its tables as one set: old manifest removed first, files
    renamed, new manifest last. A kill between two renames leaves a new results.csv
    beside an old segments.csv and no manifest: readers refuse it (this folder's record
    says its wadsim writes manifests), and a changed file in a whole set too."""
    import pandas as pd

    from wadsim.errors import FileFormatError

    run_dir = RunDir(built)
    old = {layout.RESULTS.name: pd.DataFrame({"frame": [0], "v": [1.0]}),
           layout.SEGMENTS.name: pd.DataFrame({"frame": [0], "v": [1.0]})}
    run_dir.write_tables(old)
    run_dir.check_tables()                                    # a whole set reads
    real_replace, calls = os.replace, []

    def killed(src, dst):
        if calls:
            raise KeyboardInterrupt("killed between two renames")
        calls.append(dst)
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        run_dir.write_tables({name: t.assign(v=2.0) for name, t in old.items()})
    monkeypatch.setattr(os, "replace", real_replace)
    assert not (built / layout.TABLES_MANIFEST.name).exists()
    with pytest.raises(FileFormatError, match="without the manifest"):
        run_dir.check_tables()
    # Written whole again, then one file changed by hand: named.
    run_dir.write_tables(old)
    (built / layout.SEGMENTS.name).write_text("frame,v\n0,3.0\n")
    with pytest.raises(FileFormatError, match="segments.csv is not the file its set"):
        run_dir.check_tables()


def test_damaged_inputs_of_a_reader_are_one_line(tmp_path, monkeypatch):
    """A truncated or binary snapshot, and a WADSIM_LMP with an unbalanced quote: one
    line naming the file or the variable, no traceback."""
    from wadsim.errors import FileFormatError
    from wadsim.lammps.dumps import read_atoms_dump
    from wadsim.lammps.runner import default_lmp_command

    header = ("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n4\nITEM: BOX BOUNDS ff ff ff\n"
              "0 1\n0 1\n0 1\nITEM: ATOMS id mol type x y z radius\n")
    truncated = tmp_path / "atoms.0000.dump"
    truncated.write_text(header + "1 1 1 0.1 0.1 0.1 0.5\n2 1 1 0.2 0.2")
    with pytest.raises(FileFormatError, match="atoms.0000.dump is truncated"):
        read_atoms_dump(truncated)
    binary = tmp_path / "atoms.0001.dump"
    binary.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(FileFormatError, match="atoms.0001.dump is not a text dump"):
        read_atoms_dump(binary)
    monkeypatch.setenv("WADSIM_LMP", "mpiexec -n 2 'lmp")
    with pytest.raises(InputError, match="WADSIM_LMP .* check its quotes"):
        default_lmp_command()


def test_a_build_does_not_die_of_recording_the_lammps_version(tmp_path, monkeypatch):
    """Starting LAMMPS (and MPI) to record its build happens in a child; where the child
    fails, as MPI does under some limits, the build goes on with the module's version."""
    import subprocess

    from wadsim import record as provenance

    real_run = subprocess.run

    def failing(args, *a, **k):
        if args[:2] == [provenance.sys.executable, "-c"] and "lammps" in args[2]:
            return subprocess.CompletedProcess(args, 134, "", "UCX ERROR: no space\n")
        return real_run(args, *a, **k)

    from types import SimpleNamespace

    from wadsim.lammps import env

    provenance._lammps_build.cache_clear()
    monkeypatch.setattr(provenance.subprocess, "run", failing)
    # The module, imported without starting LAMMPS, is all the fallback reads.
    monkeypatch.setattr(env, "import_lammps", lambda: SimpleNamespace(__version__=20250722))
    try:
        record = build(Scene.preset("smoke"), tmp_path / "run")
    finally:
        provenance._lammps_build.cache_clear()
    assert record.provenance.lammps_version == "20250722"
    assert "not probed" in record.provenance.lammps_build
    assert "UCX ERROR" in record.provenance.lammps_build
