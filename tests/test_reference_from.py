"""Runs that share a reference: a relaxed run at ρ0 takes the frames up to ρ0 from the
unrelaxed run of the same wad instead of compacting the wad again (a third of a run's
steps at the fair scale), and must end exactly as if it had made them itself."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from wadsim import run
from wadsim.builder import build
from wadsim.errors import InputError
from wadsim.lammps import deck as deckmod
from wadsim.protocol import compression
from wadsim.rundir import REFERENCE_SOURCE_FILE, RunDir
from wadsim.scene import Scene

SMOKE = Scene.preset("smoke")
RELAXED = SMOKE.with_settings(['reference="relaxed"'])
#: The relaxed case at a higher rho0 (as the 2 rho0 case of a study, which compacts the wad
#: further before its reference).
DENSER = RELAXED.with_settings(["reference_over_onset=2.0", "compaction_ratio=1.5"])


def test_the_deck_through_a_frame_ends_with_its_checkpoint(tmp_path):
    build(SMOKE, tmp_path / "u")
    build(RELAXED, tmp_path / "r")
    build(DENSER, tmp_path / "2rho0")
    text = {k: (tmp_path / k / "in.wad").read_text() for k in ("u", "r", "2rho0")}
    last = RunDir(tmp_path / "u").reference_index()
    assert last == SMOKE.protocol.n_compaction_frames     # the compaction frames come first
    through = compression.deck_through_frame(text["u"], last)
    final_block = through.split("# --- ")[-1]
    assert final_block.startswith(f"checkpoint (frame {last})")
    assert compression.CHECKPOINT.format(last) in final_block
    assert f"(frame {last + 1})" not in through and f"(frame {last})" in through
    # The unrelaxed and relaxed runs at ρ0 part only after it; at 2 ρ0 already before.
    assert compression.deck_through_frame(text["r"], last) == through
    assert text["r"] != text["u"]
    assert compression.deck_through_frame(text["2rho0"], last) != through
    # Past the last frame it is the whole deck but its title.
    assert compression.deck_through_frame(text["u"], 10 ** 6) == \
        text["u"].split("\n", 1)[1]


def test_a_reference_is_taken_only_from_a_run_that_reaches_it_alike(tmp_path):
    source = RunDir(tmp_path / "unrelaxed")
    build(SMOKE, source.path)
    dest = RunDir(tmp_path / "relaxed")
    build(RELAXED, dest.path)
    # Sharing compares what each build recorded: the digest of its own deck up to ρ0.
    import hashlib

    for folder in (source, dest):
        through = compression.deck_through_frame(folder.deck.read_text(),
                                                 folder.reference_index())
        assert folder.record().reference_deck_digest == \
            hashlib.sha256(through.encode()).hexdigest()
    with pytest.raises(InputError, match="has not yet recorded its reference"):
        dest.take_reference(source)
    with pytest.raises(InputError, match="the run itself"):
        dest.take_reference(dest)
    other_wad = RunDir(tmp_path / "seed2")
    build(RELAXED.with_settings(["seed=2"]), other_wad.path)
    with pytest.raises(InputError, match="another wad"):
        dest.take_reference(other_wad)
    denser = RunDir(tmp_path / "2rho0")
    build(DENSER, denser.path)
    with pytest.raises(InputError, match="other commands"):
        dest.take_reference(denser)
    (dest.frames_file).write_text("# frame\n")
    with pytest.raises(InputError, match="already holds a run"):
        dest.take_reference(source)
    # Nothing was copied by the refusals.
    assert not (dest.path / REFERENCE_SOURCE_FILE).exists() and not dest.checkpoints()


@pytest.mark.lammps
@pytest.mark.slow
def test_a_relaxed_run_from_the_unrelaxed_reference_is_the_relaxed_run(
        smoke_run, smoke_relaxed_run, tmp_path):
    out = tmp_path / "shared"
    run(out, RELAXED, quiet=True, reference_from=smoke_run)
    taken = RunDir(out).reference_source()
    last = RunDir(out).reference_index()
    assert RunDir(out).reference_source_path() == smoke_run.resolve()
    assert not Path(taken["source"]).is_absolute()      # it travels with the study
    assert taken["frames"] == list(range(last + 1))
    # Only the frames after the reference ran here.
    assert (out / "in.resume").read_text().splitlines()[0].endswith(
        f"resumed after frame {last}")
    # Each frame starts over from a checkpoint, the reference's too, so the relaxed run
    # from the unrelaxed run's reference runs the same commands from the same state as the
    # relaxed run that compacted the wad itself: identical to the last bit.
    for name in (compression.FRAMES_FILE, deckmod.THERMO_FILE, compression.RESETS_FILE,
                 compression.CHECK_FRAMES_FILE, "results.csv", "segments.csv"):
        assert (out / name).read_bytes() == (smoke_relaxed_run / name).read_bytes(), name
    # Asked again, the complete run is not run again; another source is refused while the
    # run is incomplete, and a complete run ignores the request.
    again = run(out, quiet=True, analyse=False, reference_from=smoke_run)
    assert len(again) == len(RunDir(smoke_relaxed_run).frames())
    assert json.loads((out / REFERENCE_SOURCE_FILE).read_text()) == taken
