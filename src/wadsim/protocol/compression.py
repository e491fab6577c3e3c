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
``RESETS_FILE``
    ``relaxed`` references: one row per rest-shape reset, columns :data:`RESET_COLUMNS`.
``CHECKPOINT``
    The restart of the newest recorded frame; every frame starts over from its
    predecessor's, so a run resumed from one repeats the uninterrupted run exactly.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

from ..errors import InputError
from .. import layout
from ..lammps import deck as deckmod
from ..lammps.dumps import PAIR_COLUMNS, TANGENTIAL_COLUMNS
from ..model.beamtheory import critical_damping_time
from ..model.calibration import bead_moment_of_inertia
from ..model.hertz import BEAD_PAIR_RADIUS, hertz_stiffness, wall_stiffness
from .parameters import WAVE_MODULUS_OVER_STRESS, Frame, ProtocolParameters

#: Variable holding the top punch's work before the current setup: the punch-work fix
#: starts from zero at each setup, and ``clear`` keeps variables, so each setup adds the
#: last one's work to it (:func:`carry_work_lines`).
WORK_BEFORE = "wadsim_work_before"
#: A sound run never has more energy than the punch put in; the guards allow twice that,
#: far above the integrator's own energy error (`wadsim verify`: drift ~1e-7 of the
#: energy of an undamped vibration) and the rectangle rule of the work sum.
ENERGY_MARGIN = 2.0


#: The data file every run starts from, written by the build.
DATA_FILE = layout.DATA.name
FRAMES_FILE = layout.FRAMES_RAW.name
FRAMES_DIR = layout.FRAMES_DIR.name
REFERENCE_RESTART = layout.REFERENCE_RESTART.name
FINAL_RESTART = layout.FINAL_RESTART.name
#: Columns of the atom snapshots; with ``dump_forces`` also FORCE_COLUMNS [E_f·d²].
ATOM_COLUMNS = ("id", "mol", "type", "x", "y", "z", "radius")
FORCE_COLUMNS = ("fx", "fy", "fz")
#: The dump header's boundary flags for the deck's ``boundary f f f``.
DUMP_BOUNDARY = "ff ff ff"
#: Columns of FRAMES_FILE, one row per recorded frame.
#: Names as in every wadsim table, units in the names: h the punch gap, S the nominal
#: stress of each punch, t in τ = d·√(ρ_f/E_f), energies in E_f·d³; ``work_over_Efd3`` is
#: the top punch's work since the previous frame's checkpoint, ``settled`` the hold's test.
#: ``force_residual`` is the hold's residual (:func:`residual_lines`) when the frame is
#: recorded, ``hold_steps`` how long the hold lasted and ``hold_end`` why it ended
#: (:data:`HOLD_ENDS`).
FRAME_COLUMNS = ("frame", "stage_code", "step", "t_over_tau", "h_over_d", "rho_d2",
                 "S_top_over_Ef", "S_bottom_over_Ef", "ke_over_Efd3", "work_over_Efd3",
                 "settled", "force_residual", "hold_steps", "hold_end")
#: Why a hold ended: the frame settled; its residual stopped falling (``stall_fraction``);
#: it reached its longest hold.
HOLD_ENDS = {"settled": 0, "stalled": 1, "cap": 2}
#: A stalled hold's best residual has not fallen by this factor over the stall window.
STALL_FACTOR = 0.9
#: Residual checks per stall window.
STALL_CHECKS = 4
#: Thermo columns a compression adds to the deck's base columns (same names as above).
THERMO_COLUMNS = {"h_over_d": "v_gap", "rho_d2": "v_rho_d2", "S_top_over_Ef": "v_s_top",
                  "S_bottom_over_Ef": "v_s_bottom", "force_residual": "v_wadsim_residual",
                  "zcm_over_d": "c_wadsim_com[3]"}
#: The fix that stores each bead's undamped net force (:func:`residual_lines`).
NET_FORCE_FIX = "wadsim_net_force"
#: Steps a hold lasts at least, so that the settle test does not fire on the transient
#: pause of kinetic energy just after the punch stops.
MIN_HOLD_STEPS = 200
STAGE_CODES = {"compaction": 0, "reference": 1, "compression": 2, "relaxed": 3,
               "unload": 4, "reload": 5}
RELAX_DATA = layout.RELAXED_DATA.name
#: ``relaxed`` references: one row per rest-shape reset, the state its hold ended in
#: (names as in FRAME_COLUMNS; ``fmax_over_Efd2`` the largest force on a bead). Written
#: afresh each time the relaxed frame is made, so a resumed run repeats it whole.
RESETS_FILE = layout.RESETS_RAW.name
RESET_COLUMNS = ("frame", "reset", "step", "t_over_tau", "ke_over_Efd3", "fmax_over_Efd2",
                 "S_top_over_Ef", "S_bottom_over_Ef", "force_residual", "hold_steps",
                 "hold_end")
