"""The compression protocol as LAMMPS commands: frames, holds that settle, checkpoints,
the relaxed reference, and the deck that resumes a killed run.

Pure Python: :func:`compression_deck` turns the frame schedule (:mod:`.parameters`) into a
:class:`~wadsim.lammps.deck.Deck` built from the generic blocks of
:mod:`wadsim.lammps.deck` (model, thermo, guards, interruptible runs) and the protocol's own
blocks below (punches, damping, frames, records, checkpoints, rest-shape resets, energy
guards). Every name of a file the deck writes in its run folder is defined here (the
run folder layer, :mod:`wadsim.rundir`, joins them to a folder).

Contract between the deck and the run folder (paths relative to it):

``FRAMES_FILE``
    One row per recorded frame, columns :data:`FRAME_COLUMNS` (full precision).
``FRAMES_DIR``/``atoms.NNNN.dump``, ``contacts.NNNN.dump``
    The snapshots of frame NNNN (:func:`record_lines`).
``CHECKPOINT``
    The restart of the newest recorded frame; every frame starts over from its
    predecessor's, so a run resumed from one repeats the uninterrupted run exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..errors import InputError
from ..lammps import deck as deckmod
from ..lammps.dumps import PAIR_COLUMNS
from ..model.hertz import wall_stiffness
from .parameters import Frame, ProtocolParameters

#: Variable holding the top punch's work before the current setup: the punch-work fix
#: starts from zero at each setup, and ``clear`` keeps variables, so each setup adds the
#: last one's work to it (:func:`carry_work_lines`).
WORK_BEFORE = "wadsim_work_before"
#: A sound run never has more energy than the punch put in; the guards allow twice that,
#: far above the integrator's own energy error (`wadsim verify`: drift ~1e-7 of the
#: energy of an undamped vibration) and the rectangle rule of the work sum.
ENERGY_MARGIN = 2.0


#: The data file every run starts from, written by the build.
DATA_FILE = "wad.data"
FRAMES_FILE = "frames.dat"
FRAMES_DIR = "frames"
REFERENCE_RESTART = "reference.restart"
FINAL_RESTART = "final.restart"
#: Columns of FRAMES_FILE, one row per recorded frame.
#: Names as in every wadsim table, units in the names: h the punch gap, S the nominal
#: stress of each punch, t in τ = d·√(ρ_f/E_f), energies in E_f·d³; ``work_over_Efd3`` is
#: the top punch's work since the previous frame's checkpoint, ``settled`` the hold's test.
FRAME_COLUMNS = ("frame", "stage_code", "step", "t_over_tau", "h_over_d", "rho_d2",
                 "S_top_over_Ef", "S_bottom_over_Ef", "ke_over_Efd3", "work_over_Efd3",
                 "settled")
#: Thermo columns a compression adds to the deck's base columns (same names as above).
THERMO_COLUMNS = {"h_over_d": "v_gap", "rho_d2": "v_rho_d2", "S_top_over_Ef": "v_s_top",
                  "S_bottom_over_Ef": "v_s_bottom"}
#: Steps a hold lasts at least, so that the settle test does not fire on the transient
#: pause of kinetic energy just after the punch stops.
MIN_HOLD_STEPS = 200
STAGE_CODES = {"compaction": 0, "reference": 1, "compression": 2, "relaxed": 3}
RELAX_DATA = "relaxed.data"
#: Checkpoint of frame k, written after the frame is recorded; a run resumes from the
#: newest one (see :func:`checkpoint_lines`).
CHECKPOINT = "checkpoint.{:04d}.restart"
_CHECKPOINT_TMP = "checkpoint.tmp.restart"


def punch_lines(coeffs, side: float, top_start: float, total_length: float) -> list[str]:
    """Lateral walls at x, y = 0, L; a fixed bottom punch at z = 0 and a top punch that
    starts at ``top_start`` and moves by ``v_top_dz`` (redefined by each ramp); template
    ``punches.in``.

    Both punches are ``fix wall/gran/region`` with ``contacts``, whose per-atom array holds
    the force each bead feels from the wall (column 4: f_z); summed, the force on the wall
    is minus that. S = compressive force / L² (nominal stress, initial = lateral area).
    """
    return deckmod.template_lines("punches", wall_contact=deckmod.wall_contact(coeffs),
                                  side=float(side),
                          top_start=float(top_start), total_length=float(total_length),
                          area=float(side * side))


def damping_lines(gamma: float, drag: float) -> list[str]:
    """Cundall damping removes a fraction γ of each force component that accelerates a
    bead, so it vanishes at equilibrium and adds no drag to the punch forces; a weak
    viscous drag ``drag`` (force per velocity) stops beads that feel no force. Both come
    after the wall fixes so that wall forces are damped too."""
    lines = [f"fix wadsim_drag all viscous {drag:.17g}"] if drag > 0 else []
    if gamma > 0:
        lines.append(f"fix wadsim_damping all damping/cundall {gamma:.17g} {gamma:.17g}")
    return lines


def snapshot_lines(header: bool = True) -> list[str]:
    """Computes for the per-contact dump: bead pairs within the pair cutoff, with their
    distance and force (``compute pair/local``) and atom IDs (``property/local``), and the
    header of the frames table. The ``FRAMES_DIR`` folder must exist (the build makes it)."""
    lines = ["compute wadsim_pairs all pair/local dist fx fy fz",
             "compute wadsim_pair_ids all property/local patom1 patom2"]
    if header:
        lines.append(f'print "# {" ".join(FRAME_COLUMNS)}" file {FRAMES_FILE} screen no')
    return lines


def reset_lines() -> list[str]:
    """Write the current state as a data file and start over from it: bpm bonds take their
    rest length and orientation from the data file they are read from, so every fibre's
    current shape becomes stress-free (step and time are carried over)."""
    return [
        f"write_data {RELAX_DATA} nocoeff",
        "variable reset_step equal $(step)",
        "variable reset_time equal $(time)",
        *carry_work_lines(),
        "clear",
    ]


def record_lines(k: int, code: int) -> list[str]:
    """Append frame ``k`` to the frames table and write its atom and contact snapshots."""
    row = " ".join([str(k), str(code), "$(step)", "$(time:%.17g)", "$(v_gap:%.17g)",
                    "$(v_rho_d2:%.17g)", "$(v_s_top:%.17g)", "$(v_s_bottom:%.17g)",
                    "$(ke:%.17g)", "$(v_work:%.17g)", "$(v_settled)"])
    return [
        f'print "{row}" append {FRAMES_FILE} screen no',
        f"write_dump all custom {FRAMES_DIR}/atoms.{k:04d}.dump id mol type x y z radius "
        "modify sort id format float %.17g",
        f"write_dump all local {FRAMES_DIR}/contacts.{k:04d}.dump c_wadsim_pair_ids[1] "
        "c_wadsim_pair_ids[2] c_wadsim_pairs[1] c_wadsim_pairs[2] c_wadsim_pairs[3] "
        "c_wadsim_pairs[4] modify format float %.17g "
        + " ".join(f"colname {n} {name}" for n, name in enumerate(PAIR_COLUMNS, start=1)),
    ]


def checkpoint_lines(k: int) -> list[str]:
    """Write the checkpoint of frame ``k`` under a temporary name and rename it, so a run
    killed at any moment leaves only complete checkpoints; then drop frame k − 1's.
    (``shell mv``/``rm`` run on MPI rank 0 only.)"""
    lines = [f"write_restart {_CHECKPOINT_TMP}",
             f"shell mv {_CHECKPOINT_TMP} {CHECKPOINT.format(k)}"]
    if k > 0:
        lines.append(f"shell rm {CHECKPOINT.format(k - 1)}")
    return lines


def settle_lines(steps: int, force_tolerance: float, ke_tolerance: float) -> list[str]:
    """Hold for at most ``steps``, ending early once settled: punch forces agree within
    ``force_tolerance`` and kinetic energy ≤ ``ke_tolerance`` × F·h (punch force times
    gap, which exceeds the stored energy ∫F dh by a factor of order n − 1 for S ∼ ρ^n)."""
    hold_min = min(MIN_HOLD_STEPS, steps)
    return [
        *deckmod.run_lines(hold_min),
        "variable settled equal "
        f'"(abs(v_s_top - v_s_bottom) <= {force_tolerance:.17g}*abs(v_s_top) + 1e-12) && '
        f'(ke <= {ke_tolerance:.17g}*abs(c_wadsim_top_fz)*v_gap)"',
        "fix wadsim_settle all halt 100 v_settled > 0 error continue message no",
        *deckmod.run_lines(steps - hold_min),
        "unfix wadsim_settle",
    ]


def frame_lines(frame, speed: float, force_tolerance: float,
                ke_tolerance: float) -> list[str]:
    """Move the top punch down by ``frame.ramp_distance`` at ``speed`` (each frame's setup
    defines the punch at the previous frame's gap); hold it until the frame settles
    (punch forces agree within ``force_tolerance``, kinetic energy below ``ke_tolerance``
    × F·h) or for ``frame.hold_steps``; then record the frame (row, atoms, contacts)."""
    distance = f"{frame.ramp_distance:.17g}"
    return [
        "variable ramp_t0 equal $(time)",
        f"variable ramp_travel equal {speed:.17g}*(time-v_ramp_t0)",
        f'variable top_dz equal "-ternary(v_ramp_travel < {distance}, v_ramp_travel, '
        f'{distance})"',
        f'variable punch_speed equal "ternary(v_ramp_travel < {distance}, {speed:.17g}, 0)"',
        *deckmod.run_lines(frame.ramp_steps),
        *settle_lines(frame.hold_steps, force_tolerance, ke_tolerance),
        *record_lines(frame.index, STAGE_CODES[frame.stage]),
    ]


# -- energy guards ------------------------------------------------------------------------


def carry_work_lines(work_before: float | None = None) -> list[str]:
    """Before a ``clear``: add the current setup's punch work to :data:`WORK_BEFORE`; or,
    with ``work_before``, set it (a run's start: 0; a resumed run: the frames table's sum)."""
    if work_before is not None:
        return [f"variable {WORK_BEFORE} equal {float(work_before):.17g}"]
    return [f"variable {WORK_BEFORE} equal $(v_{WORK_BEFORE}+v_work:%.17g)"]


def energy_guard_lines(wall_stiffness: float, energy_floor: float,
                       every: int = deckmod.OVERLAP_EVERY) -> list[str]:
    """Stop the run with an error when it has more energy than the top punch put in.

    Nothing else does work on the wad (the bottom punch and the lateral walls are fixed;
    damping and drag only remove energy) and a generated wad starts at rest without
    overlaps, so kinetic plus stored energy can never exceed the punch work
    W = :data:`WORK_BEFORE` + ``v_work``: energy from elsewhere is a numerical blow-up.
    Two checks, every ``every`` steps, with :data:`ENERGY_MARGIN` on W plus
    ``energy_floor`` (for a wad that starts with tiny contacts):

    - kinetic energy ≤ margin·W + floor;
    - each punch's force F = Σ F_i ≤ n^{2/5}·k^{2/5}·(5U/2)^{3/5} with U = margin·W +
      floor, n the beads touching it and k = ``wall_stiffness`` (F_i = k·δ_i^{3/2}). A
      Hertz contact stores U_i = (2/5)·k^{-2/3}·F_i^{5/3}, and by Hölder's inequality n
      contacts storing U in all press with at most that force: a punch-force jump that
      the work done cannot pay for.

    Both bounds hold for any sound trajectory however far from equilibrium; they catch
    runs that create energy, not runs that are merely too fast (the settle test measures
    those).
    """
    budget = f"({ENERGY_MARGIN:.17g}*(v_{WORK_BEFORE}+v_work)+{energy_floor:.17g})"
    factor = f"{wall_stiffness:.17g}^0.4*(2.5*{budget})^0.6"
    return [
        f"variable wadsim_energy_excess equal \"ke > {budget}\"",
        f"fix {deckmod.ENERGY_FIX} all halt {every} v_wadsim_energy_excess > 0 "
        "error hard message yes",
        "compute wadsim_top_n all reduce sum f_wadsim_top[1]",
        "compute wadsim_bottom_n all reduce sum f_wadsim_bottom[1]",
        "variable wadsim_punch_excess equal "
        f"\"(abs(c_wadsim_top_fz) > c_wadsim_top_n^0.4*{factor}) || "
        f"(abs(c_wadsim_bottom_fz) > c_wadsim_bottom_n^0.4*{factor})\"",
        f"fix {deckmod.PUNCH_FORCE_FIX} all halt {every} v_wadsim_punch_excess > 0 "
        "error hard message yes",
    ]


# -- the whole deck -------------------------------------------------------------------------


def _setup_blocks(protocol: ProtocolParameters, coeffs, side: float, top_start: float,
                  total_length: float, *, energy_floor: float, data_file: str | None = None,
                  restart_file: str | None = None,
                  first: bool = False) -> list[tuple[str, list[str], str]]:
    """Everything a run needs before its first step, from the data file (``first``: the
    run's start; otherwise a rest-shape reset, which keeps step and time) or from a
    checkpoint (``restart_file``, which holds step and time). Only the first setup starts
    the thermo and frames files; the others append to them. ``energy_floor``: the energy
    the wad starts with (:func:`initial_energy`) plus a small allowance."""
    p = protocol
    carry = ["reset_timestep ${reset_step} time ${reset_time}"] \
        if data_file is not None and not first else []
    return [
        ("model", deckmod.model_lines(coeffs, data_file, restart_file=restart_file) + carry,
         "fibres as calibrated bead chains (wadsim.model.calibration)"),
        ("walls and punches", punch_lines(coeffs, side, top_start, total_length), ""),
        ("damping", damping_lines(
            p.damping, coeffs.bead_mass / p.drag_time if p.drag_time else 0.0), ""),
        ("integrator", deckmod.integrator_lines(coeffs), ""),
        ("snapshots", snapshot_lines(header=first), ""),
        ("output", deckmod.thermo_lines(
            p.thermo_every, THERMO_COLUMNS, append=not first), ""),
        ("guards", deckmod.guard_lines(min(p.thermo_every, 100)) + _overlap_guard(coeffs)
         + energy_guard_lines(wall_stiffness(coeffs), energy_floor), ""),
    ]


def _overlap_guard(coeffs) -> list[str]:
    limit = deckmod.max_overlap(coeffs.bead_spacing)
    return deckmod.overlap_guard_lines(limit, deckmod.overlap_force_limit(coeffs, limit))


@dataclass
class _Unit:
    """The commands that take a run from checkpoint ``index − 1`` (or from the data
    file, for ``index`` 0) to recording frame ``index`` and writing its checkpoint."""

    index: int
    blocks: list[tuple[str, list[str], str]]
    steps: int


def _units(protocol: ProtocolParameters, coeffs, side: float, top_start: float,
           total_length: float, frames: list[Frame], energy_floor: float, first: int = 0,
           work_before: float = 0.0) -> list[_Unit]:
    """The deck's units; unit ``first`` starts a fresh LAMMPS, whose energy account is
    set to ``work_before`` (the others carry the previous setup's punch work)."""
    p = protocol
    relax_hold = p.hold_steps("reference", coeffs.timestep)
    units: list[_Unit] = []

    def start(k: int, gap: float) -> list[tuple[str, list[str], str]]:
        account = carry_work_lines(work_before if k == first else None)
        if k == 0:
            return [("energy account", account, "")] + _setup_blocks(
                protocol, coeffs, side, gap, total_length, energy_floor=energy_floor,
                data_file=DATA_FILE, first=True)
        return [("reload", account + ["clear"],
                 f"start over from the checkpoint of frame {k - 1}")] + \
            _setup_blocks(protocol, coeffs, side, gap, total_length, energy_floor=energy_floor,
                          restart_file=CHECKPOINT.format(k - 1))

    gap = top_start
    for frame in frames:
        k = len(units)
        frame = replace(frame, index=k)
        blocks = start(k, gap)
        # The top punch is defined at the previous frame's gap and moves from there.
        blocks.append((f"{frame.stage}, rho_d2 {frame.density:.4g}", frame_lines(
            frame, p.punch_speed, p.force_tolerance, p.ke_tolerance), ""))
        if frame.stage == "reference":
            blocks.append(("reference restart",
                           [f"write_restart {REFERENCE_RESTART}"], ""))
        blocks.append(("checkpoint", checkpoint_lines(k), ""))
        units.append(_Unit(k, blocks, frame.ramp_steps + frame.hold_steps))
        gap = frame.gap
        if frame.stage != "reference" or p.reference != "relaxed":
            continue
        k = len(units)
        blocks = start(k, gap)
        for it in range(p.relax_iterations):
            blocks.append((f"rest-shape reset {it + 1}", reset_lines(), ""))
            blocks += [(f"{name} (reset {it + 1})", lines, why) for name, lines, why in
                       _setup_blocks(protocol, coeffs, side, gap, total_length,
                                     energy_floor=energy_floor, data_file=RELAX_DATA)]
            blocks.append((f"relax {it + 1}", settle_lines(
                relax_hold, p.force_tolerance, p.ke_tolerance), ""))
        blocks.append(("relaxed reference", record_lines(
            k, STAGE_CODES["relaxed"]), ""))
        blocks.append(("checkpoint", checkpoint_lines(k), ""))
        units.append(_Unit(k, blocks, p.relax_iterations * relax_hold))
    return units


def compression_deck(protocol: ProtocolParameters, coeffs, side: float, top_start: float,
                     total_length: float, frames: list[Frame], *, energy_floor: float,
                     resume_after: int | None = None,
                     work_before: float = 0.0) -> deckmod.Deck:
    """The deck of a compression run (see :mod:`wadsim.protocol.parameters`), or with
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
    p = protocol
    first = 0 if resume_after is None else resume_after + 1
    units = _units(protocol, coeffs, side, top_start, total_length, frames, energy_floor,
                   first, work_before)
    if not 0 <= first <= len(units):
        raise InputError(f"resume_after must be a recorded frame, 0..{len(units) - 1}, "
                         f"got {resume_after}")
    rho0 = next(f.density for f in frames if f.stage == "reference")
    title = f"wadsim compression: {p.reference} reference, rho0 {rho0:g}"
    if resume_after is not None:
        title += f"; resumed after frame {resume_after}"
    deck = deckmod.Deck(title)
    for unit in units[first:]:
        for name, lines, why in unit.blocks:
            deck.add(f"{name} (frame {unit.index})", lines, why)
        deck.total_steps += unit.steps
    deck.add("final", [f"write_restart {FINAL_RESTART}"])
    deck.add("end", deckmod.end_lines())
    return deck
