"""The README and docs/ say what the code does: the scene-key table is the code's, every
linked page exists, and every code block marked runnable runs."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from wadsim.scene import Scene, key_table, key_table_markdown

ROOT = Path(__file__).parent.parent
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]


def test_the_scene_key_table_is_generated_from_the_scene():
    text = (ROOT / "docs" / "keys.md").read_text()
    begin, end = "<!-- scene-keys:begin -->\n", "<!-- scene-keys:end -->"
    table = text[text.index(begin) + len(begin):text.index(end)]
    # Regenerate with: python -c "from wadsim.scene import key_table_markdown as k; print(k())"
    assert table == key_table_markdown()
    keys = set(re.findall(r"^\| `(\w+)` \|", table, flags=re.M))
    assert keys == set(Scene().to_flat()) == {row["key"] for row in key_table()}


def test_the_command_line_reference_is_rendered_from_the_parser():
    from wadsim.cli import reference_markdown

    text = (ROOT / "docs" / "cli.md").read_text()
    begin, end = "<!-- cli:begin -->\n", "<!-- cli:end -->"
    # Regenerate with: python -c "from wadsim.cli import reference_markdown as r; print(r())"
    assert text[text.index(begin) + len(begin):text.index(end)] == reference_markdown()


def test_the_code_map_lists_every_module_and_only_modules_that_exist():
    """docs/code.md names every module of the package once it exists, and no other."""
    package = ROOT / "src" / "wadsim"
    modules = {f"wadsim/{p.relative_to(package).as_posix()}" for p in package.rglob("*.py")}
    named = set(re.findall(r"`(wadsim/[\w/]+\.py)`", (ROOT / "docs" / "code.md").read_text()))
    assert modules - {m for m in modules if m.endswith("/__init__.py")
                      and m != "wadsim/__init__.py"} <= named, "modules missing from code.md"
    assert named <= modules, f"code.md names modules that do not exist: {named - modules}"


def test_every_row_of_the_key_table_says_what_the_key_means():
    for row in key_table():
        assert len(row["meaning"]) > 10, row


def test_every_page_the_readme_links_to_exists():
    links = re.findall(r"\]\((docs/[^)#]+)\)", README.read_text())
    assert links, "the README links to its documentation"
    missing = [link for link in links if not (ROOT / link).is_file()]
    assert missing == []


def _runnable_blocks():
    for page in PAGES:
        text = page.read_text()
        for match in re.finditer(r"<!-- runnable( \(needs (\w+)\))?[^>]*-->\n```python\n"
                                 r"(.*?)```", text, re.S):
            line = text[:match.start()].count("\n") + 1
            yield pytest.param(match.group(3), match.group(2), id=f"{page.name}:{line}")


BLOCKS = list(_runnable_blocks())


def test_there_are_runnable_blocks():
    # The MDAnalysis recipe of docs/formats.md at least; a marker that no longer matches
    # its block would otherwise drop it from the tests without a word.
    assert any("formats.md" in p.id for p in BLOCKS)
    assert any(p.values[1] == "ovito" for p in BLOCKS)


@pytest.mark.lammps
@pytest.mark.slow
@pytest.mark.parametrize("code, needs", BLOCKS)
def test_a_runnable_block_runs(code, needs, smoke_run, tmp_path):
    # A block marked "(needs X)" uses an optional package (OVITO): skipped without it.
    if needs:
        pytest.importorskip(needs)
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, env={**os.environ, "WADSIM_RUN": str(smoke_run)},
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