#: Every frame from ρ0 on is held from the state its ramp ended in, kept in
#: PREHOLD_RESTART while the frame is made. With ``protocol_check`` it is held a second
#: time, with the other relaxation method, from that state; that hold's rows
#: (FRAME_COLUMNS), snapshots (``FRAMES_DIR/check_atoms.NNNN.dump`` ...) and thermo go to
#: these files.
CHECK_FRAMES_FILE = layout.CHECK_FRAMES_RAW.name
CHECK_THERMO_FILE = layout.CHECK_THERMO.name
CHECK_PREFIX = "check_"
PREHOLD_RESTART = layout.PREHOLD_RESTART.name
#: Stages whose frames the protocol check holds again: the relaxed frame carries no load.
CHECKED_STAGES = ("reference", "compression", "unload", "reload")
#: Checkpoint of frame k, written after the frame is recorded; a run resumes from the
#: newest one (see :func:`checkpoint_lines`).
CHECKPOINT = layout.CHECKPOINT.format
_CHECKPOINT_TMP = layout.CHECKPOINT_TMP.name


def punch_lines(coeffs, side: float, top_start: float, total_length: float) -> list[str]:
    """Lateral walls at x, y = 0, L; a fixed bottom punch at z = 0 and a top punch that
    starts at ``top_start`` and moves by ``v_top_dz`` (redefined by each ramp); template
    ``punches.in``.

    Both punches are ``fix wall/gran/region`` with ``contacts``, whose per-atom array holds
    the force each bead feels from the wall (column 4: f_z); summed, the force on the wall
    is minus that. S = compressive force / L² (nominal stress, initial = lateral area).

    With ``wall_friction`` the lateral walls hold part of the load by friction (the
    Janssen effect), so the punches no longer agree at equilibrium: the walls report
    their forces too (``contacts``), and ``v_s_walls`` is the upward force they exert on
    the wad over L², with S_top = S_bottom + S_walls at rest.
    """
    walls = coeffs.walls_frictional
    lines = deckmod.template_lines(
        "punches", wall_contact=deckmod.wall_contact(coeffs), side=float(side),
        top_start=float(top_start), total_length=float(total_length),
        area=float(side * side), wall_output=" contacts" if walls else "")
    if walls:
        lines += ["compute wadsim_walls_fz all reduce sum f_wadsim_wall_x[4] "
                  "f_wadsim_wall_y[4]",
                  "variable s_walls equal (c_wadsim_walls_fz[1]+c_wadsim_walls_fz[2])/"
                  f"{float(side * side):.17g}"]
    return lines


def thermo_columns(coeffs) -> dict[str, str]:
    """:data:`THERMO_COLUMNS`, and with wall friction the walls' share of the load."""
    if coeffs.walls_frictional:
        return {**THERMO_COLUMNS, "S_walls_over_Ef": "v_s_walls"}
    return THERMO_COLUMNS


def residual_lines() -> list[str]:
    """The force residual of the current state, ``v_wadsim_residual``: the root mean
    square of the net force on the beads over the mean contact force, the mean over the
    bead pairs in contact and the beads touching a punch.

    The net force is stored (``fix store/force``) after the walls and punches have added
    theirs and before damping alters it, so it is the force the state itself leaves
    unbalanced, whatever the relaxation method. ``cutoff radius`` keeps only pairs
    closer than the sum of their radii, the pairs that press; their number is their
    force sum over their mean (0 without pairs). Nothing in contact gives 0/tiny: 0 for
    a wad at rest, huge for one that moves. Must come after every fix that adds a
    physical force (the punches' contact counts are theirs) and before the damping fixes.
    Also the wad's centre of mass (``c_wadsim_com``), which the thermo records.
    """
    return [
        f"fix {NET_FORCE_FIX} all store/force",
        f"variable wadsim_fsq atom f_{NET_FORCE_FIX}[1]^2+f_{NET_FORCE_FIX}[2]^2"
        f"+f_{NET_FORCE_FIX}[3]^2",
        "compute wadsim_fsq_sum all reduce sum v_wadsim_fsq",
        # Its drift during a hold is the creep of a network that has no unique
        # equilibrium within reach (docs/relaxation.md).
        "compute wadsim_com all com",
        "compute wadsim_contact_force all pair/local force cutoff radius",
        "compute wadsim_contact_sum all reduce sum c_wadsim_contact_force inputs local",
        "compute wadsim_contact_mean all reduce ave c_wadsim_contact_force inputs local",
        'variable wadsim_n_pairs equal '
        '"ternary(c_wadsim_contact_mean > 0, c_wadsim_contact_sum/c_wadsim_contact_mean, 0)"',
        'variable wadsim_mean_contact equal '
        '"(c_wadsim_contact_sum + abs(c_wadsim_top_fz) + abs(c_wadsim_bottom_fz))'
        '/(v_wadsim_n_pairs + c_wadsim_top_n + c_wadsim_bottom_n + 1e-300)"',
        'variable wadsim_residual equal '
        '"sqrt(c_wadsim_fsq_sum/atoms)/(v_wadsim_mean_contact+1e-300)"',
    ]


