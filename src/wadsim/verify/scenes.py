"""Verification scenes: small LAMMPS runs of hand-made fibres compared with theory.

Each scene builds its fibres, runs LAMMPS through the normal model blocks, and returns
:class:`Check` rows (quantity, theory, measured, ratio, tolerance, pass). ``python -m wadsim
verify`` prints them as a table and writes a CSV; the tests assert on the same numbers.

Static scenes are solved by damped dynamics: ``fix viscous`` with γ = 2·m·ω1 (critical for
the slowest mode, whose frequency ω1 beam theory gives) and 25/ω1 of simulated time, so
the slowest mode has decayed by e^-25 and every faster one at least as much. Viscous drag
vanishes at rest, so it does not change the equilibrium (it would bias a punch force during
compression, which is why scenes with moving walls use other damping).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import brentq

from ..lammps import deck as deckmod
from .. import layout
from ..model.beamtheory import pinned_bending_frequency, solve_frame
from ..lammps.datafile import write_data
from ..errors import LammpsRunError
from ..fibres.geometry import sine_crimp
from ..model.calibration import Coefficients, ModelParameters, calibrate
from ..model.hertz import (BEAD_PAIR_RADIUS, BEAD_WALL_RADIUS, crossed_fibre_force,
                           mindlin_stiffness)
from ..lammps.runner import run_deck
from ..fibres.wad import Wad

BEAM_TOLERANCE = 0.03
HERTZ_TOLERANCE = 0.10
BUCKLING_TOLERANCE = 0.05
ENERGY_TOLERANCE = 1e-3
#: Friction scenes: μ, the overlap the contacts are held at [d], and the drag cycle's
#: period [time units] (slow: the drag speed is ~1e-3 of the contact's sound speed).
FRICTION_MU, FRICTION_OVERLAP, FRICTION_PERIOD = 0.5, 0.01, 200.0
#: The sliding force is capped at μ·F_n exactly (LAMMPS rescales the spring to the cap),
#: so only rounding separates them.
SLIP_TOLERANCE = 1e-6
#: Mindlin's k_t from the first samples of the drag: the velocity-Verlet lag of one
#: sample (~1e-3 of the stroke) and the sampling of the slope.
STICK_TOLERANCE = 0.01
#: The work of a closed drag cycle against the spring–slider's parallelogram: the
#: tangential spring's history trails the imposed motion by about a step, a phase lag of
#: ω·dt = 2π·dt/T (1.6e-3 at b = d/2, 3.1e-3 at b = d), which opens a loop of that
#: relative area even where the contact sticks (measured: 0.6e-3 and 1.2e-3; the sliding
#: loops 1.0e-3 and 1.9e-3 above theory).
DISSIPATION_TOLERANCE = 5e-3
#: Crimp of the verification fibres [d]: amplitude and wavelength as in the issue.
CRIMP_AMPLITUDE, CRIMP_WAVELENGTH = 0.5, 10.0
#: Length of the beam scenes [d].
BEAM_LENGTH = 20.0


@dataclass(frozen=True)
class Check:
    """One verified quantity; ``passed`` is None for informational rows."""

    scene: str
    quantity: str
    bead_spacing: float
    representation: str
    theory: float
    measured: float
    tolerance: float | None
    passed: bool | None
    note: str = ""
    expected: str = "pass"
    """``tolerance`` is relative to ``theory``, or absolute where ``theory`` is 0.
    ``expected`` is ``"pass"``, ``"fail"`` (a model known to be wrong here, kept to show
    the difference) or ``"info"`` (no criterion)."""

    @property
    def as_expected(self) -> bool:
        return self.expected == "info" or self.passed == (self.expected == "pass")

    @property
    def ratio(self) -> float:
        return self.measured / self.theory if self.theory else math.nan


def _check(scene, quantity, coeffs, theory, measured, tolerance, note="", expect_fail=False):
    passed = None if tolerance is None else bool(abs(measured / theory - 1) <= tolerance)
    expected = "info" if tolerance is None else ("fail" if expect_fail else "pass")
    return Check(scene, quantity, coeffs.bead_spacing, coeffs.representation, float(theory),
                 float(measured), tolerance, passed, note, expected)


def _straight(n: int, b: float) -> np.ndarray:
    return np.column_stack([np.arange(n) * b, np.zeros(n), np.zeros(n)])


def _box(wad_fibres: list[np.ndarray], margin: float = 10.0):
    pts = np.concatenate(wad_fibres)
    return pts.min(axis=0) - margin, pts.max(axis=0) + margin


def _run(workdir: Path, name: str, fibres: list[np.ndarray], coeffs: Coefficients,
         scene_lines: list[str], columns: dict[str, str], steps: int, *,
         integrate: str | None = "all", thermo_every: int | None = None,
         allow_inexact: bool = False) -> pd.DataFrame:
    """Run one scene and return its thermo; ``scene_lines`` add groups, fixes, variables."""
    wdir = workdir / name
    wdir.mkdir(parents=True, exist_ok=True)
    lo, hi = _box(fibres)
    wad = Wad.from_fibres(fibres, box=hi - lo, bead_spacing=coeffs.bead_spacing)
    write_data(wdir / layout.DATA.name, wad, coeffs, box_lo=lo, box_hi=hi,
               allow_inexact=allow_inexact)
    deck = deckmod.Deck(f"verification scene {name}")
    deck.add("model", deckmod.model_lines(coeffs, layout.DATA.name))
    deck.add("scene", scene_lines)
    if integrate:
        deck.add("integrate", deckmod.integrator_lines(coeffs, integrate))
    every = thermo_every or max(1, steps // 20)
    deck.add("output", deckmod.thermo_lines(every, columns))
    deck.add("guards", deckmod.guard_lines(min(every, 1000)))
    deck.run(steps).add("end", deckmod.end_lines())
    return run_deck(deck, wdir, quiet=True).thermo


def _relaxation(coeffs: Coefficients, omega1: float) -> tuple[float, int]:
    """Viscous γ (critical for mode 1) and the steps for 25/ω1 of simulated time."""
    gamma = 2.0 * coeffs.bead_mass * omega1
    return gamma, int(math.ceil(25.0 / (omega1 * coeffs.timestep)))


def _converged(series: pd.Series, rtol: float = 1e-5) -> bool:
    last, before = float(series.iloc[-1]), float(series.iloc[-2])
    return abs(last - before) <= rtol * max(abs(last), 1e-300)


def _static_note(series: pd.Series) -> str:
    return "" if _converged(series) else "NOT CONVERGED: last two outputs differ"


def _beam_omega(coeffs: Coefficients, length: float, factor: float) -> float:
    """ω1 of the model's fibre over ``length``: factor 1.875 clamped–free, π pinned–pinned."""
    return pinned_bending_frequency(length, coeffs.bending_rigidity, coeffs.mass_per_length,
                                    factor)


