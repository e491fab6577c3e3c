"""The runner never hides a failure, on either backend."""

from __future__ import annotations

import _thread
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pandas as pd
import pytest

from wadsim.lammps import deck as deckmod
from wadsim.errors import InputError, LammpsRunError, RunInterrupted
from wadsim.lammps.runner import make_runner, run_deck
from wadsim.lammps.thermo import last_step

pytestmark = pytest.mark.lammps

BACKENDS = ["python", "subprocess"]


@pytest.mark.parametrize("backend", BACKENDS)
def test_good_deck_returns_full_thermo(tmp_path, lj_deck, backend):
    result = run_deck(lj_deck(200), tmp_path, backend=backend, quiet=True)
    assert result.thermo["step"].tolist() == list(range(0, 201, 10))
    assert list(result.thermo.columns) == ["step", "time", "ke", "fmax", "pe"]
    # 108 atoms at T = 0.1: with norm no, ke is extensive, (3/2)(N-1) kT (velocity create
    # removes the centre-of-mass motion, hence N-1 degrees of freedom of 3 each).
    assert result.thermo["ke"].iloc[0] == pytest.approx(1.5 * 107 * 0.1, rel=1e-12)
    assert result.log_path.is_file()


def test_backends_give_identical_thermo(tmp_path, lj_deck):
    a = run_deck(lj_deck(200), tmp_path / "py", backend="python", quiet=True).thermo
    b = run_deck(lj_deck(200), tmp_path / "sub", backend="subprocess", quiet=True).thermo
    # Same LAMMPS build, same deck, one rank: the arithmetic is the same, bit for bit.
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_subprocess_under_mpiexec(tmp_path, lj_deck, mpiexec, lmp_exe):
    serial = run_deck(lj_deck(200), tmp_path / "one", backend="subprocess", quiet=True).thermo
    result = run_deck(lj_deck(200), tmp_path / "two", lmp_command=[str(mpiexec), "-n", "2",
                                                                     str(lmp_exe)], quiet=True)
    assert "2 MPI processor grid" in result.log_path.read_text() or \
        "1 by 1 by 2 MPI processor grid" in result.log_path.read_text()
    # Two ranks only reorder the force sums (rounding ~1e-16 per operation); over 200 steps
    # of a cold crystal (far from chaotic) that stays far below 1e-9 relative.
    np.testing.assert_allclose(result.thermo["ke"], serial["ke"], rtol=1e-9)
    np.testing.assert_allclose(result.thermo["pe"], serial["pe"], rtol=1e-9)


def test_wadsim_lmp_environment_selects_subprocess(tmp_path, lj_deck, monkeypatch, lmp_exe):
    monkeypatch.setenv("WADSIM_LMP", str(lmp_exe))
    result = run_deck(lj_deck(20), tmp_path, quiet=True)
    assert result.backend == "subprocess"


@pytest.mark.parametrize("backend", BACKENDS)
def test_lammps_error_line_is_carried(tmp_path, lj_deck, backend):
    deck = lj_deck(20, extra=["fix bad all no_such_fix_style"])
    with pytest.raises(LammpsRunError, match="Unrecognized fix style 'no_such_fix_style'") as err:
        run_deck(deck, tmp_path, backend=backend, quiet=True)
    assert err.value.error_line.startswith("ERROR")
    assert err.value.log_path == tmp_path / "log.lammps"


@pytest.mark.parametrize("backend", BACKENDS)
def test_lost_atoms_are_detected(tmp_path, lj_deck, backend):
    # Non-periodic box, every atom thrown out of it at speed 50: lost within 20 steps.
    deck = lj_deck(100, extra=["change_box all boundary f f f",
                                "velocity all set 50 0 0"])
    with pytest.raises(LammpsRunError, match="atoms were lost.*Lost atoms"):
        run_deck(deck, tmp_path, backend=backend, quiet=True)