def viscous_damping_time(protocol: ProtocolParameters, coeffs, side: float) -> float:
    """The translational damping time of the ``viscous`` relaxation [time units]: the
    scene's ``viscous_time``, or critical for the slowest bending mode of a span across
    the box (:func:`wadsim.model.beamtheory.critical_damping_time`)."""
    if protocol.viscous_time is not None:
        return protocol.viscous_time
    return critical_damping_time(side, coeffs.bending_rigidity, coeffs.mass_per_length)


def relaxation_lines(protocol: ProtocolParameters, coeffs, side: float) -> list[str]:
    """The force residual (:func:`residual_lines`; with ``stall_wave_periods`` or
    ``settle_wave_periods`` the wave period their gates need, :func:`wave_period_lines`),
    then the damping of the scene's ``relaxation``; both after the wall fixes, so that wall
    forces count and are damped.

    ``cundall``: Cundall damping removes a fraction γ of each force component that
    accelerates a bead, so it vanishes at equilibrium and adds no drag to the punch
    forces; a weak viscous drag (``drag_time``) optionally stops beads that feel no force.

    ``viscous``: a drag −m·v/τ_t on every bead (``fix viscous``) and −I·ω/τ_r on its spin
    (``fix viscous/sphere``; a solid sphere of diameter d has I = m·d²/10). It is
    proportional to the velocity, so it damps slow modes as much as fast ones, where
    Cundall damping, proportional to the force, barely touches a slow creep.
    """
    p = protocol
    lines = residual_lines()
    if p.stall_wave_periods > 0 or p.settle_wave_periods > 0:
        lines += wave_period_lines(coeffs.mass_per_length)
    if p.relaxation == "viscous":
        tau_t = viscous_damping_time(p, coeffs, side)
        spin = bead_moment_of_inertia(coeffs.bead_mass) / p.rotation_damping_time
        return lines + [f"fix wadsim_drag all viscous {coeffs.bead_mass / tau_t:.17g}",
                        f"fix wadsim_spin all viscous/sphere {spin:.17g}"]
    if p.drag_time > 0:
        lines.append(f"fix wadsim_drag all viscous {coeffs.bead_mass / p.drag_time:.17g}")
    if p.damping > 0:
        lines.append(f"fix wadsim_damping all damping/cundall {p.damping:.17g} {p.damping:.17g}")
    return lines


def snapshot_lines(header: bool = True, check: bool = False,
                   friction: bool = False, thermo_columns: dict | None = None) -> list[str]:
    """Computes for the per-contact dump: bead pairs within the pair cutoff, with their
    distance and force (``compute pair/local``; ``fx fy fz`` is the part along the line of
    centres, and with ``friction`` pair granular's ``p1 p2 p3`` the tangential part) and
    atom IDs (``property/local``), and the header of the frames table. The ``FRAMES_DIR``
    folder must exist (the build makes it)."""
    lines = ["compute wadsim_pairs all pair/local dist fx fy fz"
             + (" p1 p2 p3" if friction else ""),
             "compute wadsim_pair_ids all property/local patom1 patom2"]
    if header:
        lines.append(f'print "# {" ".join(FRAME_COLUMNS)}" file {FRAMES_FILE} screen no')
        if check:
            thermo = " ".join({**deckmod.BASE_THERMO, **(thermo_columns or THERMO_COLUMNS)})
            lines += [f'print "# {" ".join(FRAME_COLUMNS)}" file {CHECK_FRAMES_FILE} '
                      "screen no", f'print "# {thermo}" file {CHECK_THERMO_FILE} screen no']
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


def atoms_dump_lines(path: str, forces: bool = False) -> list[str]:
    """Write the atom snapshot ``path`` (:data:`ATOM_COLUMNS`, with ``forces``
    :data:`FORCE_COLUMNS` too) in a cell whose z range is the punch gap, 0 to h.

    The simulation box keeps the generated wad's height, so LAMMPS' own header would show
    every frame in that tall box; viewers (OVITO, MDAnalysis) take the cell from the
    header, so the deck prints the header itself and appends the rows (``header no``).
    The box is left alone: changing it would move atoms between processors and perturb the
    run. The forces are the undamped net force on each bead (:data:`NET_FORCE_FIX`): what
    the frame leaves unbalanced, near zero in a settled frame."""
    columns = ATOM_COLUMNS + (FORCE_COLUMNS if forces else ())
    values = ["id mol type x y z radius"]
    if forces:
        values += [f"f_{NET_FORCE_FIX}[{n}]" for n in (1, 2, 3)]
    header = "\n".join([
        "ITEM: TIMESTEP", "$(step)", "ITEM: NUMBER OF ATOMS", "$(atoms)",
        f"ITEM: BOX BOUNDS {DUMP_BOUNDARY}", "$(xlo:%.17g) $(xhi:%.17g)",
        "$(ylo:%.17g) $(yhi:%.17g)", "0 $(v_gap:%.17g)", f"ITEM: ATOMS {' '.join(columns)}"])
    return [f'print """{header}""" file {path} screen no',
            f"write_dump all custom {path} {' '.join(values)} "
            "modify sort id format float %.17g header no append yes"]


