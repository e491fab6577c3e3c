"""The scripts share the command line's conventions: ``-o/--output`` names where results
go (``--out`` is kept as an alias), and ``--help`` says what a script does."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SCRIPTS = sorted((Path(__file__).parent.parent / "scripts").glob("*.py"))
#: A module of helpers, not a command; the examples take their one folder as the
#: argument, as ``wadsim analyze RUN`` does; compress_archives converts folders in place.
NO_OUTPUT_OPTION = {"benchtools.py", "example_compression.py", "example_wad.py",
                    "compress_archives.py"}


def _options(path: Path) -> list[tuple[str, ...]]:
    """The option strings of every ``add_argument`` call of a script, read from its source
    (without running it: some import LAMMPS)."""
    calls = [node for node in ast.walk(ast.parse(path.read_text()))
             if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "add_argument"]
    return [tuple(a.value for a in call.args if isinstance(a, ast.Constant)
                  and isinstance(a.value, str)) for call in calls]


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_a_script_writes_where_o_output_says(path):
    options = _options(path)
    outputs = [names for names in options if {"-o", "--output", "--out"} & set(names)]
    if path.name in NO_OUTPUT_OPTION:
        assert outputs == []
        return
    # One option, spelled as the command line spells it.
    assert len(outputs) == 1 and outputs[0][:2] == ("-o", "--output"), outputs


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_a_script_says_what_it_does_in_a_whole_sentence(path):
    doc = ast.get_docstring(ast.parse(path.read_text()))
    assert doc, f"{path.name} has no docstring for --help"
    first = " ".join(doc.split("\n\n")[0].split())
    assert first.endswith((".", "?", ")")) and len(first) > 30, first


def test_compress_archives_converts_an_archive_and_leaves_a_run_folder(tmp_path):
    import importlib.util

    import pandas as pd

    spec = importlib.util.spec_from_file_location(
        "compress_archives", Path(__file__).parent.parent / "scripts" / "compress_archives.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    table = pd.DataFrame({"frame": [0, 0, 1], "network": ["load"] * 3, "fibre": [1, 2, 1],
                          "s_start_over_d": [0.0, 1.5, 2.0], "s_end_over_d": [1.0, 4.0, 2.5],
                          "length_over_d": [1.0, 2.5, 0.5]})
    archive, run = tmp_path / "archive", tmp_path / "run"
    for folder in (archive, run):
        folder.mkdir()
        (folder / "build.json").write_text("{}")
        table.to_csv(folder / "segments.csv", index=False)
    (run / "in.wad").write_text("# a run folder's deck\n")
    assert module.convert(archive) == ["segments.csv"]
    assert not (archive / "segments.csv").exists()
    pd.testing.assert_frame_equal(pd.read_csv(archive / "segments.csv.gz"), table)
    assert module.convert(run) == [] and (run / "segments.csv").is_file()
    assert module.convert(archive) == []                  # converted once
