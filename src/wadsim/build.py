"""``wadsim build``: a scene → the files of a compression run in one folder.

OUT/scene.toml   the fully resolved scene
OUT/wad.npz      the generated wad (``Wad.load``)
OUT/wad.data     LAMMPS data file
OUT/in.wad       LAMMPS deck: ``cd OUT && lmp -in in.wad`` (or under ``mpiexec``)
OUT/build.json   summary and frame schedule (read by ``wadsim run`` and the analysis)
OUT/frames/      per-frame snapshots, written by the run
OUT/in.resume    written by ``wadsim run`` to resume a killed run from its checkpoint
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np


from . import deck as deckmod
from .contacts import ContactLaw, near_pairs
from .datafile import write_data
from .errors import InputError
from .fileio import atomic_write_text
from .generate import generate_wad
from .model import calibrate, hertz_force
from .protocol import PUNCH_CLEARANCE, Frame, schedule
from .scene import Scene
from .wad import Wad

DECK_FILE = "in.wad"
#: The rest of a killed run's deck, from its newest checkpoint (written by ``wadsim run``).
RESUME_DECK_FILE = "in.resume"
DATA_FILE = "wad.data"
WAD_FILE = "wad.npz"
SCENE_FILE = "scene.toml"
BUILD_FILE = "build.json"
#: Throughput on the project's 2-core machine, one MPI rank, whole compression runs: bpm
#: 2.4-2.9 M atom-steps/s at 10k-200k beads (scripts/bench_throughput.py), 3.4-3.8 M at
#: 1.7k beads (scripts/bench_accuracy.py), where angle chains ran 2.6x faster. Used only
#: for the time estimate.
ATOM_STEPS_PER_S = {"bpm": 3.0e6, "angle": 7.5e6}
#: Fraction of the hold steps a run takes on average (holds end once the frame settles):
#: 0.41-0.78 over the smoke preset and the nine runs of the README's reduced study.
HOLD_FRACTION = 0.6
#: LAMMPS memory per bead (bpm/sphere, neighbour lists, wall-contact arrays), measured by
#: scripts/bench_throughput.py: 284 MiB at 50k beads, 1096 MiB at 200k (one rank).
BYTES_PER_BEAD = 5700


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
    total_steps: int             # every hold to its end
    expected_steps: int          # holds taking HOLD_FRACTION of their steps
    estimated_wall_s: float      # of expected_steps, one core here
    max_wall_s: float            # of total_steps
    estimated_memory_mib: float

    def summary(self) -> str:
        def when(h: float) -> str:
            return f"{h:.0f} s" if h < 120 else f"{h / 60:.0f} min" if h < 7200 else \
                f"{h / 3600:.1f} h"

        return (f"{self.n_fibres} fibres, {self.n_beads} beads, box "
                f"{self.box[0]:.4g} x {self.box[1]:.4g} x {self.box[2]:.4g} d; "
                f"rho·d² {self.start_density:.4g} -> rho0 {self.reference_density:.4g} -> "
                f"{self.frames[-1].density:.4g} in {len(self.frames)} frames; "
                f"~{self.expected_steps} steps, about {when(self.estimated_wall_s)} on one "
                f"core here if holds last {HOLD_FRACTION:.0%} of their length as in wads "
                f"(at most {self.total_steps} steps, {when(self.max_wall_s)}, if no hold "
                f"ends early), ~{self.estimated_memory_mib:.0f} MiB")


def expected_steps(frames: list[Frame], total_steps: int) -> int:
    """Steps a run is expected to take: every ramp, and :data:`HOLD_FRACTION` of the hold
    steps (``total_steps`` minus the ramps: frame holds and relaxation holds)."""
    ramps = sum(f.ramp_steps for f in frames)
    return int(round(ramps + HOLD_FRACTION * (total_steps - ramps)))


def _setup_blocks(scene: Scene, coeffs, side: float, top_start: float, total_length: float,
                  *, energy_floor: float, data_file: str | None = None,
                  restart_file: str | None = None,
                  first: bool = False) -> list[tuple[str, list[str], str]]:
    """Everything a run needs before its first step, from the data file (``first``: the
    run's start; otherwise a rest-shape reset, which keeps step and time) or from a
    checkpoint (``restart_file``, which holds step and time). Only the first setup starts
    the thermo and frames files; the others append to them. ``energy_floor``: the energy
    the wad starts with (:func:`initial_energy`) plus a small allowance."""
    p = scene.protocol
    carry = ["reset_timestep ${reset_step} time ${reset_time}"] \
        if data_file is not None and not first else []
    return [
        ("model", deckmod.model_lines(coeffs, data_file, restart_file=restart_file) + carry,
         "fibres as calibrated bead chains (wadsim.model)"),
        ("walls and punches", deckmod.punch_lines(coeffs, side, top_start, total_length), ""),
        ("damping", deckmod.damping_lines(
            p.damping, coeffs.bead_mass / p.drag_time if p.drag_time else 0.0), ""),
        ("integrator", deckmod.integrator_lines(coeffs), ""),
        ("snapshots", deckmod.snapshot_lines(header=first), ""),
        ("output", deckmod.thermo_lines(
            p.thermo_every, {"gap": "v_gap", "rho_d2": "v_rho_d2", "s_top": "v_s_top",
                             "s_bottom": "v_s_bottom"}, append=not first), ""),
        ("guards", deckmod.guard_lines(min(p.thermo_every, 100)) + _overlap_guard(coeffs)
         + deckmod.energy_guard_lines(_wall_stiffness(coeffs), energy_floor), ""),
    ]


def _overlap_guard(coeffs) -> list[str]:
    limit = deckmod.max_overlap(coeffs.bead_spacing)
    return deckmod.overlap_guard_lines(limit, deckmod.overlap_force_limit(coeffs, limit))


def _wall_stiffness(coeffs) -> float:
    """k of a bead–wall Hertz contact, F = k·δ^{3/2} (R = d/2, the wall modulus)."""
    return hertz_force(1.0, 0.5, coeffs.wall_modulus, coeffs.poisson_ratio)


#: Overlap [d] of the bead–wall contact whose energy the energy guards allow on top of the
#: wad's initial energy: far below any contact the analysis resolves, far above roundoff.
_ENERGY_ALLOWANCE_OVERLAP = 1e-3


def initial_energy(wad: Wad, coeffs) -> float:
    """Hertz energy U = (2/5)·F·δ of the wad's contacts before the run [E_f·d³]: bead
    pairs (model exclusions as in :mod:`wadsim.contacts`) and beads against the lateral
    walls and the bottom punch. A generated wad has none; a hand-made one may."""
    law = ContactLaw(coeffs.contact_modulus, coeffs.poisson_ratio)
    pairs, is_contact = near_pairs(wad.positions, wad.fibre_id, wad.contour,
                                   wad.bead_spacing)
    overlap = 1.0 - pairs.distance[is_contact]
    energy = float(np.sum(0.4 * law.magnitude(pairs.distance[is_contact]) * overlap))
    x, y, z = wad.positions.T
    side = float(wad.box[0])
    wall_gap = np.concatenate([x, side - x, y, side - y, z])
    wall_overlap = np.clip(0.5 - wall_gap, 0.0, None)
    return energy + float(np.sum(0.4 * _wall_stiffness(coeffs) * wall_overlap**2.5))


@dataclass
class _Unit:
    """The commands that take a run from checkpoint ``index − 1`` (or from the data
    file, for ``index`` 0) to recording frame ``index`` and writing its checkpoint."""

    index: int
    blocks: list[tuple[str, list[str], str]]
    steps: int


def _units(scene: Scene, coeffs, side: float, top_start: float, total_length: float,
           frames: list[Frame], energy_floor: float, first: int = 0,
           work_before: float = 0.0) -> list[_Unit]:
    """The deck's units; unit ``first`` starts a fresh LAMMPS, whose energy account is
    set to ``work_before`` (the others carry the previous setup's punch work)."""
    p = scene.protocol
    relax_hold = p.hold_steps("reference", coeffs.timestep)
    units: list[_Unit] = []

    def start(k: int, gap: float) -> list[tuple[str, list[str], str]]:
        account = deckmod.carry_work_lines(work_before if k == first else None)
        if k == 0:
            return [("energy account", account, "")] + _setup_blocks(
                scene, coeffs, side, gap, total_length, energy_floor=energy_floor,
                data_file=DATA_FILE, first=True)
        return [("reload", account + ["clear"],
                 f"start over from the checkpoint of frame {k - 1}")] + \
            _setup_blocks(scene, coeffs, side, gap, total_length, energy_floor=energy_floor,
                          restart_file=deckmod.CHECKPOINT.format(k - 1))

    gap = top_start
    for frame in frames:
        k = len(units)
        frame = replace(frame, index=k)
        blocks = start(k, gap)
        # The top punch is defined at the previous frame's gap and moves from there.
        blocks.append((f"{frame.stage}, rho_d2 {frame.density:.4g}", deckmod.frame_lines(
            frame, p.punch_speed, p.force_tolerance, p.ke_tolerance), ""))
        if frame.stage == "reference":
            blocks.append(("reference restart",
                           [f"write_restart {deckmod.REFERENCE_RESTART}"], ""))
        blocks.append(("checkpoint", deckmod.checkpoint_lines(k), ""))
        units.append(_Unit(k, blocks, frame.ramp_steps + frame.hold_steps))
        gap = frame.gap
        if frame.stage != "reference" or p.reference != "relaxed":
            continue
        k = len(units)
        blocks = start(k, gap)
        for it in range(p.relax_iterations):
            blocks.append((f"rest-shape reset {it + 1}", deckmod.reset_lines(), ""))
            blocks += [(f"{name} (reset {it + 1})", lines, why) for name, lines, why in
                       _setup_blocks(scene, coeffs, side, gap, total_length,
                                     energy_floor=energy_floor, data_file=deckmod.RELAX_DATA)]
            blocks.append((f"relax {it + 1}", deckmod.settle_lines(
                relax_hold, p.force_tolerance, p.ke_tolerance), ""))
        blocks.append(("relaxed reference", deckmod.record_lines(
            k, deckmod.STAGE_CODES["relaxed"]), ""))
        blocks.append(("checkpoint", deckmod.checkpoint_lines(k), ""))
        units.append(_Unit(k, blocks, p.relax_iterations * relax_hold))
    return units


def compression_deck(scene: Scene, coeffs, side: float, top_start: float,
                     total_length: float, frames: list[Frame], *, energy_floor: float,
                     resume_after: int | None = None,
                     work_before: float = 0.0) -> deckmod.Deck:
    """The deck of a compression run (see :mod:`wadsim.protocol`), or with
    ``resume_after`` = k the rest of it from frame k's checkpoint (``work_before``: the
    top punch's work up to there, for the energy guards).

    Each frame is recorded and checkpointed; every later frame starts over from that
    checkpoint (``clear``, ``read_restart``, setup), so a resumed run repeats exactly what
    the uninterrupted one does. For a ``relaxed`` reference, the state at ρ0 is reset
    ``relax_iterations`` times: the data file it is written to and re-read from makes
    every fibre's current shape its rest shape, and a hold lets the contacts, which still
    press, push the fibres apart; each reset removes the bending energy that hold stored.
    Then a frame at ρ0 is recorded (stage ``relaxed``) and compression goes on from there.
    """
    p = scene.protocol
    first = 0 if resume_after is None else resume_after + 1
    units = _units(scene, coeffs, side, top_start, total_length, frames, energy_floor,
                   first, work_before)
    if not 0 <= first <= len(units):
        raise InputError(f"resume_after must be a recorded frame, 0..{len(units) - 1}, "
                         f"got {resume_after}")
    title = f"wadsim compression: {p.reference} reference, " \
        f"rho0 {scene.generation.reference_density:g}"
    if resume_after is not None:
        title += f"; resumed after frame {resume_after}"
    deck = deckmod.Deck(title)
    for unit in units[first:]:
        for name, lines, why in unit.blocks:
            deck.add(f"{name} (frame {unit.index})", lines, why)
        deck.total_steps += unit.steps
    deck.add("final", [f"write_restart {deckmod.FINAL_RESTART}"])
    deck.add("end", deckmod.end_lines())
    return deck


def _physical_memory_bytes() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def _check_memory(n_beads: float) -> None:
    """Refuse a scene whose run would not fit this machine's memory (estimate: LAMMPS'
    per-bead memory plus the generator's and the analysis', ~3 KB per bead)."""
    need = n_beads * (BYTES_PER_BEAD + 1000) + 200 * 2**20
    have = _physical_memory_bytes()
    if have is not None and need > 0.8 * have:
        raise InputError(f"the scene has ~{n_beads:.3g} beads and needs ~{need / 2**30:.3g} "
                         f"GiB, more than 80 % of this machine's {have / 2**30:.3g} GiB: "
                         "lower total_length or raise bead_spacing (or build on a larger "
                         "machine)")


def build(scene: Scene, out: str | os.PathLike, wad: Wad | None = None) -> BuildResult:
    """Generate the wad (or take ``wad``, e.g. hand-made fibres) and write every input of
    the run into ``out``. A given wad must fit the scene's box side and bead spacing."""
    out = Path(out)
    g = scene.generation
    if scene.protocol.reference == "relaxed" and scene.model.representation != "bpm":
        raise InputError("reference = 'relaxed' needs representation = 'bpm': only bpm bonds "
                         "take their rest shape from the data file they are re-read from")
    _check_memory(g.total_length / g.bead_spacing)
    if wad is None:
        wad = generate_wad(g)
    elif not (np.isclose(wad.box[0], g.box_side) and np.isclose(wad.box[1], g.box_side)
              and np.isclose(wad.bead_spacing, g.bead_spacing)):
        raise InputError(f"the wad's box {wad.box[:2].tolist()} and bead spacing "
                         f"{wad.bead_spacing:g} must match box_side {g.box_side:g} and "
                         f"bead_spacing {g.bead_spacing:g}")
    coeffs = calibrate(g.bead_spacing, scene.model)
    (out / deckmod.FRAMES_DIR).mkdir(parents=True, exist_ok=True)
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
    energy_floor = initial_energy(wad, coeffs) + 0.4 * _wall_stiffness(coeffs) * \
        _ENERGY_ALLOWANCE_OVERLAP**2.5
    deck = compression_deck(scene, coeffs, side, top_start, total_length, frames,
                            energy_floor=energy_floor)
    deck.write(out / DECK_FILE)
    atomic_write_text(out / SCENE_FILE, scene.to_toml())
    rate = ATOM_STEPS_PER_S[coeffs.representation]
    expected = expected_steps(frames, deck.total_steps)
    result = BuildResult(out=out, n_fibres=wad.n_fibres, n_beads=wad.n_beads,
                         box=(side, side, top_start), reference_density=g.reference_density,
                         start_density=total_length / (side * side * top_start),
                         top_start=top_start, frames=frames, total_steps=deck.total_steps,
                         expected_steps=expected,
                         estimated_wall_s=expected * wad.n_beads / rate,
                         max_wall_s=deck.total_steps * wad.n_beads / rate,
                         estimated_memory_mib=wad.n_beads * BYTES_PER_BEAD / 2**20 + 50)
    info = {**{k: v for k, v in asdict(result).items() if k not in ("out", "frames")},
            "frames": [asdict(f) for f in frames], "total_length": total_length,
            "n_records": len(frames) + (scene.protocol.reference == "relaxed"),
            "timestep": coeffs.timestep, "coefficients": coeffs.to_dict(),
            "energy_floor": energy_floor}
    atomic_write_text(out / BUILD_FILE, json.dumps(info, indent=1))
    return result


def write_resume_deck(out: str | os.PathLike, after: int,
                      work_before: float) -> tuple[Path, int]:
    """Write ``OUT/in.resume``, the deck of ``out`` from frame ``after``'s checkpoint on
    (the scene and frames are read back from the build; ``work_before``: the punch work
    of frames 0..after); returns it and its steps."""
    out = Path(out)
    try:
        info = json.loads((out / BUILD_FILE).read_text())
        scene = Scene.load(out / SCENE_FILE)
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read the build in {out}: {exc}") from exc
    coeffs = calibrate(scene.generation.bead_spacing, scene.model)
    frames = [Frame(**f) for f in info["frames"]]
    deck = compression_deck(scene, coeffs, float(info["box"][0]), float(info["top_start"]),
                            float(info["total_length"]), frames,
                            energy_floor=float(info["energy_floor"]), resume_after=after,
                            work_before=work_before)
    return deck.write(out / RESUME_DECK_FILE), deck.total_steps