def record_lines(k: int, code: int, *, check: bool = False, work: str = "v_work",
                 forces: bool = False, friction: bool = False) -> list[str]:
    """Append frame ``k`` to the frames table and write its atom and contact snapshots;
    with ``check``, to the protocol check's table and snapshots (:data:`CHECK_FRAMES_FILE`,
    :data:`CHECK_PREFIX`). ``work``: the expression of the top punch's work since the
    previous checkpoint; ``forces``: the atom snapshots carry each bead's net force;
    ``friction``: the contact snapshots carry the tangential forces (:func:`snapshot_lines`
    must have had it too)."""
    table, atoms, contacts = \
        (CHECK_FRAMES_FILE, layout.CHECK_ATOMS_DUMP, layout.CHECK_CONTACTS_DUMP) if check \
        else (FRAMES_FILE, layout.ATOMS_DUMP, layout.CONTACTS_DUMP)
    columns = PAIR_COLUMNS + (TANGENTIAL_COLUMNS if friction else ())
    row = " ".join([str(k), str(code), "$(step)", "$(time:%.17g)", "$(v_gap:%.17g)",
                    "$(v_rho_d2:%.17g)", "$(v_s_top:%.17g)", "$(v_s_bottom:%.17g)",
                    "$(ke:%.17g)", f"$({work}:%.17g)", "$(v_settled)",
                    "$(v_wadsim_residual:%.17g)", "$(step-v_wadsim_hold_start:%.0f)",
                    "${wadsim_hold_end}"])
    return [
        f'print "{row}" append {table} screen no',
        *atoms_dump_lines(atoms(k), forces),
        f"write_dump all local {contacts(k)} "
        "c_wadsim_pair_ids[1] c_wadsim_pair_ids[2] "
        + " ".join(f"c_wadsim_pairs[{n}]" for n in range(1, 5 + 3 * friction))
        + " modify format float %.17g "
        + " ".join(f"colname {n} {name}" for n, name in enumerate(columns, start=1)),
    ]


def reset_record_lines(k: int, reset: int) -> list[str]:
    """Append the state the hold after rest-shape reset ``reset`` of frame ``k`` ended in
    to :data:`RESETS_FILE` (its header is written before the first reset)."""
    row = " ".join([str(k), str(reset), "$(step)", "$(time:%.17g)", "$(ke:%.17g)",
                    "$(fmax:%.17g)", "$(v_s_top:%.17g)", "$(v_s_bottom:%.17g)",
                    "$(v_wadsim_residual:%.17g)", "$(step-v_wadsim_hold_start:%.0f)",
                    "${wadsim_hold_end}"])
    return [f'print "{row}" append {RESETS_FILE} screen no']


def checkpoint_lines(k: int) -> list[str]:
    """Write the checkpoint of frame ``k`` under a temporary name and rename it, so a run
    killed at any moment leaves only complete checkpoints; then drop frame k − 1's.
    (``shell mv``/``rm`` run on MPI rank 0 only.)"""
    lines = [f"write_restart {_CHECKPOINT_TMP}",
             f"shell mv {_CHECKPOINT_TMP} {CHECKPOINT.format(k)}"]
    if k > 0:
        lines.append(f"shell rm {CHECKPOINT.format(k - 1)}")
    return lines


def wave_period_lines(mass_per_length: float) -> list[str]:
    """``v_wadsim_wave_period``: the wad's slowest wave period as it holds [τ]
    (:func:`wadsim.protocol.frames.wave_periods` with the tangent modulus estimated as
    :data:`~.parameters.WAVE_MODULUS_OVER_STRESS` times the top punch's stress)."""
    return [f'variable wadsim_wave_period equal "2*v_gap*sqrt(v_rho_d2*{mass_per_length:.17g}'
            f'/({WAVE_MODULUS_OVER_STRESS:.17g}*abs(v_s_top)+1e-300))"']


