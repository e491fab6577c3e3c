"""Runs that survive being killed, and determinism: a smoke run killed with SIGKILL halfway
resumes from its last checkpoint and ends bit-identical to an uninterrupted run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from wadsim.lammps import deck as deckmod
from wadsim.protocol import compression
from wadsim.builder import build
from wadsim.rundir import RunDir
from wadsim import run
from wadsim.scene import Scene

SMOKE = Scene.preset("smoke")


def test_same_scene_and_seed_give_bit_identical_inputs(tmp_path):
    build(SMOKE, tmp_path / "a")
    build(SMOKE, tmp_path / "b")
    for name in ("wad.data", "in.wad", "scene.toml"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    # The build records agree on everything but when and how each build was made.
    a, b = (json.loads((tmp_path / k / "build.json").read_text()) for k in ("a", "b"))
    assert a.pop("provenance").keys() == b.pop("provenance").keys()
    a.pop("record_digest"), b.pop("record_digest")     # a digest over the provenance too
    assert a == b


def test_a_fresh_build_has_no_resume_point(tmp_path):
    build(SMOKE, tmp_path)
    assert RunDir(tmp_path).resume_point() is None


#: The smoke scene made small (300 d of fibre in a 12 d box, 6 frames from ρ0), its
#: protocol check kept: a run of a few seconds whose frames still hold every kind of
#: block (ramps, holds, check holds, checkpoints).
TINY = SMOKE.with_settings(["box_side=12.0", "total_length=300.0", "onset_density=0.1308",
                            "punch_speed=0.02", "relax_steps=3000",
                            "compaction_relax_steps=3000", "n_frames=6",
                            "n_compaction_frames=1", "compaction_ratio=2.0"])


@pytest.mark.lammps
@pytest.mark.slow
def test_a_killed_run_resumes_to_the_same_results(tmp_path):
    import warnings

    from wadsim.errors import PhysicsWarning

    whole = tmp_path / "whole"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PhysicsWarning)     # a tiny wad: frames unsettled
        run(whole, TINY, quiet=True)
    out = tmp_path / "killed"
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY.to_toml())
    proc = subprocess.Popen([sys.executable, "-m", "wadsim", "run", str(scene),
                             "-o", str(out), "--quiet"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    checkpoint = out / compression.CHECKPOINT.format(3)
    deadline = time.monotonic() + 300
    while not checkpoint.is_file() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert checkpoint.is_file(), proc.stderr.read() if proc.poll() is not None else "timeout"
    # Into frame 4, as soon as it has written output of its own (which must be undone): a
    # run this small ends within a second of its last checkpoint.
    thermo = out / deckmod.THERMO_FILE
    written = thermo.stat().st_size
    while thermo.stat().st_size == written and proc.poll() is None:
        time.sleep(0.001)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not RunDir(out).is_complete()
    after = RunDir(out).resume_point()
    assert after >= 3
    run(out, quiet=True)
    assert (out / "log.killed.1.lammps").is_file()
    # The energy guards of the resumed deck start from the punch work done before it.
    work = RunDir(whole).frames()["work_over_Efd3"]
    first = (out / "in.resume").read_text().split(f"variable {compression.WORK_BEFORE} equal ")
    assert float(first[1].split()[0]) == pytest.approx(work[: after + 1].sum(), rel=1e-12)
    # Every frame starts over from a checkpoint, in the uninterrupted run as in the resumed
    # one, so the same commands run from the same state: identical to the last bit.
    for name in (compression.FRAMES_FILE, deckmod.THERMO_FILE, "results.csv", "segments.csv",
                 "crossings.csv"):
        assert (out / name).read_bytes() == (whole / name).read_bytes(), name
