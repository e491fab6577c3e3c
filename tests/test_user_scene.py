"""Scenes a user writes: files that extend a preset, keys cleared with `none`, an onset
that belongs to another wad, and the how-to's files (docs/howto_my_wad.md), built."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from wadsim.builder import build
from wadsim.errors import InputError
from wadsim.presets import PRESETS
from wadsim.scene import Scene

HOWTO = Path(__file__).parent.parent / "docs" / "howto_my_wad.md"


def _howto_files() -> dict[str, str]:
    text = HOWTO.read_text()
    return dict(re.findall(r"<!-- scene file: (\S+) -->\n```toml\n(.*?)```", text, re.S))


def test_the_howto_has_its_two_scene_files():
    assert set(_howto_files()) == {"my_wad.toml", "my_loaded_wad.toml"}


def test_the_howto_wad_builds_as_it_says(tmp_path):
    path = tmp_path / "my_wad.toml"
    path.write_text(_howto_files()["my_wad.toml"])
    scene = Scene.load(path)
    g = scene.generation
    assert scene.resolved and g.reference_density == 0.2 and g.reference_over_onset is None
    assert g.persistence_length == 20.0 and g.total_length == 1200.0 and g.seed == 3
    # The smoke preset's box and protocol are kept (the file extends it).
    assert g.box_side == PRESETS["smoke"]["box_side"]
    assert scene.protocol.n_frames == PRESETS["smoke"]["n_frames"]
    record = build(scene, tmp_path / "run")
    assert record.n_fibres > 0 and record.reference_density == 0.2
    assert "fibres" in record.summary()


def test_the_howto_loaded_wad_measures_its_own_onset(tmp_path):
    path = tmp_path / "my_loaded_wad.toml"
    path.write_text(_howto_files()["my_loaded_wad.toml"])
    scene = Scene.load(path)
    # The smoke wad's onset is not this wad's: it is cleared, so build measures it.
    assert scene.generation.reference_over_onset == PRESETS["smoke"]["reference_over_onset"]
    assert scene.generation.onset_density is None and not scene.resolved


def test_an_inherited_onset_stays_where_the_wad_does_not_change():
    smoke = Scene.preset("smoke")
    assert smoke.with_settings(["seed=4"]).generation.onset_density == \
        PRESETS["smoke"]["onset_density"]
    assert smoke.with_settings(["n_frames=4"]).generation.onset_density == \
        PRESETS["smoke"]["onset_density"]
    # Given with the change, the user's value is kept.
    kept = smoke.with_settings(["persistence_length=15", "onset_density=0.2"])
    assert kept.generation.onset_density == 0.2


def test_any_key_can_be_cleared_with_none():
    cleared = Scene.preset("smoke").with_settings(["onset_density=none"])
    assert cleared.generation.onset_density is None
    # A key that has no default to fall back on says so in one line.
    with pytest.raises(InputError, match="persistence_length"):
        Scene.preset("smoke").with_settings(["persistence_length=none"])


@pytest.mark.parametrize("text", ["", "# only a comment\n"])
def test_an_empty_scene_file_is_refused(tmp_path, text):
    path = tmp_path / "empty.toml"
    path.write_text(text)
    with pytest.raises(InputError, match="sets no key"):
        Scene.load(path)


def test_a_file_over_a_preset_on_the_command_line(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("seed = 7\n")
    proc = subprocess.run([sys.executable, "-m", "wadsim", "build", str(path), "--preset",
                           "smoke", "-o", str(tmp_path / "run")], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr
    scene = Scene.load(tmp_path / "run" / "scene.toml")
    assert scene.generation.seed == 7 and scene.generation.box_side == 20.0
    # A file that extends a preset and a --preset as well: one base, said in one line.
    path.write_text('extends = "smoke"\nseed = 7\n')
    proc = subprocess.run([sys.executable, "-m", "wadsim", "build", str(path), "--preset",
                           "smoke", "-o", str(tmp_path / "run2")], capture_output=True,
                          text=True)
    assert proc.returncode == 2 and "give one base" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