def settle_lines(label: str, steps: int, protocol: ProtocolParameters,
                 walls: bool = False, wave_gate: bool = False) -> list[str]:
    """Hold for at most ``steps``, ending on evidence (``label`` names the hold, unique in
    the deck). The hold ends

    - settled, as soon as punch forces agree within ``force_tolerance`` (with ``walls``,
      the lateral walls' friction share included: S_top = S_bottom + S_walls), kinetic
      energy ≤ ``ke_tolerance`` × F·h (punch force times gap, which exceeds the stored energy
      ∫F dh by a factor of order n − 1 for S ∼ ρ^n) and the force residual ≤
      ``residual_tolerance`` (checked every 100 steps by ``fix halt``) and, with
      ``wave_gate`` and ``settle_wave_periods``, the hold has lasted that many wave
      periods (so ``v_settled``, which the frame's row records, says both);
    - stalled, when ``stall_fraction`` < 1 and the best residual of the checks made every
      ``stall_fraction·steps/STALL_CHECKS`` steps has not fallen by :data:`STALL_FACTOR`
      in :data:`STALL_CHECKS` checks and, with ``wave_gate``, the hold has lasted
      ``stall_wave_periods`` of the wad's wave periods (``v_wadsim_wave_period``,
      :func:`wave_period_lines`; the deck defines it where the scene needs it);
    - at ``steps``.

    ``wadsim_hold_start`` and ``wadsim_hold_end`` (:data:`HOLD_ENDS`) tell the record
    how long the hold lasted and why it ended.
    """
    p = protocol
    hold_min = min(MIN_HOLD_STEPS, steps)
    codes = HOLD_ENDS
    imbalance = "v_s_top - v_s_bottom - v_s_walls" if walls else "v_s_top - v_s_bottom"
    held_long_enough = ""
    if wave_gate and p.settle_wave_periods > 0:
        held_long_enough = (f" && ((step-v_wadsim_hold_start)*dt >= "
                            f"{p.settle_wave_periods:.17g}*v_wadsim_wave_period)")
    lines = [
        "variable wadsim_hold_start equal $(step)",
        f"variable wadsim_hold_last equal $(step+{steps})",
        *deckmod.run_lines(hold_min),
        "variable settled equal "
        f'"(abs({imbalance}) <= {p.force_tolerance:.17g}*abs(v_s_top) + 1e-12) && '
        f'(ke <= {p.ke_tolerance:.17g}*abs(c_wadsim_top_fz)*v_gap) && '
        f'(v_wadsim_residual <= {p.residual_tolerance:.17g}){held_long_enough}"',
        "fix wadsim_settle all halt 100 v_settled > 0 error continue message no",
    ]
    done = f"{label}_done"
    if p.stall_fraction >= 1.0:
        return lines + [
            *deckmod.run_lines(steps - hold_min),
            f'if "$(v_settled) > 0" then "variable wadsim_hold_end equal {codes["settled"]}" '
            f'else "variable wadsim_hold_end equal {codes["cap"]}"',
            "unfix wadsim_settle",
        ]
    every = max(100, int(round(p.stall_fraction * steps / STALL_CHECKS / 100.0)) * 100)
    gate = ""
    if wave_gate and p.stall_wave_periods > 0:
        gate = (f" && $((step-v_wadsim_hold_start)*dt) >= "
                f"$({p.stall_wave_periods:.17g}*v_wadsim_wave_period)")
    # A loop of runs between checks: the residual is evaluated where thermo has just
    # printed (the last step of a run), so every compute it uses is current.
    return lines + [
        "variable wadsim_best equal 1e300",
        "variable wadsim_since equal 0",
        f"variable wadsim_hold_end equal {codes['cap']}",
        f"label {label}",
        f'if "$(step) >= ${{wadsim_hold_last}}" then "jump SELF {done}"',
        f"run $(ternary(v_wadsim_hold_last-step > {every}, {every}, "
        "v_wadsim_hold_last-step):%.0f)",
        *deckmod.stop_check_lines(),
        f'if "$(v_settled) > 0" then "variable wadsim_hold_end equal {codes["settled"]}" '
        f'"jump SELF {done}"',
        f'if "$(v_wadsim_residual) < $({STALL_FACTOR}*v_wadsim_best)" then '
        '"variable wadsim_best equal $(v_wadsim_residual:%.17g)" '
        '"variable wadsim_since equal 0" '
        'else "variable wadsim_since equal $(v_wadsim_since+1:%.0f)"',
        f'if "${{wadsim_since}} >= {STALL_CHECKS}{gate}" then '
        f'"variable wadsim_hold_end equal {codes["stalled"]}" "jump SELF {done}"',
        f"jump SELF {label}",
        f"label {done}",
        "unfix wadsim_settle",
    ]