def _crimp_frames(coeffs: Coefficients, chain: np.ndarray, load_bead: int,
                  load: tuple[float, float, float]) -> dict[str, np.ndarray]:
    """Linear Euler–Bernoulli frames (numpy) for the crimped fibre ``chain``, pinned at its
    first bead and on a roller (v = 0) at its last, loaded at ``load_bead``; returns the
    load point's (u, v) in each frame.

    ``"polyline"``: straight elements between the beads, the fibre whose shape the chain
    *is* (a generated wad's fibres are bead polylines): the model's check. ``"smooth"``:
    the sine centreline the beads sample, elements ≤ 0.02 d (converged): how far the
    bead polyline is from that curve, a sampling error that shrinks with b."""
    def solve(nodes, k, last):
        disp = solve_frame(nodes, coeffs.axial_rigidity, coeffs.bending_rigidity,
                           fixed={0: (True, True, False), last: (False, True, False)},
                           loads={k: load})
        return disp[k, :2]

    x_end, x_load = float(chain[-1, 0]), float(chain[load_bead, 0])
    x = np.union1d(np.linspace(0.0, x_end, int(x_end / 0.02) + 1), [x_load, x_end])
    smooth = np.column_stack([x, CRIMP_AMPLITUDE * np.sin(2 * np.pi * x / CRIMP_WAVELENGTH)])
    return {"polyline": solve(chain[:, :2], load_bead, len(chain) - 1),
            "smooth": solve(smooth, int(np.argmin(np.abs(x - x_load))), len(x) - 1)}


# -- scenes --------------------------------------------------------------------------------

