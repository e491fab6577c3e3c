"""Shared fixtures: small LJ decks built with wadsim's own deck blocks.

These decks exercise the runner contract (thermo file, guards, stop file) without any
fibre model, so they run in well under a second each.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from wadsim.lammps import deck as deckmod

VENV_BIN = Path(sys.executable).parent


def lj_crystal_deck(n_steps: int = 200, *, thermo_every: int = 10, extra: list[str] = (),
                    guard_every: int = 10) -> deckmod.Deck:
    """A 108-atom LJ fcc crystal at low temperature: deterministic and stable."""
    deck = deckmod.Deck("test: LJ crystal")
    deck.add("system", [
        "units lj", "atom_style atomic", "atom_modify map array",
        "lattice fcc 0.8442", "region box block 0 3 0 3 0 3", "create_box 1 box",
        "create_atoms 1 box", "mass 1 1.0",
        "pair_style lj/cut 2.5", "pair_coeff 1 1 1.0 1.0",
        "velocity all create 0.1 4928459 loop geom", "fix nve all nve", *extra,
    ])
    deck.add("output", deckmod.thermo_lines(thermo_every, {"pe": "pe"}))
    deck.add("guards", deckmod.guard_lines(guard_every))
    deck.run(n_steps)
    deck.add("end", deckmod.end_lines())
    return deck


@pytest.fixture
def lj_deck():
    return lj_crystal_deck


def _venv_tool(name: str) -> Path:
    path = VENV_BIN / name
    if not path.is_file():
        pytest.fail(f"{name} not found next to {sys.executable}; is lammps[mpi] installed?")
    return path


@pytest.fixture
def mpiexec() -> Path:
    return _venv_tool("mpiexec")


@pytest.fixture
def lmp_exe() -> Path:
    return _venv_tool("lmp")


def _run_once(tmp_path_factory, name: str, settings: list[str]) -> Path:
    """The smoke preset with ``settings``, run once per test session: with pytest-xdist
    (``-n 2``) the workers share one folder of the session's, the first to ask running it
    under a lock while the others wait, so that the minute it costs is paid once."""
    from filelock import FileLock

    from wadsim import run
    from wadsim.scene import Scene

    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent                  # the session's, above each worker's own
    out, done = root / name, root / f"{name}.done"
    with FileLock(str(root / f"{name}.lock")):
        if not done.is_file():
            run(out, Scene.preset("smoke").with_settings(settings), quiet=True)
            done.touch()
    return out


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory) -> Path:
    """The smoke preset, run once per session (about a minute): build, LAMMPS, analysis."""
    return _run_once(tmp_path_factory, "smoke", [])


@pytest.fixture(scope="session")
def smoke_relaxed_run(tmp_path_factory) -> Path:
    """The smoke preset with a relaxed reference, run once per session (build, LAMMPS,
    analysis)."""
    return _run_once(tmp_path_factory, "relaxed", ['reference="relaxed"'])


@pytest.fixture(autouse=True)
def _no_external_lmp(monkeypatch):
    """Tests choose their backend explicitly; a user's WADSIM_LMP must not leak in."""
    monkeypatch.delenv("WADSIM_LMP", raising=False)
    yield


def stop_after_checkpoint(out: Path, k: int, timeout: float = 300.0) -> None:
    """Run the built folder ``out`` with ``wadsim run`` in a subprocess and ask it to stop
    (the stop file) as soon as frame ``k``'s checkpoint exists; it must end resumable."""
    import subprocess
    import time

    from wadsim.lammps.deck import STOP_FILE
    from wadsim.protocol.compression import CHECKPOINT
    from wadsim.rundir import RunDir

    proc = subprocess.Popen([sys.executable, "-m", "wadsim", "run", "-o", str(out),
                             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    checkpoint = out / CHECKPOINT.format(k)
    deadline = time.monotonic() + timeout
    while not checkpoint.is_file() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    (out / STOP_FILE).touch()
    _, stderr = proc.communicate(timeout=timeout)
    assert not RunDir(out).is_complete(), "the run ended before it could be stopped"
    # A stop asked for through the file is reported as one, with how to resume, and exits
    # with the interrupted code (it once read as a run that lost its frames).
    from wadsim.cli import EXIT_INTERRUPTED
    message = stderr.decode()
    assert proc.returncode == EXIT_INTERRUPTED, message
    assert "stopped on request" in message and "resumes it" in message, message
    assert RunDir(out).resume_point() >= k


#: What a test without the ``lammps`` marker finds in place of LAMMPS.
_ABSENT = "LAMMPS is absent here: the test that started it lacks the lammps marker"


@pytest.fixture(scope="session")
def _absent_lammps(tmp_path_factory) -> Path:
    """A folder with a ``lammps`` package that cannot be imported and ``lmp`` and
    ``mpiexec`` programs that fail: LAMMPS as a machine without its styles has it."""
    root = tmp_path_factory.mktemp("absent_lammps")
    (root / "lammps").mkdir()
    (root / "lammps" / "__init__.py").write_text(f"raise ImportError({_ABSENT!r})\n")
    (root / "bin").mkdir()
    for name in ("lmp", "mpiexec"):
        program = root / "bin" / name
        program.write_text(f"#!/bin/sh\necho {_ABSENT!r} >&2\nexit 1\n")
        program.chmod(0o755)
    return root


@pytest.fixture(autouse=True)
def _lammps_only_with_its_marker(request, monkeypatch, _absent_lammps):
    """A test that runs LAMMPS must say so with the ``lammps`` marker, so that
    ``-m "not lammps"`` runs on a machine without LAMMPS' styles. Every other test runs as
    on such a machine: a deck run in this process fails, naming the test; child processes
    (the command line, the version probe) find a ``lammps`` module that cannot be imported
    and an ``lmp`` that fails."""
    if request.node.get_closest_marker("lammps") is not None:
        yield
        return
    from wadsim import record
    from wadsim.lammps import doctor, env, runner

    def refuse(self, *args, **kwargs):
        pytest.fail(f"{request.node.nodeid} runs a LAMMPS deck without the lammps marker")

    def absent():
        raise env.DependencyError(_ABSENT)

    monkeypatch.setattr(runner.LammpsRunner, "run", refuse)
    for module in (env, doctor, runner):
        monkeypatch.setattr(module, "import_lammps", absent)
    paths = [str(_absent_lammps), os.environ.get("PYTHONPATH", "")]
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in paths if p))
    monkeypatch.setenv("PATH", os.pathsep.join([str(_absent_lammps / "bin"),
                                                os.environ.get("PATH", "")]))
    # The version probe is cached per process: neither kind of test may see the other's.
    record._lammps_build.cache_clear()
    yield
    record._lammps_build.cache_clear()