def ramp_lines(frame, speed: float) -> list[str]:
    """Move the top punch down by ``frame.ramp_distance`` at ``speed``, or up where it is
    negative (unloading); each frame's setup defines the punch at the previous frame's
    gap. ``punch_speed`` is the downward speed, which the punch's work needs."""
    down = frame.ramp_distance >= 0
    distance = f"{abs(frame.ramp_distance):.17g}"
    sign, rate = ("-", f"{speed:.17g}") if down else ("", f"{-speed:.17g}")
    return [
        "variable ramp_t0 equal $(time)",
        f"variable ramp_travel equal {speed:.17g}*(time-v_ramp_t0)",
        f'variable top_dz equal "{sign}ternary(v_ramp_travel < {distance}, v_ramp_travel, '
        f'{distance})"',
        f'variable punch_speed equal "ternary(v_ramp_travel < {distance}, {rate}, 0)"',
        *deckmod.run_lines(frame.ramp_steps),
    ]


def affine_ramp_lines(frame, timestep: float) -> list[str]:
    """Squeeze the wad homogeneously to the frame's gap (``compaction_drive`` or
    ``compression_drive`` "affine"): ``frame.affine_increments`` equal increments, each
    moving every bead's z towards the bottom punch in proportion to its height
    (``displace_atoms … ramp``) and the top punch with it, then running the increment's
    steps with both punches still. A LAMMPS loop keeps the deck short.

    ``punch_speed`` is the ramp's mean speed meanwhile: the energy account then adds the
    measured punch force times each increment, the work of squeezing a wad in that
    stress by that strain to first order (no punch moves into it, so nothing else
    counts it).
    """
    n = frame.affine_increments
    if n == 0:
        return []
    each = frame.ramp_steps // n
    step = frame.ramp_distance / n                 # negative while unloading
    mean_speed = frame.ramp_distance / (frame.ramp_steps * timestep)
    loop, label = "wadsim_affine_k", f"wadsim_affine_{frame.index}"
    return [
        # LAMMPS refuses displace_atoms while per-atom data of a restart file (the contact
        # and bond histories) wait for their fixes; the first run hands them over.
        "run 0 post no",
        f"variable punch_speed equal {mean_speed:.17g}",
        f"variable {loop} loop {n}",
        f"label {label}",
        f"displace_atoms all ramp z 0.0 {-step:.17g} z 0.0 $(v_gap:%.17g) units box",
        f"variable top_dz equal -${{{loop}}}*({step:.17g})",
        f"run {each} post no",
        *deckmod.stop_check_lines(),
        f"next {loop}",
        f"jump SELF {label}",
        "variable punch_speed equal 0.0",
    ]


def affine_energy_bound(frames, coeffs, n_beads: int, n_fibres: int) -> float:
    """An upper bound of the energy the affine ramps of ``frames`` put into the wad beyond
    the first-order work the energy account counts (:func:`affine_ramp_lines`)
    [E_f·d³], for the energy guards' floor.

    An increment of strain ε moves two points Δz apart by ε·Δz towards each other, and
    turns the line between them by at most ε. A bond of a wad at rest therefore gains
    at most ½(E·A/b)(ε·b)² axially, as much in shear, and ½(E·I/b)(2ε)² in bending (a
    generous bound: each bead's frame stays put while the bond turns), and a contact
    ½·k·(ε·d)², with k the Hertz stiffness at the deepest overlap the guards allow and
    at most six contacts per bead. A free fibre gains exactly that
    second-order energy (nothing else moves it, no punch force counts it); summed over
    every increment ε_k of every affine ramp, ε_k taken over the smaller gap."""
    increments = sum(f.affine_increments * f.affine_strain ** 2 for f in frames)
    if not increments:
        return 0.0
    b = coeffs.bead_spacing
    per_bond = coeffs.axial_rigidity * b + 2.0 * coeffs.bending_rigidity / b
    overlap = deckmod.max_overlap(b)
    contact = 1.5 * hertz_stiffness(BEAD_PAIR_RADIUS, coeffs.contact_modulus,
                                    coeffs.poisson_ratio) * overlap ** 0.5
    per_unit = (n_beads - n_fibres) * per_bond + 6 * n_beads * 0.5 * contact
    return float(increments * per_unit)


def drive_lines(frame, speed: float, timestep: float) -> list[str]:
    """The ramp to ``frame``: the punch (:func:`ramp_lines`) or an affine squeeze
    (:func:`affine_ramp_lines`), as ``frame.drive`` says."""
    if frame.drive == "affine":
        return affine_ramp_lines(frame, timestep)
    return ramp_lines(frame, speed)


def frame_lines(frame, speed: float, timestep: float, protocol: ProtocolParameters,
                friction: bool = False, walls: bool = False) -> list[str]:
    """Ramp to the frame's gap (:func:`drive_lines`); hold it until the frame settles, or
    for ``frame.hold_steps`` (:func:`settle_lines`); then record the frame (row, atoms,
    contacts). The frames before ρ0 take this path; their holds bear no load, so no wave
    gate."""
    return [
        *drive_lines(frame, speed, timestep),
        *settle_lines(f"wadsim_hold_{frame.index}", frame.hold_steps, protocol, walls),
        *record_lines(frame.index, STAGE_CODES[frame.stage], forces=protocol.dump_forces,
                      friction=friction),
    ]