def cantilever(coeffs: Coefficients, workdir: Path) -> list[Check]:
    """Clamped–free straight fibre, tip force F: δ = F·L³/(3·E·I)."""
    b = coeffs.bead_spacing
    n = int(round(BEAM_LENGTH / b)) + 1
    L = (n - 1) * b
    force = 0.01 * L * 3 * coeffs.bending_rigidity / L**3      # δ/L = 1 %: linear regime
    gamma, steps = _relaxation(coeffs, _beam_omega(coeffs, L, 1.875))
    thermo = _run(workdir, f"cantilever_b{b:g}", [_straight(n, b)], coeffs, [
        "group clamp id 1", "group free subtract all clamp", f"group tip id {n}",
        f"fix load tip addforce 0 {force:.17g} 0", f"fix drag free viscous {gamma:.17g}",
        f"variable tip_y equal y[{n}]",
    ], {"tip_y": "v_tip_y"}, steps, integrate="free")
    theory = force * L**3 / (3 * coeffs.bending_rigidity)
    return [_check("cantilever", "tip deflection [d]", coeffs, theory,
                   thermo["tip_y"].iloc[-1], BEAM_TOLERANCE, _static_note(thermo["tip_y"]))]


def _three_point(coeffs: Coefficients, workdir: Path, chain: np.ndarray, name: str):
    n = len(chain)
    mid = n // 2
    L = float(chain[-1, 0] - chain[0, 0])
    force = 0.01 * L * 48 * coeffs.bending_rigidity / L**3
    gamma, steps = _relaxation(coeffs, _beam_omega(coeffs, L, math.pi))
    thermo = _run(workdir, name, [chain], coeffs, [
        "group pin id 1", f"group roller id {n}", f"group load id {mid + 1}",
        "fix pin pin setforce 0 0 0", "fix roller roller setforce NULL 0 0",
        f"fix load load addforce 0 {-force:.17g} 0", f"fix drag all viscous {gamma:.17g}",
        f"variable mid_dy equal y[{mid + 1}]-{chain[mid, 1]:.17g}",
    ], {"mid_dy": "v_mid_dy"}, steps)
    return force, L, mid, thermo


def three_point_straight(coeffs: Coefficients, workdir: Path) -> list[Check]:
    """Simply supported straight fibre, central force F: δ = F·L³/(48·E·I)."""
    b = coeffs.bead_spacing
    n = 2 * int(round(BEAM_LENGTH / (2 * b))) + 1
    force, L, _, thermo = _three_point(coeffs, workdir, _straight(n, b), f"3pb_straight_b{b:g}")
    theory = force * L**3 / (48 * coeffs.bending_rigidity)
    return [_check("three-point bending, straight", "midspan deflection [d]", coeffs, theory,
                   -thermo["mid_dy"].iloc[-1], BEAM_TOLERANCE, _static_note(thermo["mid_dy"]))]


def _crimp(coeffs: Coefficients, length: float) -> np.ndarray:
    b = coeffs.bead_spacing
    chain = sine_crimp(int(length / b) * 2, b, CRIMP_AMPLITUDE, CRIMP_WAVELENGTH)
    # Cut at the last bead before the projected length, keeping an odd count for a midpoint.
    n = int(np.searchsorted(chain[:, 0], length)) | 1
    return chain[:n]


def _crimp_checks(scene: str, quantity: str, coeffs: Coefficients, theory: dict[str, float],
                  measured: float, note: str, expect_fail: bool = False) -> list[Check]:
    """The model's check against the frame on the bead polyline, and the sampling error
    against the smooth fibre as information (see :func:`_crimp_frames`)."""
    return [_check(scene, quantity, coeffs, theory["polyline"], measured, BEAM_TOLERANCE,
                   note or "theory: Euler-Bernoulli frame on the bead polyline (numpy)",
                   expect_fail=expect_fail),
            _check(scene, quantity.replace("[", "vs smooth sine ["), coeffs, theory["smooth"],
                   measured, None, "information: sampling of the sine by beads at spacing b")]


