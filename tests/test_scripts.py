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
