"""``wadsim run``: build (if needed), run LAMMPS, tabulate the frames and analyse them.

Idempotent: a folder whose frames are complete is not run again (signac-flow style: what
exists on disk decides what runs), and a run that was killed resumes from the checkpoint
of its last recorded frame (:func:`resume_point`), with every later output of the killed
run removed first, so that the folder never mixes frames of two runs.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from . import deck as deckmod
from .build import BUILD_FILE, DECK_FILE, SCENE_FILE, build, write_resume_deck
from .errors import FileFormatError, InputError, RunInterrupted
from .fileio import atomic_write_text
from .report import LOAD_BEARING_TRANSMISSION, transmission
from .runner import run_deck
from .thermo import read_thermo
from .scene import Scene

THERMO_CSV = "thermo.csv"
_STAGES = {code: name for name, code in deckmod.STAGE_CODES.items()}


def load_build(out: str | os.PathLike) -> dict:
    path = Path(out) / BUILD_FILE
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise FileFormatError(f"{path} is missing: run `python -m wadsim build ... -o {out}` "
                              "first") from exc
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{path} is not valid JSON: {exc}") from exc


def frames_table(out: str | os.PathLike) -> pd.DataFrame:
    """The recorded frames of a run as a tidy table (one row per frame).

    Columns: frame, stage, step, time, gap [d], rho_d2 (ρ·d²), s_top and s_bottom (S/E_f
    from each punch), ke (kinetic energy), work (work done by the top punch during the
    frame, which starts from the previous frame's checkpoint; damping losses included),
    elastic_energy (the stored energy as the quasi-static punch work ∫F dh between
    frames, trapezoidal, from the first frame or, for a relaxed reference, from the
    relaxed frame; bpm bonds and Hertz contacts tally no energy in LAMMPS), settled (the
    hold met both settle criteria), force_mismatch |S_top − S_bottom|/|S_top|.
    """
    path = Path(out) / deckmod.FRAMES_FILE
    table = read_thermo(path)
    missing = set(deckmod.FRAME_COLUMNS) - set(table.columns)
    if missing:
        raise FileFormatError(f"frames table {path} lacks columns {sorted(missing)}")
    table["frame"] = table["frame"].astype(int)
    table["stage"] = table.pop("stage_code").map(_STAGES)
    table["settled"] = table["settled"].astype(bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        table["force_mismatch"] = (table["s_top"] - table["s_bottom"]).abs() / \
            table["s_top"].abs()
    side = float(load_build(out)["box"][0])
    force = table["s_top"].to_numpy() * side * side
    gap = table["gap"].to_numpy()
    steps = np.zeros(len(table))
    steps[1:] = 0.5 * (force[1:] + force[:-1]) * (gap[:-1] - gap[1:])
    start = np.flatnonzero(table["stage"].to_numpy() == "relaxed")
    if len(start):
        steps[: start[0] + 1] = 0.0
    table["elastic_energy"] = np.cumsum(steps)
    order = ["frame", "stage", "step", "time", "gap", "rho_d2", "s_top", "s_bottom", "ke",
             "work", "elastic_energy", "settled", "force_mismatch"]
    return table[order]


def unsettled_warning(table: pd.DataFrame) -> str | None:
    """A one-line warning when frames from ρ0 on did not settle within their hold (the
    frames before ρ0 cannot: the bottom punch feels nothing yet), or None. Takes the frames
    or the results table."""
    loaded = table[table["stage"] != "compaction"]
    bad = loaded[~loaded["settled"].astype(bool)]
    if bad.empty:
        return None
    mismatch = bad["force_mismatch"]
    worst = np.nanmax(mismatch.to_numpy()) if mismatch.notna().any() else np.nan
    return (f"{len(bad)} of {len(loaded)} frames from rho0 on did not settle (frames "
            f"{', '.join(str(int(k)) for k in bad['frame'])}; punch forces up to "
            f"{worst:.0%} apart): they are not quasi-static; raise relax_steps (or "
            "relax_time) or lower punch_speed")


def unloaded_reference_warning(table: pd.DataFrame) -> str | None:
    """A one-line warning when the wad is not load-bearing at ρ0 (its reference frame:
    the bottom punch carries less than :data:`~wadsim.report.LOAD_BEARING_TRANSMISSION` of
    the top punch's force), or None. Takes the frames or the results table."""
    ref = table[table["stage"] == "reference"]
    if ref.empty:
        return None
    share = float(transmission(ref)[0])       # NaN where the top punch feels nothing
    if share >= LOAD_BEARING_TRANSMISSION:
        return None
    share = 0.0 if np.isnan(share) else share
    return (f"at rho0 the wad is not load-bearing yet: the bottom punch carries {share:.0%} "
            f"of the top punch's force (load-bearing from {LOAD_BEARING_TRANSMISSION:.0%}), "
            "so the reference state is a pile being pushed, not a loaded network; raise "
            "reference_density to start from one")


def is_complete(out: str | os.PathLike) -> bool:
    """True if the run in ``out`` recorded every frame and wrote its final restart."""
    out = Path(out)
    if not (out / deckmod.FINAL_RESTART).is_file():
        return False
    try:
        return len(frames_table(out)) == load_build(out)["n_records"]
    except FileFormatError:
        return False


def resume_point(out: str | os.PathLike) -> int | None:
    """The newest frame of ``out`` with both a complete checkpoint and its row in the
    frames table (checkpoints are renamed into place only once complete), or None."""
    out = Path(out)
    pattern = deckmod.CHECKPOINT.replace("{:04d}", "*")
    found = sorted(int(p.name.split(".")[1]) for p in out.glob(pattern)
                   if p.name.split(".")[1].isdigit())
    if not found or not (out / deckmod.FRAMES_FILE).is_file():
        return None
    try:
        recorded = set(read_thermo(out / deckmod.FRAMES_FILE)["frame"].astype(int))
    except (FileFormatError, KeyError):
        return None
    usable = [k for k in found if k in recorded]
    return usable[-1] if usable else None


def _roll_back(out: Path, after: int) -> None:
    """Remove what the killed run wrote after frame ``after``'s checkpoint: later rows of
    the frames and thermo files and later snapshots (the resumed run writes them again)."""
    frames_path = out / deckmod.FRAMES_FILE
    lines = frames_path.read_text().splitlines(keepends=True)
    kept = [ln for ln in lines if ln.startswith("#") or
            (ln.strip() and ln.endswith("\n") and int(float(ln.split()[0])) <= after)]
    step = max(int(float(ln.split()[2])) for ln in kept if not ln.startswith("#"))
    atomic_write_text(frames_path, "".join(kept))
    thermo_path = out / deckmod.THERMO_FILE
    if thermo_path.is_file():
        rows = thermo_path.read_text().splitlines(keepends=True)
        kept, comments = rows[:1], []
        for ln in rows[1:]:
            if ln.startswith("#"):
                comments.append(ln)   # kept only if a row it heads is kept
            elif ln.strip() and ln.endswith("\n") and int(float(ln.split()[0])) <= step:
                kept += comments + [ln]
                comments = []
        atomic_write_text(thermo_path, "".join(kept))
    for path in (out / deckmod.FRAMES_DIR).glob("*.dump"):
        index = path.name.split(".")[1]
        if index.isdigit() and int(index) > after:
            path.unlink()
    # The killed run's log, kept for a post-mortem (the resumed run writes log.lammps).
    log = out / "log.lammps"
    if log.is_file():
        log.replace(out / "log.killed.lammps")


def run(out: str | os.PathLike, scene: Scene | None = None, *, backend: str | None = None,
        lmp_command: str | None = None, quiet: bool = False,
        analyse: bool = True) -> pd.DataFrame:
    """Build ``scene`` into ``out`` unless already built, run it unless complete, write the
    frames table ``out/thermo.csv`` and (``analyse``) the contact analysis
    (:func:`wadsim.analysis.analyze`: ``results.csv``, ``segments.csv``, ...).

    Returns the results table, or the frames table when ``analyse`` is false."""
    out = Path(out)
    if (out / BUILD_FILE).is_file():
        if not (out / SCENE_FILE).is_file():
            raise FileFormatError(f"{out / SCENE_FILE} is missing: {out} is an incomplete "
                                  "build; remove it and build again")
        if scene is not None and (out / SCENE_FILE).read_text() != scene.to_toml():
            raise InputError(f"{out} already holds a different scene; choose another output "
                             "folder or remove it")
    else:
        build(scene or Scene(), out)
    info = load_build(out)
    if not is_complete(out):
        after = resume_point(out)
        if after is None:
            deck, steps = out / DECK_FILE, info["total_steps"]
        else:
            _roll_back(out, after)
            work = float(read_thermo(out / deckmod.FRAMES_FILE)["work"].sum())
            deck, steps = write_resume_deck(out, after, work)
            if not quiet:
                print(f"resuming {out} from the checkpoint of frame {after}")
        try:
            run_deck(deck, out, backend=backend, lmp_command=lmp_command, quiet=quiet,
                     total_steps=steps, append_thermo=after is not None)
        except RunInterrupted as exc:
            raise RunInterrupted(f"{exc}; `python -m wadsim run -o {out}` resumes it from "
                                 "its last recorded frame",
                                 restart_path=exc.restart_path) from exc
        if not is_complete(out):
            raise FileFormatError(f"the run in {out} ended without recording all "
                                  f"{info['n_records']} frames")
    table = frames_table(out)
    atomic_write_text(out / THERMO_CSV, table.to_csv(index=False))
    if not analyse:
        return table
    from .analysis import analyze

    return analyze(out)
