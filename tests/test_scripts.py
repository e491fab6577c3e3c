"""The scripts share the command line's conventions: ``-o/--output`` names where results
go (``--out`` is kept as an alias), and ``--help`` says what a script does."""

from __future__ import annotations

import ast
import math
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


def _script(name: str, monkeypatch=None):
    """The script ``scripts/NAME.py`` as a module (with ``scripts/`` on the path where it
    imports benchtools)."""
    import importlib.util

    if monkeypatch is not None:
        monkeypatch.syspath_prepend(str(Path(__file__).parent.parent / "scripts"))
    spec = importlib.util.spec_from_file_location(
        name, Path(__file__).parent.parent / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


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
    """An archive in the gzip layout becomes the packed one: its crossings and contacts
    read back the same (to float32), its segments go because the crossings give them
    again (checked against the analysis' own segments() with the fibres' ends), and an
    archive without crossings keeps its segments, packed. A run folder is left alone."""
    import gzip
    import json

    import numpy as np
    import pandas as pd

    from wadsim.analysis.segments import contact_points, segments
    from wadsim.archive import read_contacts, read_crossings, read_segments
    from wadsim.fileio import check_manifest, file_digest

    module = _script("compress_archives")
    # Two frames of crossings among four fibres of 10 d; fibre 1 is crossed three times.
    crossings = pd.DataFrame({
        "frame": [0, 0, 0, 1, 1], "fibre_a": [0, 1, 1, 0, 1], "fibre_b": [1, 2, 3, 1, 2],
        "s_a_over_d": [2.5, 1.25, 6.0, 3.0, 4.0], "s_b_over_d": [3.5, 8.0, 0.5, 9.0, 2.0],
        "x_over_d": [1.0] * 5, "y_over_d": [2.0] * 5, "z_over_d": [3.0] * 5,
        "fx_over_Efd2": [1e-6] * 5, "fy_over_Efd2": [0.0] * 5, "fz_over_Efd2": [0.0] * 5,
        "force_over_Efd2": [1e-6, 2e-7, 3e-6, 4e-6, 5e-8], "n_pairs": [1, 2, 1, 3, 1],
        "max_overlap_over_d": [1e-4, 2e-5, 3e-4, 4e-4, 1e-6],
        "load_bearing": [True, False, True, True, True]})
    ends = np.zeros(4), np.full(4, 10.0)
    parts = []
    for frame, rows in crossings.groupby("frame"):
        for network, chosen in (("load", rows[rows["load_bearing"]]), ("geometric", rows)):
            seg, _ = segments(*contact_points(chosen), *ends)
            parts.append(seg.assign(frame=frame, network=network))
    table = pd.concat(parts, ignore_index=True)[["frame", "network", "fibre",
                                                 "s_start_over_d", "s_end_over_d",
                                                 "length_over_d"]]
    # Only fibre 1 has two points or more: 3 in frame 0 (2 load-bearing), 2 in frame 1
    # (both): 1 + 2 segments, then 1 + 1.
    assert len(table) == 5
    dump = ("ITEM: TIMESTEP\n500\nITEM: NUMBER OF ENTRIES\n2\nITEM: BOX BOUNDS ff ff ff\n"
            "0 10\n0 10\n0 5\nITEM: ENTRIES atom1 atom2 distance_over_d fx_over_Efd2 "
            "fy_over_Efd2 fz_over_Efd2\n7 3 0.999 1.5e-6 0 -2e-7\n1 2 0.9995 0 3e-7 0\n")
    archive, lean, run = tmp_path / "archive", tmp_path / "lean", tmp_path / "run"
    for folder in (archive, lean, run):
        (folder / "frames").mkdir(parents=True)
        (folder / "build.json").write_text("{}")
        (folder / "segments.csv.gz").write_bytes(gzip.compress(
            table.to_csv(index=False).encode(), mtime=0))
    (archive / "crossings.csv.gz").write_bytes(gzip.compress(
        crossings.to_csv(index=False).encode(), mtime=0))
    (archive / "frames/contacts.0001.dump.gz").write_bytes(gzip.compress(dump.encode()))
    (archive / "tables.sha256.json").write_text(json.dumps(
        {n: file_digest(archive / n) for n in ("build.json", "segments.csv.gz",
                                                "crossings.csv.gz",
                                                "frames/contacts.0001.dump.gz")}))
    (run / "in.wad").write_text("# a run folder's deck\n")
    assert module.convert(archive) == ["crossings.csv.gz", "frames/contacts.0001.dump.gz",
                                       "segments.csv.gz"]
    assert sorted(p.relative_to(archive).as_posix() for p in archive.rglob("*")
                  if p.is_file()) == ["build.json", "crossings.npz",
                                      "frames/contacts.0001.npz", "tables.sha256.json"]
    assert check_manifest(archive / "tables.sha256.json") == \
        ["build.json", "crossings.npz", "frames/contacts.0001.npz"]
    kept = read_crossings(archive)
    assert list(kept.columns) == ["frame", "fibre_a", "fibre_b", "s_a_over_d", "s_b_over_d",
                                  "force_over_Efd2", "n_pairs", "load_bearing"]
    pd.testing.assert_frame_equal(kept, crossings[list(kept.columns)], rtol=1e-7)
    pd.testing.assert_frame_equal(read_segments(archive), table)
    pairs = read_contacts(archive, 1)
    assert pairs.step == 500 and list(pairs.i) == [0, 2] and list(pairs.j) == [1, 6]
    # The force on the lower index: the dump's 7-3 pair turned round.
    assert np.allclose(pairs.force[1], [-1.5e-6, 0, 2e-7], rtol=1e-7)
    assert module.convert(lean) == ["segments.csv.gz"]
    pd.testing.assert_frame_equal(read_segments(lean), table)
    assert module.convert(run) == [] and (run / "segments.csv.gz").is_file()
    assert module.convert(archive) == []                  # converted once
    # Packed crossings of the layout that kept each crossing's deepest overlap are packed
    # again without it, the manifest following; the rest of the table is unchanged.
    from wadsim.archive import pack_table
    (archive / "crossings.npz").write_bytes(pack_table(crossings[[
        *kept.columns[:-1], "max_overlap_over_d", "load_bearing"]]))
    manifest = json.loads((archive / "tables.sha256.json").read_text())
    manifest["crossings.npz"] = file_digest(archive / "crossings.npz")
    (archive / "tables.sha256.json").write_text(json.dumps(manifest))
    assert module.convert(archive) == ["crossings.npz (without max_overlap_over_d)"]
    pd.testing.assert_frame_equal(read_crossings(archive), kept)
    assert check_manifest(archive / "tables.sha256.json") == \
        ["build.json", "crossings.npz", "frames/contacts.0001.npz"]
    assert module.convert(archive) == []


def test_bench_scaling_reads_lammps_histograms_and_inverts_its_model(monkeypatch):
    """The counts come from LAMMPS' end-of-run histograms; the ghost cost c solved from a
    2-rank efficiency gives that efficiency back through the model
    1 / (imbalance · (1 + c · ghost_share))."""
    module = _script("bench_scaling", monkeypatch)
    # As LAMMPS 22 Jul 2025 prints them after a run on 2 ranks.
    log = ("Nlocal:        18923.5 ave       19393 max       18454 min\n"
           "Histogram: 1 0 0 0 0 0 0 0 0 1\n"
           "Nghost:          927.5 ave         948 max         907 min\n"
           "Histogram: 1 0 0 0 0 0 0 0 0 1\n")
    got = module.counts(log)
    assert got["imbalance"] == pytest.approx(19393 / 18923.5, rel=1e-12)
    assert got["ghost_share"] == pytest.approx(927.5 / 18923.5, rel=1e-12)
    c = module.ghost_cost(0.8, got["imbalance"], got["ghost_share"])
    assert 1 / (got["imbalance"] * (1 + c * got["ghost_share"])) == pytest.approx(0.8, rel=1e-12)
    # An efficiency the imbalance alone explains leaves the ghosts free.
    assert module.ghost_cost(1 / got["imbalance"], got["imbalance"], got["ghost_share"]) == \
        pytest.approx(0.0, abs=1e-12)


def test_wave_hold_model_fits_the_power_of_the_scale(monkeypatch):
    """T0 = A·L_p^alpha through per-L_p means: exact on periods made by that law, whatever
    the scatter of the realizations around each mean."""
    import pandas as pd

    module = _script("wave_hold_model", monkeypatch)
    lp = [20.0, 20.0, 25.0, 25.0, 35.0]
    scatter = [0.9, 1.1, 1.2, 0.8, 1.0]           # means 1 at every L_p
    rows = pd.DataFrame({"persistence_length_over_d": lp,
                         "T0_deck_over_tau": [1.3e3 * p**1.2 * f for p, f in zip(lp, scatter)]})
    alpha, t_ref, lp_ref = module.fit_scale(rows, "T0_deck_over_tau")
    assert alpha == pytest.approx(1.2, rel=1e-9)
    assert lp_ref == 20.0 and t_ref == pytest.approx(1.3e3 * 20**1.2, rel=1e-12)
    # Runs recorded at their reference only have no neighbour estimate: no fit, not a crash.
    rows["T0_neighbour_over_tau"] = float("nan")
    assert all(math.isnan(x) for x in module.fit_scale(rows, "T0_neighbour_over_tau"))