def three_point_crimped(coeffs: Coefficients, workdir: Path) -> list[Check]:
    """Simply supported crimped fibre, central force: vs numpy Euler–Bernoulli frames."""
    b = coeffs.bead_spacing
    chain = _crimp(coeffs, BEAM_LENGTH)
    force, _, mid, thermo = _three_point(coeffs, workdir, chain, f"3pb_crimped_b{b:g}")
    frames = _crimp_frames(coeffs, chain, mid, (0.0, -force, 0.0))
    return _crimp_checks("three-point bending, crimped", "midspan deflection [d]", coeffs,
                         {k: -uv[1] for k, uv in frames.items()}, -thermo["mid_dy"].iloc[-1],
                         _static_note(thermo["mid_dy"]))


#: End displacement of the crimp extension scene / span. Linear theory needs it small: the
#: crimp straightens and stiffens under load, and the bpm chain's secant compliance was
#: measured 6 % below the linear frame's at 1e-3, 1.2 % at 1e-4 and 0.14 % at 1e-5 (b = d).
CRIMP_EXTENSION = 1e-5


def crimp_extension(coeffs: Coefficients, workdir: Path) -> list[Check]:
    """Crimped fibre pulled along its axis (pin–roller): compliance vs numpy frames.

    The chain is perturbed out of plane by 0.001 d so that a zero-energy unbending mode,
    if the model has one, is excited: the ``angle`` representation fails this check.
    """
    b = coeffs.bead_spacing
    chain = _crimp(coeffs, 2.5 * BEAM_LENGTH)
    n = len(chain)
    frames = _crimp_frames(coeffs, chain, n - 1, (1.0, 0.0, 0.0))
    compliance = {k: uv[0] for k, uv in frames.items()}   # end displacement per unit force
    rng = np.random.default_rng(1)
    chain = chain.copy()
    # Perturb interior beads out of plane, then restore exact bond lengths along the chain.
    chain[1:-1, 2] += 1e-3 * rng.standard_normal(n - 2)
    for i in range(1, n):
        step = chain[i] - chain[i - 1]
        chain[i] = chain[i - 1] + step * (b / np.linalg.norm(step))
    span = float(chain[-1, 0] - chain[0, 0])
    force = CRIMP_EXTENSION * span / compliance["polyline"]
    # Slowest modes: the crimp spring k = 1/compliance against the chain's mass, and the
    # chain's own bending between the supports (in and out of plane).
    chain_mass = coeffs.mass_per_length * (n - 1) * b
    omega = min(math.sqrt(1.0 / compliance["polyline"] / (chain_mass / 3)),
                _beam_omega(coeffs, span, math.pi))
    gamma, steps = _relaxation(coeffs, omega)
    thermo = _run(workdir, f"crimp_extension_{coeffs.representation}_b{b:g}", [chain], coeffs, [
        "group pin id 1", f"group end id {n}",
        "fix pin pin setforce 0 0 0", "fix roller end setforce NULL 0 0",
        f"fix pull end addforce {force:.17g} 0 0", f"fix drag all viscous {gamma:.17g}",
        f"variable end_dx equal x[{n}]-{chain[-1, 0]:.17g}",
    ], {"end_dx": "v_end_dx"}, steps, allow_inexact=True)
    is_angle = coeffs.representation == "angle"
    note = _static_note(thermo["end_dx"]) if not is_angle else ""
    return _crimp_checks("crimped fibre extension", "axial compliance [d/force]", coeffs,
                         compliance, thermo["end_dx"].iloc[-1] / force, note,
                         expect_fail=is_angle)


