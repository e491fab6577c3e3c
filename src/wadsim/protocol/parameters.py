"""The compression protocol (paper, section 2 and Fig. 1): parameters and frame schedule.

Pure Python: the schedule says at which punch gaps frames are recorded and how many steps
each ramp and hold takes; :mod:`.compression` turns it into LAMMPS commands.

The wad lies between a fixed bottom punch at z = 0 and a top punch that starts just above
the highest bead and moves down at ``punch_speed``. Density is ρ = total fibre length /
(L²·h) with h the punch gap. Frames: ``n_compaction_frames`` between the start and ρ0,
then ``n_frames`` log-spaced in ρ from ρ0 to ρ_max = ``compaction_ratio``·ρ0. At each frame
the punch stops for at most ``relax_steps`` (or ``relax_time``; Cundall damping removes
kinetic energy) before the frame is recorded, so every frame is a near-equilibrium state
whose quasi-staticity is checked from its two punch forces and kinetic energy.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import ClassVar

import numpy as np

from ..errors import InputError
from ..lammps.deck import max_overlap
from ..validation import Range, check_choice, check_ranges

REFERENCES = ("unrelaxed", "relaxed")
#: How a hold removes kinetic energy (see :class:`ProtocolParameters`, ``relaxation``).
RELAXATIONS = ("cundall", "viscous")
#: Gap between the highest bead surface and the top punch at the start [d].
PUNCH_CLEARANCE = 0.1
#: How a ramp brings the wad to the next frame's gap (see :class:`ProtocolParameters`,
#: ``compaction_drive``).
DRIVES = ("punch", "affine")
#: Largest compressive strain of one affine increment. Beads 1 d apart in z (touching)
#: close by at most this much of d per increment, 1/150 of the overlap the guards allow at
#: b = d, and bonds are strained by as much; the increment's steps relax it before the
#: next.
AFFINE_STRAIN_STEP = 1e-3
#: The tangent modulus over the top punch's stress that the deck assumes to estimate the
#: wad's slowest wave period while it holds (``stall_wave_periods``): the measured ratio
#: M/S_top on the fair scene's frames (docs/study_fair/dt04, wadsim.protocol.frames.
#: tangent_modulus) is 0.7-2.5 (median 1.6) in the unrelaxed run and 1.6-5 in the
#: relaxed one, so the estimate is within a factor 1.7 of the measured period on either
#: side; a gate of one period is then at least 0.6 of one.
WAVE_MODULUS_OVER_STRESS = 2.0


@dataclass(frozen=True)
class ProtocolParameters:
    """How the wad is compressed.

    Attributes
    ----------
    reference : str
        ``"unrelaxed"`` (keep the stored energy at ρ0) or ``"relaxed"`` (remove it).
    compaction_ratio : float
        ρ_max/ρ0.
    n_frames : int
        Frames from ρ0 to ρ_max, log-spaced in ρ.
    n_compaction_frames : int
        Frames between the generated wad and ρ0.
    punch_speed : float
        Top punch speed while moving [d per time unit d·√(ρ_f/E_f)].
    relax_steps : int
        Most steps the punch holds still at each frame; the hold ends earlier once the
        frame has settled (both criteria below).
    compaction_relax_steps : int or None
        Most steps of the hold at the frames before ρ0; ``None`` means ``relax_steps``.
        Until the wad transmits load from punch to punch these frames cannot settle (the
        bottom punch feels nothing), so a long hold there only costs time.
    relax_time : float or None
        The most time of each hold [time units]; when given it replaces ``relax_steps``
        (⌈relax_time/dt⌉ steps). Changing the timestep or the bead spacing (which sets
        the default timestep) then leaves the physical protocol alone.
    compaction_relax_time : float or None
        The same for the holds before ρ0; it replaces ``compaction_relax_steps``.
    force_tolerance : float
        Settled when |S_top − S_bottom| ≤ this · |S_top| (plus 1e-12 for unloaded frames;
        with wall friction S_bottom + S_walls, the walls' share).
    ke_tolerance : float
        Settled when the kinetic energy ≤ this · F·h (top punch force times gap, a scale of
        the stored elastic energy).
    residual_tolerance : float
        Settled when the force residual (rms net force on the beads over their mean
        contact force) is at most this. It tests every bead's balance, which neither the
        punch balance (a few beads touch each punch) nor the kinetic energy (strong
        damping stills a wad that is not balanced) does.
    stall_fraction : float
        A hold ends, unsettled, once its best force residual has not fallen by 10 % over
        this fraction of its longest hold. Such a frame creeps rather than converges, and
        more steps would not settle it; the frame records how its hold ended. 1 keeps
        every hold to its cap.
    stall_wave_periods : float
        From ρ0 on, a hold may end as stalled only once it has lasted this many periods
        of the wad's slowest compression wave, T = 2h·√(ρ·μ/M), estimated in the deck
        from the top punch's stress as it is then (tangent modulus M ≈ 2·S_top). The
        residual, a bead-level measure, can stall while the wad as a whole
        still flows towards balance, which takes about a period: on the fair scene at
        ρ0 (box 100 d, S ≈ 8e-7 E_f) T is 23,000 τ, and holds that stalled after
        0.1-0.4 T left punch forces 20-36 % apart (docs/relaxation.md). 0 (the default)
        lets the residual alone decide; the holds before ρ0, which bear no load, and the
        rest-shape resets are never gated.
    settle_wave_periods : float
        From ρ0 on, a hold may end as settled only once it has lasted this many of the
        same wave periods, holding on past its first passage of the tolerances; one that
        reaches its cap sooner ends unsettled, so the cap (``relax_time``) must exceed
        this many periods at ρ0, where the period is longest. Without it (0, the
        default) a frame ends at the first check that passes every tolerance, which in a
        wad still drifting over its slowest wave is a first passage; a run with it
        against one without measures what that costs in S and l_c (docs/relaxation.md).
    relaxation : str
        How holds remove kinetic energy: ``"cundall"`` or ``"viscous"``. Cundall damping
        (``damping``) removes a fraction of each force component; ``viscous`` drags every
        bead's velocity (damping time ``viscous_time``) and spin
        (``rotation_damping_time``). Both vanish at rest; near the load-bearing onset they
        reach different states (docs/relaxation.md).
    ramp_relaxation : str or None
        How the ramps remove kinetic energy, if not as the holds do (``None``: as
        ``relaxation``). The holds before ρ0 share their ramp's setup and so this method.
        A drag critical for the wad's slowest modes barely acts at the bead scale, so
        the overlaps that each affine increment imposes pile up in the ramp (measured at
        dt = 0.4·b on the fair scene: viscous ramps blew up at ρ·d² 0.056, where Cundall
        ramps kept Fmax at 0.001-0.003); ``"cundall"`` ramps with ``"viscous"`` holds damp
        the bead scale while moving and the slow wave while holding (docs/relaxation.md).
    damping : float
        Cundall damping coefficient γ (force fraction removed against the motion).
    viscous_time : float or None
        ``viscous`` only: damping time m/γ of the drag on bead velocities [time units].
        ``None`` damps critically the slowest bending mode of a fibre span across the
        box, 1/(2·ω1) with ω1 = (π/L)²·√(E·I/(ρ_f·A)).
    rotation_damping_time : float
        ``viscous`` only: damping time I/γ_r of the drag on bead spin [time units].
        The bpm/rotational chains need it: too weak, and a spin mode grows under load
        until beads are driven through each other (measured on a smoke wad at ρ·d² = 0.3:
        10 τ blew up within 2,700 steps of a hold, 1 τ settled). At least the timestep
        where it is written (a Scene refuses less: an explicit drag
        shorter than a step reverses the spin it damps).
    protocol_check : bool
        Hold every frame from ρ0 on a second time, with the other relaxation method
        (viscous for cundall and the reverse). The second hold starts from the state the
        ramp ended in and is recorded beside the run's own (``frames_check.dat``,
        ``frames/check_*``); the difference of S and l_c between the two is each frame's
        protocol uncertainty in results.csv. Costs one more hold per frame.
    drag_time : float
        Time constant m/γ of an optional viscous drag on every bead [time units]; 0 (the
        default) means none. Cundall damping acts only on beads that feel a force, so a
        loose fibre flies on until it hits something; a drag stops it sooner but resists
        the slow collapse of a barely connected network, which the punch then feels as a
        force the bottom punch does not (measured on the smoke preset: with drag_time 500
        the first loaded frames disagreed by 13-50 %, without drag by 1-6 % except the
        very first).
    relax_iterations : int
        ``relaxed`` only: rest-shape resets at ρ0 (each re-reads the data file, which makes
        the current fibre shapes stress-free, then lets the contacts push apart).
    thermo_every : int
        Steps between rows of the raw thermo file.
    n_cycles : int
        Unload–reload cycles after ρ_max (stages ``unload`` and ``reload``). The top punch
        goes back up to the gap of ``unload_strain_fraction`` and down to ρ_max again,
        ``n_cycles`` times, with ``cycle_frames`` frames on each branch; 0 (the default) is
        the paper's monotonic compression.
    unload_strain_fraction : float
        Each unloading stops where the strain from ρ0, 1 − h/h0, is this fraction of its
        largest value (0: back to ρ0's gap).
    cycle_frames : int
        Frames on each unloading and each reloading branch, evenly spaced in the punch gap.
    compaction_drive : str
        How the wad is brought to ρ0: ``"punch"`` or ``"affine"`` (a homogeneous
        squeeze). It drives the ramps of stages ``compaction`` and ``reference``.
        ``"punch"``: the top punch moves down at ``punch_speed`` and pushes the fibres it
        meets. ``"affine"``: the wad is squeezed homogeneously, in
        increments of at most :data:`AFFINE_STRAIN_STEP` (every bead's z scaled towards
        the bottom punch with the top punch, then the increment's share of the ramp's
        steps to relax), at the same mean speed. A frictionless wad without gravity that
        is not yet a network has no stiffness to pass the punch's push on: the punch
        sweeps the fibres it meets into a dense layer that moves ahead of it, and where
        the box is wider than the fibres the wad reaches ρ0 as that layer over a loose
        rest which carries no load (measured: docs/onset.md). The affine drive gives the
        homogeneous reference of the paper's Fig. 1(b); the punch does no work on the
        squeeze itself, so the energy guards count the work of a punch moving at the
        mean speed against the measured punch force (the squeeze's work to first order).
    compression_drive : str
        How the wad is compressed from ρ0 on: ``"punch"`` (the paper's compression) or
        ``"affine"`` (a homogeneous squeeze, as ``compaction_drive`` describes: a wad
        without punch boundary layers).
    dump_forces : bool
        The atom snapshots also carry each bead's net force ``fx fy fz`` [E_f·d²]. It is
        the undamped force the frame leaves unbalanced (the force residual sums it), for a
        viewer to show where a frame is out of balance.
    """

    reference: str = "unrelaxed"
    compaction_ratio: float = 10.0
    n_frames: int = 20
    n_compaction_frames: int = 4
    punch_speed: float = 0.01
    relax_steps: int = 5000
    compaction_relax_steps: int | None = None
    relax_time: float | None = None
    compaction_relax_time: float | None = None
    force_tolerance: float = 0.02
    ke_tolerance: float = 1e-3
    residual_tolerance: float = 0.05
    stall_fraction: float = 0.25
    stall_wave_periods: float = 0.0
    settle_wave_periods: float = 0.0
    relaxation: str = "cundall"
    ramp_relaxation: str | None = None
    damping: float = 0.5
    viscous_time: float | None = None
    rotation_damping_time: float = 1.0
    protocol_check: bool = False
    drag_time: float = 0.0
    relax_iterations: int = 5
    thermo_every: int = 500
    n_cycles: int = 0
    unload_strain_fraction: float = 0.0
    cycle_frames: int = 4
    compaction_drive: str = "punch"
    compression_drive: str = "punch"
    dump_forces: bool = False

    #: The allowed values of each numeric key: what the checks enforce and docs/keys.md
    #: prints. A drag shorter than one time unit would damp faster than the stiffest
    #: contact oscillates: 0 turns it off.
    RANGES: ClassVar[dict[str, Range]] = {
        "compaction_ratio": Range(1.0, 100.0, lo_open=True),
        "n_frames": Range(2, 1000, integer=True),
        "n_compaction_frames": Range(0, 100, integer=True),
        "punch_speed": Range(0.0, 1.0, lo_open=True, unit=" d/time"),
        "relax_steps": Range(0, 10**9, integer=True),
        "compaction_relax_steps": Range(0, 10**9, integer=True),
        "relax_time": Range(0.0, 1e9, unit=" time units"),
        "compaction_relax_time": Range(0.0, 1e9, unit=" time units"),
        "force_tolerance": Range(0.0, 1.0, lo_open=True),
        "ke_tolerance": Range(0.0, 1.0, lo_open=True),
        "residual_tolerance": Range(0.0, 1e3, lo_open=True),
        "stall_fraction": Range(0.0, 1.0, lo_open=True),
        "stall_wave_periods": Range(0.0, 100.0),
        "settle_wave_periods": Range(0.0, 100.0),
        "damping": Range(0.0, 0.99),
        "viscous_time": Range(1.0, 1e9, unit=" time units"),
        "rotation_damping_time": Range(0.1, 1e6, unit=" time units"),
        "relax_iterations": Range(1, 100, integer=True),
        "thermo_every": Range(1, 10**7, integer=True),
        "n_cycles": Range(0, 100, integer=True),
        "unload_strain_fraction": Range(0.0, 1.0, hi_open=True),
        "cycle_frames": Range(1, 1000, integer=True),
        "drag_time": Range(1.0, 1e9, unit=" time units", or_zero=True),
    }

    def __post_init__(self) -> None:
        check_choice("reference", self.reference, REFERENCES)
        check_ranges(self, self.RANGES)
        check_choice("relaxation", self.relaxation, RELAXATIONS)
        if self.ramp_relaxation is not None:
            check_choice("ramp_relaxation", self.ramp_relaxation, RELAXATIONS)
        for name in ("protocol_check", "dump_forces"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{name} must be true or false, got "
                                 f"{getattr(self, name)!r}")
        drag = self.drag_time
        if self.relaxation == "viscous" and drag > 0:
            raise InputError("drag_time is the extra drag of relaxation 'cundall'; with "
                             "relaxation 'viscous' give viscous_time instead, got drag_time "
                             f"{drag:g}")
        if self.ramp_relaxation == "viscous" and drag > 0:
            raise InputError("drag_time is the extra drag of relaxation 'cundall'; with "
                             "ramp_relaxation 'viscous' the ramps drag by viscous_time, "
                             f"got drag_time {drag:g}")
        check_choice("compaction_drive", self.compaction_drive, DRIVES)
        check_choice("compression_drive", self.compression_drive, DRIVES)

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def ramp_protocol(self) -> "ProtocolParameters":
        """The protocol of the ramps' setups: this one, with ``ramp_relaxation`` as its
        relaxation where one is given."""
        if self.ramp_relaxation in (None, self.relaxation):
            return self
        return replace(self, relaxation=self.ramp_relaxation, ramp_relaxation=None)

    @property
    def other_relaxation(self) -> str:
        """The relaxation method the protocol check holds with."""
        return next(r for r in RELAXATIONS if r != self.relaxation)

    def drive(self, stage: str) -> str:
        """How the ramp to a frame of ``stage`` moves the wad (:data:`DRIVES`)."""
        return self.compaction_drive if stage in ("compaction", "reference") \
            else self.compression_drive

    def hold_steps(self, stage: str, timestep: float) -> int:
        """Most steps of a hold at a frame of ``stage`` (a relaxation hold: "reference")."""
        if stage == "compaction":
            if self.compaction_relax_time is not None:
                return _steps(self.compaction_relax_time, timestep)
            if self.compaction_relax_steps is not None:
                return self.compaction_relax_steps
        if self.relax_time is not None:
            return _steps(self.relax_time, timestep)
        return self.relax_steps


#: The most steps one LAMMPS ``run`` command takes (a signed 32-bit count): a ramp or a
#: hold longer than this is refused at build, not by LAMMPS hours into the run.
MAX_RUN_STEPS = 2**31 - 1
#: The most frames a schedule may have: each is a block of the deck and a pair of
#: snapshots; more is a typo (n_cycles = 100 with cycle_frames = 1000 is 200,000 frames).
MAX_FRAMES = 5000


def _steps(duration: float, timestep: float) -> int:
    # A quotient a rounding error above a whole number is that number (1500/0.05 is
    # 30000.000000000004 in floating point, which is 30000 steps, not 30001).
    return _step_count(duration / timestep - 1e-9, "the hold (relax_time over timestep)")


def _step_count(steps: float, what: str) -> int:
    """ceil(steps) as an int, refused in one line where LAMMPS could not run it."""
    if not math.isfinite(steps) or steps > MAX_RUN_STEPS:
        raise InputError(f"{what} is {steps:.3g} steps, more than the {MAX_RUN_STEPS:,} "
                         "LAMMPS runs in one command: raise punch_speed or timestep, or "
                         "shorten the hold")
    return int(math.ceil(steps))


@dataclass(frozen=True)
class Frame:
    """One recorded state: index, stage, target density and punch gap, step counts."""

    index: int
    stage: str           # "compaction" (towards ρ0), "reference" (at ρ0), "compression",
                         # "unload", "reload" (the cycles after ρ_max)
    density: float       # ρ·d²
    gap: float           # punch gap h [d]
    ramp_distance: float # punch travel from the previous frame [d]
    ramp_steps: int      # steps moving the punch from the previous frame
    hold_steps: int
    drive: str = "punch" # how the ramp moves the wad (DRIVES)
    affine_increments: int = 0   # increments of an affine ramp (each ramp_steps/this steps)

    @property
    def affine_strain(self) -> float:
        """Strain of each increment of an affine ramp, the increment over the smaller of
        the two gaps (0 for a punch ramp)."""
        if not self.affine_increments:
            return 0.0
        return abs(self.ramp_distance) / self.affine_increments / min(
            self.gap, self.gap + self.ramp_distance)


def affine_increments(gap_from: float, gap_to: float, ramp_steps: int) -> tuple[int, int]:
    """(increments, steps per increment) of an affine ramp from ``gap_from`` to ``gap_to``
    taking about ``ramp_steps``: enough equal increments that none strains the wad by more
    than :data:`AFFINE_STRAIN_STEP` (the strain of an increment δ is δ over the smaller
    gap), and at least one step each."""
    travel = abs(gap_from - gap_to)
    if travel == 0.0:
        return 0, 0
    n = max(1, int(math.ceil(travel / (AFFINE_STRAIN_STEP * min(gap_from, gap_to))
                             - 1e-9)))
    return n, max(1, int(round(ramp_steps / n)))


def gap_for_density(total_length: float, side: float, density: float) -> float:
    """h = total fibre length / (ρ·L²)."""
    return total_length / (density * side * side)


def min_gap(bead_spacing: float) -> float:
    """The narrowest punch gap a schedule may reach [d]: one fibre diameter less twice
    the deepest overlap a sound run may reach (:func:`wadsim.lammps.deck.max_overlap`),
    the gap at which a lone fibre pressed between the punches trips the overlap guard."""
    return 1.0 - 2.0 * max_overlap(bead_spacing)


def schedule(total_length: float, side: float, start_gap: float, reference_density: float,
             protocol: ProtocolParameters, timestep: float,
             bead_spacing: float = 1.0) -> list[Frame]:
    """Frames from the start gap down to ρ_max (see the module docstring)."""
    rho_start = total_length / (side * side * start_gap)
    rho0 = reference_density
    if rho_start >= rho0:
        raise InputError(f"reference_density must exceed the density the wad starts at, "
                         f"{rho_start:.4g} d^-2 (its fibre over L^2 times the gap to the "
                         f"top punch); got {rho0:.4g}: raise it, or spread the fibre over "
                         "a taller wad")
    rho_max = protocol.compaction_ratio * rho0
    n_frames = protocol.n_compaction_frames + protocol.n_frames + \
        2 * protocol.n_cycles * protocol.cycle_frames
    if n_frames > MAX_FRAMES:
        raise InputError(f"the schedule has {n_frames:,} frames (n_compaction_frames + "
                         "n_frames + 2 x n_cycles x cycle_frames), more than "
                         f"{MAX_FRAMES:,}: lower n_cycles or cycle_frames")
    gap_max = gap_for_density(total_length, side, rho_max)
    if gap_max < min_gap(bead_spacing):
        raise InputError(f"compaction_ratio {protocol.compaction_ratio:g} brings the punches "
                         f"to {gap_max:.3g} d apart at rho_max, below "
                         f"{min_gap(bead_spacing):.3g} d: a fibre pressed between them would "
                         "overlap each punch deeper than a sound run may (the run would "
                         "stop as blown up); lower compaction_ratio or reference_density, "
                         "or give the wad more room (box_side)")
    before = np.geomspace(rho_start, rho0, protocol.n_compaction_frames + 2)[1:-1]
    after = np.geomspace(rho0, rho_max, protocol.n_frames)
    frames = []
    gap_prev = start_gap
    per_step = protocol.punch_speed * timestep
    densities = [(r, "compaction") for r in before] + \
        [(r, "reference" if k == 0 else "compression") for k, r in enumerate(after)]
    gaps = [(gap_for_density(total_length, side, r), stage, r) for r, stage in densities]
    gaps += [(h, stage, total_length / (side * side * h)) for h, stage in cycle_gaps(
        gaps[-1][0], gap_for_density(total_length, side, rho0), protocol)]
    for k, (gap, stage, rho) in enumerate(gaps):
        travel = gap_prev - gap          # negative while unloading
        steps = float(abs(travel)) / per_step if per_step > 0 else math.inf
        ramp = _step_count(steps, f"the ramp to frame {k} (the punch "
                           "travel over punch_speed x timestep)")
        drive, increments = protocol.drive(stage), 0
        if drive == "affine":
            increments, each = affine_increments(gap_prev, gap, ramp)
            ramp = increments * each
        frames.append(Frame(k, stage, float(rho), float(gap), float(travel), ramp,
                            protocol.hold_steps(stage, timestep), drive, increments))
        gap_prev = gap
    return frames


def cycle_gaps(gap_max: float, gap0: float, protocol: ProtocolParameters) \
        -> list[tuple[float, str]]:
    """Punch gaps and stages of the unload–reload cycles after ρ_max (gap ``gap_max``):
    each unloading goes up to h_u = h_max + (1 − f)·(h0 − h_max), f the
    ``unload_strain_fraction`` (the strain 1 − h/h0 is then f times its largest value),
    and each reloading back down to h_max, ``cycle_frames`` frames evenly spaced in h on
    each branch."""
    p = protocol
    gap_unload = gap_max + (1.0 - p.unload_strain_fraction) * (gap0 - gap_max)
    up = np.linspace(gap_max, gap_unload, p.cycle_frames + 1)[1:]
    down = np.linspace(gap_unload, gap_max, p.cycle_frames + 1)[1:]
    branch = [(float(h), "unload") for h in up] + [(float(h), "reload") for h in down]
    return branch * p.n_cycles
