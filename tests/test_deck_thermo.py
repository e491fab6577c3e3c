"""Deck text and thermo-file parsing: no LAMMPS needed."""

import numpy as np
import pytest

from wadsim.lammps import deck as deckmod
from wadsim.errors import FileFormatError, InputError
from wadsim.lammps.thermo import first_nonfinite, last_step, read_thermo


def test_thermo_norm_no_follows_thermo_style():
    lines = deckmod.thermo_lines(5)
    style = next(i for i, l in enumerate(lines) if l.startswith("thermo_style"))
    norm = next(i for i, l in enumerate(lines) if "norm no" in l)
    assert norm > style  # LJ units normalise per atom unless norm no comes after the style
    assert "lost error" in lines[norm]


def test_thermo_full_precision_and_step_column_first():
    lines = deckmod.thermo_lines(7, {"ke": "ke", "fz": "f_punch[3]"})
    fix = next(l for l in lines if l.startswith("fix wadsim_thermo"))
    assert fix.split()[4] == "7"
    assert '"$(step) $(time:%.17g) $(ke:%.17g) $(fmax:%.17g) $(f_punch[3]:%.17g)"' in fix
    assert 'title "# step time ke fmax fz"' in fix


def test_bad_arguments_are_rejected():
    with pytest.raises(InputError, match="thermo_every"):
        deckmod.thermo_lines(0)
    with pytest.raises(InputError, match="guard_every"):
        deckmod.guard_lines(0)
    with pytest.raises(InputError, match="identifiers"):
        deckmod.thermo_lines(1, {"bad name": "ke"})
    deck = deckmod.Deck().add("a", ["units lj"])
    with pytest.raises(ValueError, match="already"):
        deck.add("a", ["units lj"])


def test_deck_counts_steps_and_writes_atomically(tmp_path):
    deck = deckmod.Deck("t").add("x", ["units lj"]).run(100).run(50)
    assert deck.total_steps == 150
    path = deck.write(tmp_path / "in.x")
    assert path.read_text() == deck.text()
    assert [p.name for p in tmp_path.iterdir()] == ["in.x"]  # no temporary left behind


def test_read_thermo_roundtrip_and_partial_last_row(tmp_path):
    path = tmp_path / "thermo.dat"
    path.write_text("# step ke\n0 1.5\n10 0.30000000000000004\n20 0.2")  # last row unfinished
    frame = read_thermo(path)
    assert list(frame.columns) == ["step", "ke"]
    assert frame["step"].tolist() == [0, 10]
    assert frame["ke"].iloc[1] == 0.30000000000000004  # 17 significant digits survive
    assert last_step(path) == 10


def test_read_thermo_restart_duplicates_keep_last(tmp_path):
    path = tmp_path / "thermo.dat"
    path.write_text("# step ke\n0 1\n10 2\n10 3\n20 4\n")
    assert read_thermo(path)["ke"].tolist() == [1, 3, 4]


@pytest.mark.parametrize("text, match", [
    ("0 1\n", "header"),
    ("# step ke\n0 1 2\n", "fields"),
    ("# step ke\n0 abc\n", "non-numeric"),
])
def test_read_thermo_rejects_bad_files(tmp_path, text, match):
    path = tmp_path / "thermo.dat"
    path.write_text(text)
    with pytest.raises(FileFormatError, match=match):
        read_thermo(path)


def test_read_thermo_missing_file_names_it(tmp_path):
    with pytest.raises(FileFormatError, match="nothere.dat"):
        read_thermo(tmp_path / "nothere.dat")


def test_first_nonfinite_reports_step_and_column(tmp_path):
    path = tmp_path / "thermo.dat"
    path.write_text("# step ke pe\n0 1 2\n10 1 inf\n20 nan 3\n")
    assert first_nonfinite(read_thermo(path)) == (10, "pe", np.inf)


def test_templates_are_filled_completely():
    from wadsim.model.calibration import ModelParameters, calibrate

    for rep in ("bpm", "angle"):
        coeffs = calibrate(0.5, ModelParameters(representation=rep))
        lines = deckmod.model_lines(coeffs, "w.data")
        assert not any("@" in line for line in lines)
        assert "read_data w.data" in lines
    with pytest.raises(KeyError, match="needs a value for @side@"):
        deckmod.template_lines("punches", wall_contact="x", top_start=1.0, total_length=1.0,
                               area=1.0)
    with pytest.raises(KeyError, match="no placeholder for"):
        deckmod.template_lines("model_angle", boundary="f f f", data_file="w", extra=1)