def euler_buckling(coeffs: Coefficients, workdir: Path) -> list[Check]:
    """Pinned column under P = Pcr/2 with a small central lateral force Q: the measured
    amplification δ(P)/δ(0) = χ(u)/χ(0), χ(u) = 3(tan u − u)/u³, u = (π/2)√(P/Pcr)
    (Timoshenko's beam-column), is inverted for Pcr and compared with π²·E·I/L²."""
    b = coeffs.bead_spacing
    n = 2 * int(round(BEAM_LENGTH / (2 * b))) + 1
    L = (n - 1) * b
    pcr = math.pi**2 * coeffs.bending_rigidity / L**2
    q = 1e-3 * L * 48 * coeffs.bending_rigidity / L**3
    deflections = {}
    for label, load in (("lateral", 0.0), ("column", 0.5 * pcr)):
        omega = _beam_omega(coeffs, L, math.pi) * math.sqrt(1 - load / pcr)
        gamma, steps = _relaxation(coeffs, omega)
        thermo = _run(workdir, f"buckling_{label}_b{b:g}", [_straight(n, b)], coeffs, [
            "group pin id 1", f"group roller id {n}", f"group mid id {n // 2 + 1}",
            "fix pin pin setforce 0 0 0", "fix roller roller setforce NULL 0 0",
            f"fix axial roller addforce {-load:.17g} 0 0",
            f"fix lateral mid addforce 0 {q:.17g} 0", f"fix drag all viscous {gamma:.17g}",
            f"variable mid_y equal y[{n // 2 + 1}]",
        ], {"mid_y": "v_mid_y"}, steps)
        deflections[label] = (thermo["mid_y"].iloc[-1], _static_note(thermo["mid_y"]))
    ratio = deflections["column"][0] / deflections["lateral"][0]

    def chi(u):
        return 3 * (math.tan(u) - u) / u**3

    p = 0.5 * pcr
    estimate = brentq(lambda pc: chi(0.5 * math.pi * math.sqrt(p / pc)) - ratio, p * 1.01,
                      p * 100)
    note = deflections["column"][1] or deflections["lateral"][1]
    return [_check("Euler buckling", "critical load [E_f d^2]", coeffs, pcr, estimate,
                   BUCKLING_TOLERANCE, note)]


def crossed_fibres(coeffs: Coefficients, workdir: Path) -> list[Check]:
    """Two straight fibres crossing at right angles, pressed by δ: total contact force vs
    crossed-cylinder Hertz. At the bead-aligned registry the bead pair at the crossing
    carries the contact; averaged over registries the bead chain is bumpy (informational)."""
    b = coeffs.bead_spacing
    n = 2 * int(round(5.0 / b)) + 1
    mid = n // 2
    checks = []
    cases = [(delta, 0.0, 0.0) for delta in (0.005, 0.02, 0.05)]
    offsets = [(u, v) for u in np.arange(4) * b / 4 for v in np.arange(4) * b / 4]
    cases += [(0.05, u, v) for u, v in offsets]
    registry = []
    for k, (delta, u, v) in enumerate(cases):
        a = _straight(n, b) - [mid * b + u, 0, 0]
        c = _straight(n, b)[:, [1, 0, 2]] - [0, mid * b + v, 0] + [0, 0, 1.0 - delta]
        thermo = _run(workdir, f"crossed_b{b:g}_{k}", [a, c], coeffs, [
            f"group top id {n + 1}:{2 * n}", "compute top_f top reduce sum fz",
        ], {"fz_top": "c_top_f"}, 0, integrate=None, thermo_every=1)
        measured = thermo["fz_top"].iloc[-1]
        theory = crossed_fibre_force(delta, coeffs.poisson_ratio,
                                     coeffs.wall_modulus)
        if u == 0.0 and v == 0.0 and k < 3:
            checks.append(_check("crossed fibres", f"contact force at overlap {delta:g} d",
                                 coeffs, theory, measured, HERTZ_TOLERANCE))
        else:
            registry.append(measured / theory)
    checks.append(_check("crossed fibres", "force at 0.05 d, mean over bead registries",
                         coeffs, 1.0, float(np.mean(registry)), None,
                         f"min {min(registry):.3g}, max {max(registry):.3g} of theory: "
                         "bead chains are bumpy at the scale b"))
    return checks


def fibre_on_wall(coeffs: Coefficients, workdir: Path) -> list[Check]:
    """A straight fibre pressed by δ into a flat Hertz wall: total force = n beads ×
    (4/3)·E*·√(d/2)·δ^{3/2}, pushing the fibre away from the wall (sign check)."""
    b = coeffs.bead_spacing
    n = int(round(10.0 / b)) + 1
    checks = []
    for delta in (0.01, 0.05):
        chain = _straight(n, b) + [0, 0, 0.5 - delta]
        thermo = _run(workdir, f"wall_b{b:g}_{delta:g}", [chain], coeffs, [
            *deckmod.wall_lines(coeffs, "floor", "zplane 0 NULL"),
            "compute all_f all reduce sum fz",
        ], {"fz": "c_all_f"}, 0, integrate=None, thermo_every=1)
        theory = n * crossed_fibre_force(delta, coeffs.poisson_ratio, coeffs.wall_modulus)
        checks.append(_check("fibre on a wall", f"wall force at overlap {delta:g} d", coeffs,
                             theory, thermo["fz"].iloc[-1], HERTZ_TOLERANCE))
    return checks


