"""What ``-q`` and ``-v`` change in the command line's output, and Ctrl-C outside a run."""

from __future__ import annotations

import errno
import os
import subprocess
import sys

import pytest

from wadsim import cli
from wadsim.lammps.doctor import REPORTED_PACKAGES
from wadsim.rundir import RunDir

# A fake ``lmp -h`` that lacks the granular pair style: info then has one MISSING line
# and needs no LAMMPS at all.
_LISTING = "\n".join([
    "Large-scale Atomic/Molecular Massively Parallel Simulator - 1 Jan 2020",
    "MPI v3.1: fake", "* Atom styles:", "", "atomic bpm/sphere", "",
    "* Pair styles:", "", "lj/cut", "", "* Bond styles:", "", "bpm/rotational", "",
    "* Angle styles:", "", "cosine/shift", "",
    "* Fix styles", "", "wall/gran wall/gran/region damping/cundall halt print", "",
    "* Compute styles:", "", "pair/local", ""])


@pytest.fixture
def fake_lmp(tmp_path, monkeypatch):
    fake = tmp_path / "fake_lmp"
    fake.write_text(f"#!/bin/sh\ncat <<'EOF'\n{_LISTING}\nEOF\n")
    fake.chmod(0o755)
    monkeypatch.setenv("WADSIM_LMP", str(fake))
    return fake


def test_quiet_info_is_the_verdict_and_the_missing_styles(fake_lmp, capsys):
    assert cli.main(["info", "-q"]) == cli.EXIT_MISSING
    lines = capsys.readouterr().out.splitlines()
    assert lines == ["LAMMPS  1 Jan 2020", "  pair granular                MISSING"]


def test_verbose_info_adds_every_package_version(fake_lmp, capsys):
    cli.main(["info"])
    plain = capsys.readouterr().out
    cli.main(["info", "-v"])
    verbose = capsys.readouterr().out
    assert verbose.startswith(plain.rstrip("\n"))
    added = verbose[len(plain):].split()
    assert all(name in added for name in REPORTED_PACKAGES)


def _build(tmp_path, name, *flags, capsys):
    out = tmp_path / name
    # The smoke preset states its onset, so build runs no scan: only the wad and the deck.
    assert cli.main(["build", "--preset", "smoke", "-o", str(out), *flags]) == cli.EXIT_OK
    return capsys.readouterr()


def test_build_says_less_with_q_and_the_schedule_with_v(tmp_path, capsys):
    quiet = _build(tmp_path, "q", "-q", capsys=capsys)
    plain = _build(tmp_path, "plain", capsys=capsys)
    verbose = _build(tmp_path, "v", "-v", capsys=capsys)
    # Quiet: where the deck went and how to run it, one line, nothing on stderr.
    assert quiet.out.count("\n") == 1 and "in.wad" in quiet.out and quiet.err == ""
    assert "fibres" in plain.out and "hold_steps_cap" not in plain.out
    # Verbose: the schedule, one row per frame of the build record, after the summary.
    schedule = verbose.out.split("hold_steps_cap", 1)[1].splitlines()[1:-1]
    assert len(schedule) == len(RunDir(tmp_path / "v").record().frames)
    assert [row.split()[1] for row in schedule][:1] == ["compaction"]


def test_ctrl_c_outside_a_run_is_one_line_and_exit_130(tmp_path):
    # An interrupt while the wad is being generated (before any LAMMPS run): SIGINT
    # raised in the process itself, as a terminal's Ctrl-C would.
    # A process started in the background (nohup, a CI runner) inherits SIGINT ignored,
    # and Python then installs no KeyboardInterrupt handler: give it the terminal's.
    code = ("import os, signal, sys\n"
            "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "from wadsim import cli, builder\n"
            "import time\n"
            "def interrupted(*a, **k):\n"
            "    os.kill(os.getpid(), signal.SIGINT)\n"
            "    time.sleep(60)  # the handler runs here, not after the call returns\n"
            "builder.build_scene = interrupted\n"
            f"sys.exit(cli.main(['build', '--preset', 'smoke', '-o', {str(tmp_path / 'o')!r}]))")
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env=env)
    assert out.returncode == cli.EXIT_INTERRUPTED
    assert out.stderr.count("\n") == 1 and "interrupted" in out.stderr
    assert "Traceback" not in out.stderr


