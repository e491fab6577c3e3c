"""The notebooks in notebooks/ run top to bottom on a real smoke run."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import nbclient
import nbformat
import pytest

pytestmark = [pytest.mark.lammps, pytest.mark.slow]

FOLDER = Path(__file__).parent.parent / "notebooks"
#: Each notebook and a line its run must print: the check it ends its story with.
NOTEBOOKS = {"load_bearing_contacts.ipynb": "identical to results.csv:"}


def test_every_notebook_in_the_folder_is_tested():
    assert sorted(p.name for p in FOLDER.glob("*.ipynb")) == sorted(NOTEBOOKS)


@pytest.mark.parametrize("name", sorted(NOTEBOOKS))
def test_notebook_runs(name, smoke_run, monkeypatch):
    path = FOLDER / name
    monkeypatch.setenv("WADSIM_RUN", str(smoke_run))
    # The kernel is started as `python`: make that this interpreter.
    monkeypatch.setenv("PATH", f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.delenv("MPLBACKEND", raising=False)   # the kernel's inline backend shows figures
    nb = nbformat.read(path, as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}}).execute()
    errors = [o for cell in nb.cells if cell.cell_type == "code"
              for o in cell.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    images = [o for cell in nb.cells if cell.cell_type == "code"
              for o in cell.get("outputs", []) if "image/png" in o.get("data", {})]
    assert len(images) >= 3   # network, l_c and S, segment lengths
    printed = "".join(o.get("text", "") for cell in nb.cells if cell.cell_type == "code"
                      for o in cell.get("outputs", []) if o.get("output_type") == "stream")
    assert NOTEBOOKS[name] in printed