def _drag(workdir: Path, name: str, coeffs: Coefficients, fibres: list[np.ndarray],
          lines: list[str], amplitude: float, distance: float | None) -> pd.DataFrame:
    """Two periods of x = A·sin(2πt/T) for group ``mover`` (the scene's ``lines`` define
    it and the variables ``ft``, ``fn``, the tangential and normal force it feels): at a
    fixed height, or, with
    ``distance`` D, on the circle that keeps its contact's centre distance at D (z drops
    by D − √(D² − x²)). Returns the thermo, one row per 5 steps."""
    omega = 2 * math.pi / FRICTION_PERIOD
    if distance is None:
        z, vz = "0.0", "0.0"
    else:
        z = f"sqrt({distance:.17g}^2-v_px^2)-{distance:.17g}"
        vz = f"-v_px*v_vx/sqrt({distance:.17g}^2-v_px^2)"
    steps = int(math.ceil(2 * FRICTION_PERIOD / coeffs.timestep))
    motion = [f"variable px equal {amplitude:.17g}*sin({omega:.17g}*time)",
              f"variable vx equal {amplitude * omega:.17g}*cos({omega:.17g}*time)",
              f"variable pz equal {z}", f"variable vz equal {vz}", "variable zero equal 0.0",
              "fix drive mover move variable v_px v_zero v_pz v_vx v_zero v_vz"]
    return _run(workdir, name, fibres, coeffs, [*lines, *motion],
                {"x": "v_px", "ft": "v_ft", "fn": "v_fn"}, steps, integrate=None,
                thermo_every=5)


def _friction_checks(scene: str, coeffs: Coefficients, thermo: pd.DataFrame, mu: float,
                     normal: float, stiffness: float, amplitude: float,
                     stick: pd.DataFrame) -> list[Check]:
    """Coulomb slip, Mindlin stick and the dissipation of a closed cycle of one drag."""
    t, x, ft = thermo["time"].to_numpy(), thermo["x"].to_numpy(), thermo["ft"].to_numpy()
    cap = mu * normal
    # Virgin loading from x = 0: elastic until x = μN/k_t; the samples below half of it.
    early = (t < FRICTION_PERIOD / 4) & (np.abs(ft) < 0.5 * cap) & (x > 0)
    slope = float(np.polyfit(x[early], -ft[early], 1)[0])
    cycle = t >= FRICTION_PERIOD - 1e-9          # the second, steady cycle
    work = float(np.trapezoid(-ft[cycle], x[cycle]))
    slip = 4 * cap * (amplitude - cap / stiffness)
    small = float(stick["x"].abs().max())
    stick_work = float(np.trapezoid(-stick["ft"].to_numpy(), stick["x"].to_numpy()))
    return [
        _check(scene, "sliding force / (mu N)", coeffs, 1.0,
               float(np.abs(ft).max()) / cap, SLIP_TOLERANCE,
               f"mu = {mu:g}, N = {normal:.4g} E_f d^2 at overlap {FRICTION_OVERLAP:g} d"),
        _check(scene, "stick stiffness k_t [E_f d]", coeffs, stiffness, slope,
               STICK_TOLERANCE, "Mindlin 8 G* sqrt(R delta), from the virgin loading"),
        _check(scene, "work of a closed drag cycle [E_f d^3]", coeffs, slip, work,
               DISSIPATION_TOLERANCE, "theory: mu N x the sliding path, "
               "4 mu N (A - mu N / k_t)"),
        Check(scene, "stick below mu N: cycle work / (4 mu N A)", coeffs.bead_spacing,
              coeffs.representation, 0.0, abs(stick_work) / (4 * cap * small),
              DISSIPATION_TOLERANCE,
              bool(abs(stick_work) <= DISSIPATION_TOLERANCE * 4 * cap * small
                   and float(stick["ft"].abs().max()) < cap),
              f"a drag of amplitude {small:.3g} d < mu N / k_t stays stuck: "
              "no slip, no dissipation"),
    ]