def test_a_clone_folder_named_wadsim_is_named_not_a_traceback(tmp_path):
    # The clone's parent folder as the working directory: its folder ``wadsim`` (no
    # __init__.py at a clone's root) may come first on sys.path. An editable install then
    # loads the submodules without the package; a regular install is not shadowed at all.
    clone = tmp_path / "wadsim"
    clone.mkdir()
    (clone / "README.md").write_text("a clone\n")
    out = subprocess.run([sys.executable, "-m", "wadsim", "--version"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert "Traceback" not in out.stderr
    if out.returncode == 0:
        assert out.stdout.startswith("wadsim ")
    else:
        assert out.returncode == cli.EXIT_BAD_INPUT
        assert out.stderr.count("\n") == 1 and str(clone) in out.stderr


# The runner proper, with a stand-in executable: marked as the runner's tests are.
@pytest.mark.lammps
def test_a_full_disk_is_an_os_error_naming_the_file_not_a_blow_up(tmp_path):
    # A stand-in for LAMMPS that fails as LAMMPS does when a dump cannot be written: the
    # run must end as an OS error (exit status 2, the file named), not as a blow-up (3).
    from wadsim.lammps.runner import run_deck

    fake = tmp_path / "fake_lmp"
    fake.write_text("#!/bin/sh\necho 'ERROR: Cannot open dump file frames/atoms.0003.dump: "
                    "No space left on device (src/src/dump.cpp:479)'\nexit 1\n")
    fake.chmod(0o755)
    work = tmp_path / "run"
    work.mkdir()
    (work / "in.test").write_text("units lj\n")
    with pytest.raises(OSError) as caught:
        run_deck(work / "in.test", work, backend="subprocess", lmp_command=str(fake),
                 quiet=True, require_thermo=False)
    assert caught.value.errno == errno.ENOSPC
    assert caught.value.filename == str(work / "frames/atoms.0003.dump")
    # The command line's handler of OS errors: one line, the file, status 2.
    assert cli.EXIT_BAD_INPUT == 2


def test_a_guard_halt_with_the_walls_holding_the_wad_is_called_a_jam(tmp_path):
    # The last thermo rows of a smoke run at wall_friction = 10 (runs/smoke_wf10 here): the
    # top punch pressing, the bottom one feeling nothing, the walls holding it all.
    from wadsim.lammps.runner import _friction_jam

    header = ("# step time ke fmax h_over_d rho_d2 S_top_over_Ef S_bottom_over_Ef "
              "force_residual zcm_over_d S_walls_over_Ef\n")
    jammed = tmp_path / "jammed.dat"
    jammed.write_text(header + "32500 1625 7.7e-4 6.8e-4 35.2 0.0568 1.5e-3 0 2.2e-3 18.5 "
                      "1.49e-3\n")
    message = _friction_jam(jammed)
    assert message and "jammed against the walls" in message and "wall_friction" in message
    assert "0% of the top" in message and "99%" in message
    # A wad whose bottom punch carries the load is no jam, whatever stopped it.
    loaded = tmp_path / "loaded.dat"
    loaded.write_text(header + "32500 1625 7.7e-4 6.8e-4 35.2 0.0568 1.5e-3 1.2e-3 2.2e-3 "
                      "18.5 0.3e-3\n")
    assert _friction_jam(loaded) is None
    # Without wall friction the column is not there: nothing to say.
    plain = tmp_path / "plain.dat"
    plain.write_text(header.rsplit(" ", 1)[0] + "\n"
                     "32500 1625 7.7e-4 6.8e-4 35.2 0.0568 1.5e-3 0 2.2e-3 18.5\n")
    assert _friction_jam(plain) is None
