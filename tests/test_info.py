"""``wadsim info`` and the LAMMPS import that users never have to think about."""

from __future__ import annotations

import datetime
import importlib.metadata
import os
import subprocess
import sys

import pytest

from wadsim.lammps import doctor

pytestmark = pytest.mark.lammps


def _clean_env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("LD_LIBRARY_PATH", "LD_PRELOAD",
                                                            "WADSIM_LMP")}
    env.update(extra)
    return env


def _installed_release() -> datetime.date:
    """The release date of the installed LAMMPS wheel, read from its version (YYYY.M.D...)."""
    year, month, day = (int(v) for v in importlib.metadata.version("lammps").split(".")[:3])
    return datetime.date(year, month, day)


def test_import_lammps_needs_no_loader_path():
    # A fresh interpreter with no LD_LIBRARY_PATH: a bare `import lammps` would fail to
    # find libmpi.so.12 on the first instance; wadsim's loader must not.
    code = ("from wadsim.lammps.env import import_lammps\n"
            "l = import_lammps().lammps(cmdargs=['-screen', 'none', '-log', 'none'])\n"
            "print(l.version()); l.close()")
    out = subprocess.run([sys.executable, "-c", code], env=_clean_env(), capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    # LAMMPS reports its release as YYYYMMDD: the wheel's own.
    assert int(out.stdout.strip()) == int(_installed_release().strftime("%Y%m%d"))


@pytest.mark.parametrize("external", [False, True])
def test_info_reports_every_required_style_ok(external):
    args = [sys.executable, "-m", "wadsim", "info"] + (["--external"] if external else [])
    out = subprocess.run(args, env=_clean_env(), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    for category, style in doctor.REQUIRED_STYLES:
        line = next(l for l in out.stdout.splitlines() if l.split()[:2] == [category, style])
        assert line.split()[-1] == "ok"
    # The module prints YYYYMMDD, `lmp -h` "D Mon YYYY": both the installed wheel's release.
    release = _installed_release()
    assert release.strftime("%Y%m%d") in out.stdout or \
        f"{release.day} {release.strftime('%b %Y')}" in out.stdout


def test_info_follows_wadsim_lmp(mpiexec, lmp_exe):
    env = _clean_env(WADSIM_LMP=f"{mpiexec} -n 2 {lmp_exe}")
    out = subprocess.run([sys.executable, "-m", "wadsim", "info"], env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert f"executable {mpiexec} -n 2 {lmp_exe}" in out.stdout
    assert "MPICH" in out.stdout


def test_info_fails_when_a_style_is_missing(tmp_path):
    # A fake "LAMMPS" whose -h lists no granular pair style: info must say MISSING, exit 1.
    fake = tmp_path / "fake_lmp"
    listing = "\n".join([
        "Large-scale Atomic/Molecular Massively Parallel Simulator - 1 Jan 2020",
        "MPI v3.1: fake", "* Atom styles:", "", "atomic bpm/sphere", "",
        "* Pair styles:", "", "lj/cut", "", "* Bond styles:", "", "bpm/rotational", "",
        "* Angle styles:", "", "cosine/shift", "",
        "* Fix styles", "", "wall/gran wall/gran/region damping/cundall halt print", "",
        "* Compute styles:", "", "pair/local", ""])
    fake.write_text(f"#!/bin/sh\ncat <<'EOF'\n{listing}\nEOF\n")
    fake.chmod(0o755)
    out = subprocess.run([sys.executable, "-m", "wadsim", "info"],
                         env=_clean_env(WADSIM_LMP=str(fake)), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 1
    assert "pair granular" in out.stdout and "MISSING" in out.stdout
    assert out.stdout.count("MISSING") == 1
    assert "missing" in out.stderr


def test_info_reports_unusable_executable_in_one_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "wadsim", "info"],
                         env=_clean_env(WADSIM_LMP=str(tmp_path / "no_such_lmp")),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "no_such_lmp" in out.stderr
    assert "Traceback" not in out.stderr