def friction(coeffs: Coefficients, workdir: Path) -> list[Check]:
    """Coulomb friction of a fibre on a punch and of two crossed fibres, μ = 0.5: each
    contact held at overlap δ (constant normal force N) and dragged back and forth by
    A = 2.5·μN/k_t, twice. The tangential force rises with Mindlin's stiffness
    k_t = 8·G*·√(R·δ), slides at μ·N, and a closed cycle dissipates μ·N times the
    sliding path, 4·μN·(A − μN/k_t); a drag of ½·μN/k_t sticks and dissipates nothing.
    On the punch (``fix wall/gran/region``, as the compression's) the fibre slides along
    x; the crossed fibres keep their centre distance on a circle, and forces are taken
    along and across the line of centres."""
    mu = FRICTION_MU
    fc = Coefficients(**{**coeffs.to_dict(), "friction": mu, "wall_friction": mu})
    b, delta = coeffs.bead_spacing, FRICTION_OVERLAP
    checks = []
    # A fibre along y on the punch z = 0, every bead pressed by δ.
    n = int(round(5.0 / b)) + 1
    chain = _straight(n, b)[:, [1, 0, 2]] + [0, 0, 0.5 - delta]
    normal = n * crossed_fibre_force(delta, coeffs.poisson_ratio, coeffs.wall_modulus)
    k_t = n * float(mindlin_stiffness(delta, BEAD_WALL_RADIUS, coeffs.wall_modulus,
                                      coeffs.poisson_ratio))
    wall = ["group mover type 1", "region floor plane 0 0 0 0 0 1 side in",
            f"fix floor all wall/gran/region {deckmod.wall_contact(fc)} region floor contacts",
            "compute floor_fx all reduce sum f_floor[2]",
            "compute floor_fz all reduce sum f_floor[4]",
            "variable ft equal c_floor_fx", "variable fn equal c_floor_fz"]
    amplitude = 2.5 * mu * normal / k_t
    runs = [_drag(workdir, f"friction_wall_b{b:g}_{k}", fc, [chain], wall, a, None)
            for k, a in enumerate((amplitude, 0.5 * mu * normal / k_t))]
    checks += _friction_checks("friction on a punch", coeffs, runs[0], mu, normal, k_t,
                               amplitude, runs[1])
    # Two fibres crossing at right angles, bead on bead at the crossing: the top one
    # (along y) is dragged along the bottom one (along x).
    m = 2 * int(round(3.0 / b)) + 1
    mid = m // 2
    bottom = _straight(m, b) - [mid * b, 0, 0]
    top = _straight(m, b)[:, [1, 0, 2]] - [0, mid * b, 0] + [0, 0, 1.0 - delta]
    normal = crossed_fibre_force(delta, coeffs.poisson_ratio, coeffs.wall_modulus)
    k_t = float(mindlin_stiffness(delta, BEAD_PAIR_RADIUS, coeffs.contact_modulus,
                                  coeffs.poisson_ratio))
    # The force on the top fibre along the line of centres (x, z) and across it.
    pair = [f"group mover id {m + 1}:{2 * m}",
            "compute top_fx mover reduce sum fx", "compute top_fz mover reduce sum fz",
            f"variable cz equal sqrt({1 - delta:.17g}^2-v_px^2)",
            f'variable fn equal "(c_top_fx*v_px + c_top_fz*v_cz)/{1 - delta:.17g}"',
            f'variable ft equal "(c_top_fx*v_cz - c_top_fz*v_px)/{1 - delta:.17g}"']
    amplitude = 2.5 * mu * normal / k_t
    runs = [_drag(workdir, f"friction_pair_b{b:g}_{k}", fc, [bottom, top], pair, a,
                  1.0 - delta) for k, a in enumerate((amplitude, 0.5 * mu * normal / k_t))]
    measured_n = float(runs[0]["fn"].iloc[0])
    checks.append(_check("friction between fibres", "normal force held [E_f d^2]", coeffs,
                         normal, measured_n, HERTZ_TOLERANCE,
                         "the bead pair at the crossing, bead-aligned"))
    checks += _friction_checks("friction between fibres", coeffs, runs[0], mu, measured_n,
                               k_t, amplitude, runs[1])
    return checks