def check_protocol(protocol: ProtocolParameters) -> ProtocolParameters:
    """The protocol of the check holds: the same, relaxed by the other method."""
    other = protocol.other_relaxation
    return replace(protocol, relaxation=other, protocol_check=False,
                   drag_time=protocol.drag_time if other == "cundall" else 0.0)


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
        "variable wadsim_punch_excess equal "
        f"\"(abs(c_wadsim_top_fz) > c_wadsim_top_n^0.4*{factor}) || "
        f"(abs(c_wadsim_bottom_fz) > c_wadsim_bottom_n^0.4*{factor})\"",
        f"fix {deckmod.PUNCH_FORCE_FIX} all halt {every} v_wadsim_punch_excess > 0 "
        "error hard message yes",
    ]


# -- the whole deck -------------------------------------------------------------------------


def _setup_blocks(protocol: ProtocolParameters, coeffs, side: float, top_start: float,
                  total_length: float, *, energy_floor: float, data_file: str | None = None,
                  restart_file: str | None = None, first: bool = False,
                  thermo_file: str = deckmod.THERMO_FILE) -> list[tuple[str, list[str], str]]:
    """Everything a run needs before its first step, from the data file (``first``: the
    run's start; otherwise a rest-shape reset, which keeps step and time) or from a
    checkpoint (``restart_file``, which holds step and time). Only the first setup starts
    the thermo and frames files; the others append to them (``thermo_file``: the
    protocol check's holds write :data:`CHECK_THERMO_FILE`). ``energy_floor``: the energy
    the wad starts with (:func:`initial_energy`) plus a small allowance."""
    p = protocol
    check = p.protocol_check
    carry = ["reset_timestep ${reset_step} time ${reset_time}"] \
        if data_file is not None and not first else []
    return [
        ("model", deckmod.model_lines(coeffs, data_file, restart_file=restart_file) + carry,
         "fibres as calibrated bead chains (wadsim.model.calibration)"),
        ("walls and punches", punch_lines(coeffs, side, top_start, total_length), ""),
        ("relaxation", relaxation_lines(p, coeffs, side), ""),
        ("integrator", deckmod.integrator_lines(coeffs), ""),
        ("snapshots", snapshot_lines(header=first, check=check,
                                     friction=coeffs.frictional,
                                     thermo_columns=thermo_columns(coeffs)), ""),
        ("output", deckmod.thermo_lines(
            p.thermo_every, thermo_columns(coeffs),
            append=not first or thermo_file != deckmod.THERMO_FILE, file=thermo_file), ""),
        ("guards", deckmod.guard_lines(min(p.thermo_every, 100)) + _overlap_guard(coeffs)
         + energy_guard_lines(wall_stiffness(coeffs), energy_floor), ""),
    ]


def _overlap_guard(coeffs) -> list[str]:
    limit = deckmod.max_overlap(coeffs.bead_spacing)
    return deckmod.overlap_guard_lines(limit, deckmod.overlap_force_limit(coeffs, limit))