def test_missing_bond_atoms_are_detected(tmp_path, mpiexec, lmp_exe):
    # On one rank a bond partner is always local, so this needs two: the second atom of a
    # bond flies (without any bond force) into the other rank's half of the box, beyond
    # the ghost cutoff, and the next bond build cannot find it.
    deck = deckmod.Deck("test: bond outruns the ghost cutoff")
    deck.add("system", [
        "units lj", "atom_style bond", "processors 1 1 2", "atom_modify map array",
        "region box block 0 20 0 20 0 20", "create_box 1 box bond/types 1 extra/bond/per/atom 1",
        "create_atoms 1 single 10 10 5", "create_atoms 1 single 10 10 6", "mass 1 1.0",
        "pair_style zero 1.0", "pair_coeff * *", "bond_style zero", "bond_coeff 1 1.0",
        "create_bonds single/bond 1 1 2", "comm_modify cutoff 1.5",
        "velocity all set 0 0 0", "group two id 2", "velocity two set 0 0 30",
        "fix nve all nve",
    ])
    deck.add("output", deckmod.thermo_lines(1))
    deck.add("guards", deckmod.guard_lines(1))
    deck.run(100).add("end", deckmod.end_lines())
    with pytest.raises(LammpsRunError, match="bond atoms missing.*Bond atoms 1 2 missing"):
        run_deck(deck, tmp_path, lmp_command=[str(mpiexec), "-n", "2", str(lmp_exe)],
                 quiet=True)


@pytest.mark.parametrize("backend", BACKENDS)
def test_nan_is_detected_by_the_guard(tmp_path, lj_deck, backend):
    # Two atoms at the same point: LJ force inf·0 = NaN, which spreads to ke within a step.
    deck = lj_deck(50, guard_every=1, extra=["create_atoms 1 single 0 0 0"])
    with pytest.raises(LammpsRunError, match="NaN/inf at step 1") as err:
        run_deck(deck, tmp_path, backend=backend, quiet=True)
    assert "wadsim_nonfinite" in err.value.error_line


def test_nonfinite_thermo_without_guard_is_detected(tmp_path, lj_deck):
    # Same blow-up in a deck that lacks the guard: the thermo file check still refuses it.
    deck = deckmod.Deck("test: no guard")
    base = lj_deck(5)
    deck.add("system", [*base.blocks[0].lines, "create_atoms 1 single 0 0 0"])
    deck.add("output", deckmod.thermo_lines(1))
    deck.run(3)
    with pytest.raises(LammpsRunError, match="thermo column '(ke|fmax|time)' is nan"):
        run_deck(deck, tmp_path, backend="python", quiet=True)


def test_deck_without_thermo_is_an_error(tmp_path):
    deck = deckmod.Deck("t").add("x", ["units lj", "print hello"])
    with pytest.raises(LammpsRunError, match="no thermo file"):
        run_deck(deck, tmp_path, backend="python", quiet=True)
    assert run_deck(deck, tmp_path, backend="python", quiet=True,
                    require_thermo=False).thermo.empty


@pytest.mark.parametrize("backend", BACKENDS)
def test_any_lammps_input_runs_and_returns_its_thermo(tmp_path, backend):
    # A plain LAMMPS input, no wadsim blocks: its thermo comes from the log. An ideal gas
    # (no forces) of N = 108 atoms created at T = 0.1 keeps T and its kinetic energy,
    # (3N − 3)/2·T, which LJ units print per atom: (3/2)(N − 1)/N·T (to the log's digits).
    deck = tmp_path / "in.gas"
    deck.write_text("units lj\natom_style atomic\nlattice fcc 0.8442\n"
                    "region box block 0 3 0 3 0 3\ncreate_box 1 box\ncreate_atoms 1 box\n"
                    "mass 1 1.0\npair_style zero 2.5\npair_coeff * *\n"
                    "velocity all create 0.1 4928459 loop geom\nfix 1 all nve\n"
                    "thermo_style custom step ke temp\nthermo 10\nrun 50\n")
    result = run_deck(deck, tmp_path, backend=backend, quiet=True)
    assert result.thermo["step"].tolist() == [0, 10, 20, 30, 40, 50]
    np.testing.assert_allclose(result.thermo["Temp"], 0.1, rtol=1e-9)
    np.testing.assert_allclose(result.thermo["KinEng"], 1.5 * 107 / 108 * 0.1, rtol=1e-5)


