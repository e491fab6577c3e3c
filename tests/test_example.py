"""The README's example and one-command snippet end as the README says: with the one
note it quotes and explains, nothing else on stderr, and the figure written."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
pytestmark = [pytest.mark.lammps, pytest.mark.slow]


def _quoted_note() -> str:
    """The note the README's example section says the example ends with."""
    text = (ROOT / "README.md").read_text()
    example = text[text.index("## Example"):text.index("## Test")]
    note = re.search(r"`PhysicsWarning: (.+?)\s*\.\.\.", example, re.S)
    assert note, "the README quotes the example's note"
    return " ".join(note.group(1).split())


def _messages(stderr: str) -> list[str]:
    # A warning's source line (Python prints it under the message) is not a message.
    return [line for line in stderr.splitlines() if line.strip()
            and not line.startswith("  ")]


def test_the_example_ends_with_the_readme_note_and_its_figure(smoke_run, tmp_path):
    # On a copy of the session's smoke run (the same scene, complete): the example skips
    # LAMMPS, analyses and plots, and prints what a fresh run prints after its run.
    out = tmp_path / "smoke"
    shutil.copytree(smoke_run, out)
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "example_compression.py"),
                           str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    messages = _messages(proc.stderr)
    assert len(messages) == 1 and _quoted_note() in " ".join(messages[0].split())
    # The warning points at the user's line, not at wadsim's.
    assert "example_compression.py" in messages[0]
    assert (out / "compression.png").stat().st_size > 0


def test_the_one_command_snippet_ends_with_the_same_note(smoke_run, tmp_path):
    out = tmp_path / "smoke"
    shutil.copytree(smoke_run, out)
    proc = subprocess.run([sys.executable, "-m", "wadsim", "run", "--preset", "smoke",
                           "-o", str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    messages = _messages(proc.stderr)
    assert [m.split(": ", 2)[:2] for m in messages] == [["wadsim", "warning"]]
    assert _quoted_note() in " ".join(messages[0].split())