def _restart_blocks(protocol: ProtocolParameters, coeffs, side: float, total_length: float,
                    frame: Frame, energy_floor: float) -> list[tuple[str, list[str], str]]:
    """After the ramp of a frame from ρ0 on: keep its state in :data:`PREHOLD_RESTART`
    and start over from it; with ``protocol_check``, hold it first with the check's
    relaxation (:func:`check_protocol`) and record that hold in the check's table and
    snapshots. The hold with the run's own relaxation comes next.

    The start-over happens with or without the check, so the run's own frames are bit
    for bit those of a run without it: a restart holds the state exactly, but not the
    order of the atoms in memory, and in a wad whose quasi-static path is not unique a
    change of summation order is a perturbation the path can amplify. Every setup begins
    with the energy account the ramp left (the punch does no work while it holds)."""
    k = frame.index
    keep = ["variable wadsim_ramp_work equal $(v_work:%.17g)",
            f"variable wadsim_work_prehold equal $(v_{WORK_BEFORE}+v_work:%.17g)",
            f"write_restart {PREHOLD_RESTART}", "clear"]
    reset_account = [f"variable {WORK_BEFORE} equal ${{wadsim_work_prehold}}"]

    def setup(p, tag, thermo_file=deckmod.THERMO_FILE):
        return [(f"{name} ({tag})", lines, why) for name, lines, why in _setup_blocks(
            p, coeffs, side, frame.gap, total_length, energy_floor=energy_floor,
            restart_file=PREHOLD_RESTART, thermo_file=thermo_file)]

    blocks = [("keep the ramp's state", keep + reset_account,
               "every hold starts from the state the ramp ended in")]
    if protocol.protocol_check:
        check = check_protocol(protocol)
        blocks += [
            *setup(check, "protocol check", CHECK_THERMO_FILE),
            ("protocol check: hold", [
                *settle_lines(f"wadsim_hold_{k}_check", frame.hold_steps, check,
                              coeffs.walls_frictional, wave_gate=True),
                *record_lines(k, STAGE_CODES[frame.stage], check=True,
                              work="v_wadsim_ramp_work", forces=protocol.dump_forces,
                              friction=coeffs.frictional),
                *reset_account, "clear"],
             f"frame {k} held with relaxation {check.relaxation!r}")]
    return blocks + setup(protocol, "hold")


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

    # A unit's first setup carries its ramp (and the holds before rho0, which share it).
    ramp = protocol.ramp_protocol

    def start(k: int, gap: float) -> list[tuple[str, list[str], str]]:
        account = carry_work_lines(work_before if k == first else None)
        if k == 0:
            return [("energy account", account, "")] + _setup_blocks(
                ramp, coeffs, side, gap, total_length, energy_floor=energy_floor,
                data_file=DATA_FILE, first=True)
        return [("reload", account + ["clear"],
                 f"start over from the checkpoint of frame {k - 1}")] + \
            _setup_blocks(ramp, coeffs, side, gap, total_length, energy_floor=energy_floor,
                          restart_file=CHECKPOINT.format(k - 1))

    gap = top_start
    for frame in frames:
        k = len(units)
        frame = replace(frame, index=k)
        blocks = start(k, gap)
        # The top punch is defined at the previous frame's gap and moves from there.
        name = f"{frame.stage}, rho_d2 {frame.density:.4g}"
        steps = frame.ramp_steps + frame.hold_steps
        if frame.stage in CHECKED_STAGES:
            blocks.append((name + ": ramp", drive_lines(frame, p.punch_speed,
                                                        coeffs.timestep), ""))
            blocks += _restart_blocks(p, coeffs, side, total_length, frame, energy_floor)
            blocks.append((name + ": hold", [
                *settle_lines(f"wadsim_hold_{k}", frame.hold_steps, p,
                              coeffs.walls_frictional, wave_gate=True),
                *record_lines(k, STAGE_CODES[frame.stage], work="v_wadsim_ramp_work",
                              forces=p.dump_forces, friction=coeffs.frictional),
                f"shell rm {PREHOLD_RESTART}"], ""))
            if p.protocol_check:
                steps += frame.hold_steps
        else:
            blocks.append((name, frame_lines(frame, p.punch_speed, coeffs.timestep, p,
                                             coeffs.frictional,
                                             coeffs.walls_frictional), ""))
        if frame.stage == "reference":
            blocks.append(("reference restart",
                           [f"write_restart {REFERENCE_RESTART}"], ""))
        blocks.append(("checkpoint", checkpoint_lines(k), ""))
        units.append(_Unit(k, blocks, steps))
        gap = frame.gap
        if frame.stage != "reference" or p.reference != "relaxed":
            continue
        k = len(units)
        blocks = start(k, gap)
        blocks.append(("rest-shape resets table", [
            f'print "# {" ".join(RESET_COLUMNS)}" file {RESETS_FILE} screen no'], ""))
        for it in range(p.relax_iterations):
            blocks.append((f"rest-shape reset {it + 1}", reset_lines(), ""))
            blocks += [(f"{name} (reset {it + 1})", lines, why) for name, lines, why in
                       _setup_blocks(protocol, coeffs, side, gap, total_length,
                                     energy_floor=energy_floor, data_file=RELAX_DATA)]
            blocks.append((f"relax {it + 1}", [
                *settle_lines(f"wadsim_hold_{k}_relax{it + 1}", relax_hold, p,
                              coeffs.walls_frictional),
                *reset_record_lines(k, it + 1)], ""))
        blocks.append(("relaxed reference", record_lines(
            k, STAGE_CODES["relaxed"], forces=p.dump_forces,
            friction=coeffs.frictional), ""))
        blocks.append(("checkpoint", checkpoint_lines(k), ""))
        units.append(_Unit(k, blocks, p.relax_iterations * relax_hold))
    return units


#: How :func:`compression_deck` names the frame a block belongs to.
_FRAME_TAG = re.compile(r"\(frame (\d+)\)")


def deck_through_frame(text: str, last: int) -> str:
    """The commands of a :func:`compression_deck` text that take a run up to recording
    frame ``last`` and writing its checkpoint: every block before the first of frame
    ``last + 1``, without the title line (which names the reference, relaxed or not). Two
    runs whose texts agree here reach frame ``last`` in the same state."""
    lines = text.splitlines(keepends=True)[1:]
    for n, line in enumerate(lines):
        tag = _FRAME_TAG.search(line) if line.startswith("# --- ") else None
        if tag and int(tag.group(1)) > last:
            return "".join(lines[:n])
    return "".join(lines)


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
