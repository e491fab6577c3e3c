"""``wadsim build``: a scene → the files of a compression run in one folder.

OUT/scene.toml   the fully resolved scene
OUT/wad.npz      the generated wad (``Wad.load``)
OUT/wad.data     LAMMPS data file
OUT/in.wad       LAMMPS deck: ``cd OUT && lmp -in in.wad`` (or under ``mpiexec``)
OUT/build.json   summary and frame schedule (read by ``wadsim run`` and the analysis)
OUT/frames/      per-frame snapshots, written by the run
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np


from . import deck as deckmod
from .datafile import write_data
from .errors import InputError
from .fileio import atomic_write_text
from .generate import generate_wad
from .model import calibrate
from .protocol import PUNCH_CLEARANCE, Frame, schedule
from .scene import Scene
from .wad import Wad

DECK_FILE = "in.wad"
DATA_FILE = "wad.data"
WAD_FILE = "wad.npz"
SCENE_FILE = "scene.toml"
BUILD_FILE = "build.json"
#: Measured throughput on the project's 2-core machine, one MPI rank (bpm chains with
#: walls, punches and damping; issue 5): used only for the time estimate.
ATOM_STEPS_PER_S = {"bpm": 2.5e6, "angle": 6.5e6}
#: LAMMPS memory per bead, measured order of magnitude (bpm/sphere with neighbour lists).
BYTES_PER_BEAD = 2000


@dataclass(frozen=True)
class BuildResult:
    """What ``build`` wrote and what the run will cost (estimates)."""

    out: Path
    n_fibres: int
    n_beads: int
    box: tuple[float, float, float]
    reference_density: float
    start_density: float
    top_start: float
    frames: list[Frame]
    total_steps: int
    estimated_wall_s: float
    estimated_memory_mib: float

    def summary(self) -> str:
        h = self.estimated_wall_s
        when = f"{h:.0f} s" if h < 120 else f"{h / 60:.0f} min" if h < 7200 else \
            f"{h / 3600:.1f} h"
        return (f"{self.n_fibres} fibres, {self.n_beads} beads, box "
                f"{self.box[0]:.4g} x {self.box[1]:.4g} x {self.box[2]:.4g} d; "
                f"rho·d² {self.start_density:.4g} -> rho0 {self.reference_density:.4g} -> "
                f"{self.frames[-1].density:.4g} in {len(self.frames)} frames; "
                f"at most {self.total_steps} steps (holds end early once settled), "
                f"up to about {when} on one core here, ~{self.estimated_memory_mib:.0f} MiB")


def _setup_blocks(scene: Scene, coeffs, data_file: str, side: float, top_start: float,
                  total_length: float, *, first: bool) -> list[tuple[str, list[str], str]]:
    """Everything a run needs before its first step; repeated after each rest-shape reset
    (``first=False``: continue the thermo and frames files, keep step and time)."""
    p = scene.protocol
    carry = [] if first else ["reset_timestep ${reset_step} time ${reset_time}"]
    return [
        ("model", deckmod.model_lines(coeffs, data_file) + carry,
         "fibres as calibrated bead chains (wadsim.model)"),
        ("walls and punches", deckmod.punch_lines(coeffs, side, top_start, total_length), ""),
        ("damping", deckmod.damping_lines(
            p.damping, coeffs.bead_mass / p.drag_time if p.drag_time else 0.0), ""),
        ("integrator", deckmod.integrator_lines(coeffs), ""),
        ("snapshots", deckmod.snapshot_lines(header=first), ""),
        ("output", deckmod.thermo_lines(
            p.thermo_every, {"gap": "v_gap", "rho_d2": "v_rho_d2", "s_top": "v_s_top",
                             "s_bottom": "v_s_bottom"}, append=not first), ""),
        ("guards", deckmod.guard_lines(min(p.thermo_every, 100)), ""),
    ]


def compression_deck(scene: Scene, coeffs, side: float, top_start: float,
                     total_length: float, frames: list[Frame]) -> deckmod.Deck:
    """The deck of a compression run (see :mod:`wadsim.protocol`).

    For a ``relaxed`` reference, the state at ρ0 is reset ``relax_iterations`` times: the
    data file it is written to and re-read from makes every fibre's current shape its rest
    shape, and a hold lets the contacts, which still press, push the fibres apart; each
    reset removes the bending energy that hold stored. Then a frame at ρ0 is recorded
    (stage ``relaxed``) and compression goes on from there.
    """
    p = scene.protocol
    deck = deckmod.Deck(f"wadsim compression: {p.reference} reference, "
                        f"rho0 {scene.generation.reference_density:g}")
    for name, lines, why in _setup_blocks(scene, coeffs, DATA_FILE, side, top_start,
                                          total_length, first=True):
        deck.add(name, lines, why)
    offset = 0.0
    index = 0
    for frame in frames:
        frame = replace(frame, index=index)
        lines = deckmod.frame_lines(frame, offset, p.punch_speed, p.force_tolerance,
                                    p.ke_tolerance)
        deck.add(f"frame {index} ({frame.stage}, rho_d2 {frame.density:.4g})", lines)
        deck.total_steps += frame.ramp_steps + frame.hold_steps
        offset -= frame.ramp_distance
        index += 1
        if frame.stage != "reference":
            continue
        deck.add("reference restart", [f"write_restart {deckmod.REFERENCE_RESTART}"])
        if p.reference == "relaxed":
            for it in range(p.relax_iterations):
                deck.add(f"rest-shape reset {it + 1}", deckmod.reset_lines())
                for name, lines, why in _setup_blocks(scene, coeffs, deckmod.RELAX_DATA,
                                                      side, frame.gap, total_length,
                                                      first=False):
                    deck.add(f"{name} (reset {it + 1})", lines, why)
                deck.add(f"relax {it + 1}", deckmod.settle_lines(
                    p.relax_steps, p.force_tolerance, p.ke_tolerance))
                deck.total_steps += p.relax_steps
            deck.add("relaxed reference", deckmod.record_lines(
                index, deckmod.STAGE_CODES["relaxed"]))
            index += 1
            offset = 0.0   # the top punch was redefined at the reference gap
    deck.add("final", [f"write_restart {deckmod.FINAL_RESTART}"])
    deck.add("end", deckmod.end_lines())
    return deck


def build(scene: Scene, out: str | os.PathLike, wad: Wad | None = None) -> BuildResult:
    """Generate the wad (or take ``wad``, e.g. hand-made fibres) and write every input of
    the run into ``out``. A given wad must fit the scene's box side and bead spacing."""
    out = Path(out)
    (out / deckmod.FRAMES_DIR).mkdir(parents=True, exist_ok=True)
    g = scene.generation
    if scene.protocol.reference == "relaxed" and scene.model.representation != "bpm":
        raise InputError("reference = 'relaxed' needs representation = 'bpm': only bpm bonds "
                         "take their rest shape from the data file they are re-read from")
    if wad is None:
        wad = generate_wad(g)
    elif not (np.isclose(wad.box[0], g.box_side) and np.isclose(wad.box[1], g.box_side)
              and np.isclose(wad.bead_spacing, g.bead_spacing)):
        raise InputError(f"the wad's box {wad.box[:2].tolist()} and bead spacing "
                         f"{wad.bead_spacing:g} must match box_side {g.box_side:g} and "
                         f"bead_spacing {g.bead_spacing:g}")
    coeffs = calibrate(g.bead_spacing, scene.model)
    side = float(wad.box[0])
    top_start = float(wad.positions[:, 2].max()) + 0.5 + PUNCH_CLEARANCE
    total_length = wad.total_length
    frames = schedule(total_length, side, top_start, g.reference_density, scene.protocol,
                      coeffs.timestep)
    wad.save(out / WAD_FILE)
    # The box starts at the origin: MDAnalysis shifts dump coordinates by the box origin.
    write_data(out / DATA_FILE, wad, coeffs, box_lo=[0.0, 0.0, 0.0],
               box_hi=[side, side, top_start + 1.0],
               allow_inexact=scene.model.allow_inexact)
    deck = compression_deck(scene, coeffs, side, top_start, total_length, frames)
    deck.write(out / DECK_FILE)
    atomic_write_text(out / SCENE_FILE, scene.to_toml())
    rate = ATOM_STEPS_PER_S[coeffs.representation]
    result = BuildResult(out=out, n_fibres=wad.n_fibres, n_beads=wad.n_beads,
                         box=(side, side, top_start), reference_density=g.reference_density,
                         start_density=total_length / (side * side * top_start),
                         top_start=top_start, frames=frames, total_steps=deck.total_steps,
                         estimated_wall_s=deck.total_steps * wad.n_beads / rate,
                         estimated_memory_mib=wad.n_beads * BYTES_PER_BEAD / 2**20 + 50)
    info = {**{k: v for k, v in asdict(result).items() if k not in ("out", "frames")},
            "frames": [asdict(f) for f in frames], "total_length": total_length,
            "n_records": len(frames) + (scene.protocol.reference == "relaxed"),
            "timestep": coeffs.timestep, "coefficients": coeffs.to_dict()}
    atomic_write_text(out / BUILD_FILE, json.dumps(info, indent=1))
    return result