def test_bad_backend_arguments(tmp_path):
    with pytest.raises(InputError, match="backend must be"):
        make_runner("gpu")
    with pytest.raises(InputError, match="only to backend='subprocess'"):
        make_runner("python", lmp_command="lmp")
    with pytest.raises(InputError, match="does not exist"):
        run_deck(tmp_path / "missing.in", tmp_path, backend="python", quiet=True)


@pytest.fixture
def ctrl_c_raises():
    """Ctrl-C raises KeyboardInterrupt in this process, as in a terminal: a process
    started in the background (a pytest-xdist worker among them) inherits SIGINT
    ignored, and the simulated Ctrl-C would be lost while the 50-million-step run went
    on for hours."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def _interrupt_when_running(thermo_path, min_step=1000):
    """Simulate Ctrl-C (KeyboardInterrupt in the main thread) once the run is under way."""
    def watch():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            step = last_step(thermo_path)
            if step is not None and step >= min_step:
                _thread.interrupt_main()
                return
            time.sleep(0.05)
    threading.Thread(target=watch, daemon=True).start()


@pytest.mark.parametrize("backend", BACKENDS)
def test_ctrl_c_stops_cleanly_with_a_restart(tmp_path, lj_deck, backend, ctrl_c_raises):
    _interrupt_when_running(tmp_path / "run" / deckmod.THERMO_FILE)
    with pytest.raises(RunInterrupted, match="restart written to") as err:
        run_deck(lj_deck(50_000_000, thermo_every=100), tmp_path / "run", backend=backend,
                 quiet=True)
    restart = err.value.restart_path
    assert restart is not None and restart.is_file()
    # The restart is a usable LAMMPS state: reading it back gives a step past the trigger.
    check = deckmod.Deck("read restart").add("x", [
        f"read_restart {restart}", "pair_style lj/cut 2.5", "pair_coeff 1 1 1.0 1.0",
        "fix nve all nve"])
    check.add("output", deckmod.thermo_lines(1)).run(0)
    thermo = run_deck(check, tmp_path / "check", backend="python", quiet=True).thermo
    assert 1000 <= thermo["step"].iloc[0] < 50_000_000


def test_sigterm_stops_a_subprocess_run(tmp_path):
    # A separate Python process runs the subprocess backend; SIGTERM must leave a restart.
    script = (
        "import sys; sys.path.insert(0, %r)\n"
        "from conftest import lj_crystal_deck\n"
        "from wadsim.lammps.runner import run_deck\n"
        "from wadsim.errors import RunInterrupted\n"
        "try:\n"
        "    run_deck(lj_crystal_deck(50_000_000, thermo_every=100), %r,\n"
        "             backend='subprocess', quiet=True)\n"
        "except RunInterrupted as exc:\n"
        "    print('INTERRUPTED', exc.restart_path); sys.exit(130)\n"
    ) % (os.path.dirname(__file__), str(tmp_path / "run"))
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    thermo = tmp_path / "run" / deckmod.THERMO_FILE
    deadline = time.monotonic() + 60
    while (last_step(thermo) or 0) < 1000 and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.terminate()
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, out
    assert "INTERRUPTED" in out and (tmp_path / "run" / deckmod.INTERRUPT_RESTART).is_file()


def test_the_progress_bar_ends_at_its_end(tmp_path):
    """A run whose holds settle early takes fewer steps than estimated: the bar ends at
    100 % when the run ends, not where the estimate left it; a run that fails keeps the
    fraction it reached."""
    from wadsim.lammps.runner import _Progress

    thermo = tmp_path / "thermo.dat"
    thermo.write_text("# step\n0 0.0\n")
    with _Progress(thermo, total_steps=1000, quiet=False) as bar:
        time.sleep(0.8)               # the bar reads the run's first step (0) first
        thermo.write_text("# step\n0 0.0\n370 1.0\n")
    assert bar.fraction == 1.0 and bar._bar.n == 370
    thermo.write_text("# step\n0 0.0\n")
    with pytest.raises(RuntimeError):
        with _Progress(thermo, total_steps=1000, quiet=False) as bar:
            time.sleep(0.8)
            thermo.write_text("# step\n0 0.0\n370 1.0\n")
            raise RuntimeError("LAMMPS failed")
    assert bar.fraction == pytest.approx(0.37)
