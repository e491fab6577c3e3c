"""The package's import graph runs one way, stage after stage, without cycles.

Read with ``ast`` from the source (every import, module level or inside a function), so a
stage that reaches back into a later one, even lazily, fails here.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import wadsim

ROOT = Path(wadsim.__file__).parent

#: The stages in order; a module may import from its own stage and from earlier ones.
#: Stages that share a rank (verify and protocol, scene and record) are independent:
#: neither imports the other. A study archives its runs, so archive comes before it.
STAGES = {
    "base": 0, "model": 1, "fibres": 2, "lammps": 3, "verify": 4, "protocol": 4,
    "scene": 5, "record": 5, "rundir": 6, "builder": 7, "pipeline": 8, "analysis": 9, "onset": 9,
    "archive": 10, "study": 11,
    "api": 12, "cli": 13,
}
BASE = {"wadsim", "wadsim.errors", "wadsim.validation", "wadsim.fileio", "wadsim.presets",
        "wadsim.layout"}


def _module_name(path: Path) -> str:
    parts = ["wadsim", *path.relative_to(ROOT).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _stage(module: str) -> str:
    if module in BASE:
        return "base"
    if module == "wadsim.__main__":
        return "cli"
    return module.split(".")[1]


def _imports(module: str) -> set[str]:
    """Every wadsim module ``module`` imports (``from pkg import submodule`` counts as the
    submodule)."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.split(".")[0] == "wadsim")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "wadsim":
                continue
            subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in MODULES]
            found.update(subs or [target])
    return {m for m in found if m in MODULES and m != module}


GRAPH = {m: _imports(m) for m in MODULES}


def backward_imports(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """(importer, imported) pairs where a module reaches a later or parallel stage."""
    return [(m, t) for m in sorted(graph) for t in sorted(graph[m])
            if not (STAGES[_stage(t)] < STAGES[_stage(m)] or _stage(t) == _stage(m))]


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}        # 1: on the current path, 2: done

    def visit(m: str, path: list[str]) -> list[str] | None:
        state[m] = 1
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                return path[path.index(t):] + [t]
            if t not in state:
                found = visit(t, path + [t])
                if found:
                    return found
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m, [m])
            if found:
                return found
    return None


def test_every_module_belongs_to_a_stage():
    unknown = sorted(m for m in MODULES if _stage(m) not in STAGES)
    assert not unknown, f"modules outside the stages: {unknown}"


def test_no_import_reaches_a_later_stage():
    assert backward_imports(GRAPH) == []


def test_the_import_graph_has_no_cycle():
    assert find_cycle(GRAPH) is None


def test_the_checks_see_a_backward_import_and_a_cycle():
    # The rules on made-up graphs: fibres importing the analysis, a three-module cycle.
    assert backward_imports({"wadsim.fibres.wad": {"wadsim.analysis.contacts"},
                             "wadsim.verify.scenes": {"wadsim.protocol.compression"}}) == \
        [("wadsim.fibres.wad", "wadsim.analysis.contacts"),
         ("wadsim.verify.scenes", "wadsim.protocol.compression")]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    # And the reader resolves relative imports of submodules, inside functions too.
    assert "wadsim.lammps.deck" in GRAPH["wadsim.protocol.compression"]
    assert "wadsim.lammps.env" in GRAPH["wadsim.record"]


def test_the_flat_api_is_the_stages_own_objects():
    from wadsim.analysis import analyze, open_run
    from wadsim.builder import build_scene as build      # builder.build, or the onset stage first
    from wadsim.scene import Scene
    from wadsim.study.report import report

    assert (wadsim.Scene, wadsim.build, wadsim.analyze, wadsim.open_run, wadsim.report) == \
        (Scene, build, analyze, open_run, report)
    assert callable(wadsim.run) and wadsim.run.__module__ == "wadsim.api"
    with pytest.raises(AttributeError):
        wadsim.no_such_name  # noqa: B018


def test_no_module_changes_the_working_directory():
    # LAMMPS runs in a child process started in the run folder; a chdir in the library
    # would move every thread of a user's process (a notebook's, say) with it.
    offenders = [m for m, path in MODULES.items() if "chdir(" in path.read_text()]
    assert offenders == []


def test_every_package_folder_is_installed():
    # pyproject.toml lists the packages by hand (the deck templates are mapped into one);
    # a stage folder missing there would import from a checkout and not from a wheel.
    import tomllib

    listed = tomllib.loads((ROOT.parent.parent / "pyproject.toml").read_text())
    packages = set(listed["tool"]["setuptools"]["packages"])
    folders = {_module_name(p) for p in ROOT.rglob("__init__.py")}
    assert folders <= packages


def test_a_test_without_the_lammps_marker_runs_as_without_lammps(tmp_path):
    """``-m "not lammps"`` must pass where LAMMPS' styles are absent: conftest gives every
    unmarked test such a machine, so a test that needs LAMMPS and lacks the marker fails
    in every run, not only on that machine."""
    import subprocess
    import sys

    from wadsim.errors import DependencyError
    from wadsim.lammps.env import import_lammps

    with pytest.raises(DependencyError, match="lacks the lammps marker"):
        import_lammps()
    child = subprocess.run([sys.executable, "-c", "import lammps"], capture_output=True,
                           text=True)
    assert child.returncode != 0 and "lacks the lammps marker" in child.stderr
    lmp = subprocess.run(["lmp", "-h"], capture_output=True, text=True)
    assert lmp.returncode != 0