def energy_conservation(coeffs: Coefficients, workdir: Path) -> list[Check]:
    """Free straight fibre set vibrating by a half-sine transverse velocity, no damping,
    5000 steps: drift of ke + pe relative to the vibration energy. Only the ``angle`` representation
    tallies potential energy (bpm bonds report none)."""
    if coeffs.representation != "angle":
        return []
    b = coeffs.bead_spacing
    n = int(round(BEAM_LENGTH / b)) + 1
    thermo = _run(workdir, f"energy_b{b:g}", [_straight(n, b)], coeffs, [
        "variable shape atom 1e-3*sin(PI*(x/%.17g))" % ((n - 1) * b),
        "velocity all set 0 v_shape 0",
        "velocity all zero linear",
    ], {"pe": "pe"}, 5000, thermo_every=50)
    total = thermo["ke"] + thermo["pe"]
    scale = float(thermo["ke"].iloc[0])
    drift = float(np.max(np.abs(total - total.iloc[0])) / scale)
    return [Check("energy conservation", "max |ΔE| / E_vibration", b, coeffs.representation,
                  0.0, drift, ENERGY_TOLERANCE, drift <= ENERGY_TOLERANCE,
                  f"{len(thermo)} samples over 5000 steps at dt = {coeffs.timestep:g}")]


def stable_timestep(coeffs: Coefficients, workdir: Path) -> list[Check]:
    """Largest dt/b for which a free fibre with random velocities keeps its kinetic energy
    bounded over 2000 undamped steps; passes if the default dt is at least 3× below it."""
    b = coeffs.bead_spacing
    n = int(round(10.0 / b)) + 1
    chain = sine_crimp(n, b, CRIMP_AMPLITUDE, CRIMP_WAVELENGTH) if \
        coeffs.representation == "bpm" else _straight(n, b)
    stable = 0.0
    for fraction in np.round(np.arange(0.1, 1.51, 0.1), 2):
        trial = Coefficients(**{**coeffs.to_dict(), "timestep": float(fraction * b)})
        try:
            thermo = _run(workdir, f"dt_{coeffs.representation}_b{b:g}_{fraction:g}", [chain],
                          trial, ["velocity all create 1e-4 12345 dist gaussian"],
                          {}, 2000, thermo_every=20)
        except LammpsRunError:      # a blow-up (NaN, lost atoms) is the answer here
            break
        if thermo["ke"].max() > 100 * thermo["ke"].iloc[0]:
            break
        stable = float(fraction)
    default = coeffs.timestep / b
    return [Check("stable timestep", "largest stable dt / b (theory: default)", b,
                  coeffs.representation, default, stable, 3.0, stable >= 3 * default,
                  "ratio = safety factor of the default; passes if >= 3 (tolerance)")]


SCENES: dict[str, Callable[[Coefficients, Path], list[Check]]] = {
    "cantilever": cantilever,
    "three_point_straight": three_point_straight,
    "three_point_crimped": three_point_crimped,
    "crimp_extension": crimp_extension,
    "euler_buckling": euler_buckling,
    "crossed_fibres": crossed_fibres,
    "fibre_on_wall": fibre_on_wall,
    "friction": friction,
    "energy_conservation": energy_conservation,
    "stable_timestep": stable_timestep,
}


def run_verification(bead_spacings=(0.5, 1.0), scenes=None, workdir=None,
                     params: ModelParameters | None = None) -> pd.DataFrame:
    """Run the verification scenes for each bead spacing and both representations where
    they apply; returns the table (one row per check)."""
    names = list(SCENES) if scenes is None else list(scenes)
    with tempfile.TemporaryDirectory(prefix="wadsim-verify-") as tmp:
        root = Path(workdir) if workdir else Path(tmp)
        rows = []
        for b in bead_spacings:
            base = params or ModelParameters()
            bpm = calibrate(b, ModelParameters(**{**base.to_dict(), "representation": "bpm"}))
            angle = calibrate(b, ModelParameters(**{**base.to_dict(),
                                                    "representation": "angle",
                                                    "allow_inexact": True}))
            for name in names:
                rows += SCENES[name](bpm, root)
                if name in ("crimp_extension", "energy_conservation", "stable_timestep"):
                    rows += SCENES[name](angle, root)
    table = pd.DataFrame([{**asdict(r), "ratio": r.ratio, "as_expected": r.as_expected}
                          for r in rows])
    return table[["scene", "quantity", "bead_spacing", "representation", "theory", "measured",
                  "ratio", "tolerance", "passed", "expected", "as_expected", "note"]]
