"""Bead-chain fibre mechanics: every coefficient of the LAMMPS model, derived in one place.

Reduced units: fibre diameter d = 1, Young's modulus E_f = 1, fibre mass density ρ_f = 1;
time is in units of d·√(ρ_f/E_f) (the time sound takes to cross one diameter).

A fibre is a chain of beads of diameter d at bond length b along its centreline. Its
cross-section is the fibre's, not the bead's: A = πd²/4, I = πd⁴/64, J = 2I, G = E/(2(1+ν)).

Two representations (the ``representation`` knob):

``bpm`` (default)
    ``bond_style bpm/rotational``: each bond stores its rest length *and orientation* when
    the first run is set up, so the generated crimp is stress-free and has no zero-energy
    mode. Stiffnesses of a bond of length b as an Euler–Bernoulli beam element:
    K_r = E·A/b (axial), K_s = 12·E·I/b³ (shear of the element with clamped ends),
    K_b = E·I/b (bending), K_t = G·J/b (torsion).
``angle``
    Harmonic bonds and ``angle_style cosine/shift``. Angle potentials fix only the size of
    each bend, so a crimped chain can unbend by rotating about its bonds at no energy cost
    (a dihedral zero mode); it is exact only for straight fibres, and refused for crimped
    ones unless ``allow_inexact=True``. Bond E = K(r − b)² with K = E·A/(2b); angle
    E = −(U/2)[1 + cos(θ − θ0)] ≈ const + (U/4)(θ − θ0)² matches the beam's E·I/(2b)·Δθ²
    for U = 2·E·I/b.

Contacts are Hertz (``pair_style granular``, ``hertz/material``), which for
two spheres of radii R1, R2 gives F = (4/3)·E_eff·√R_eff·δ^{3/2}, with
E_eff = E/(2(1−ν²)) for one material. Two fibres crossing at right angles touch like a
sphere of radius d/2 on a flat, F = (4/3)·E*·√(d/2)·δ^{3/2} with E* = E_f/(2(1−ν²)); two
beads have R_eff = d/4 instead, so the pair modulus is E_f·√2 to make the bead pair at the
crossing give the fibre law. A bead on a wall already has R_eff = d/2: walls use E_f.

They are frictionless unless ``friction`` (bead pairs) or ``wall_friction`` is set; then
Mindlin's tangential spring k_t = 8·G*·a, a = √(R_eff·δ), G* = E/(4(2−ν)(1+ν)), holds each
contact's tangential displacement, and its force is capped at μ·F_n (Coulomb slip). The
√2 of the pair modulus scales G* by √2 while a is √2 smaller than the crossed fibres', so
the bead pair's k_t is the crossed fibres' as well.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import ClassVar

from ..errors import InputError
from ..validation import Range, check_ranges
from ..validation import check_range as _check_range

REPRESENTATIONS = ("bpm", "angle")
FIBRE_DIAMETER = 1.0
FIBRE_MODULUS = 1.0
FIBRE_DENSITY = 1.0
#: Default timestep as a fraction of the bead spacing (time units per d). The measured
#: stability limit is ~0.6·b for bpm chains (``wadsim verify``), so 0.1·b leaves a margin
#: of ~6 for contacts and walls stiffening the system.
TIMESTEP_FRACTION = 0.1
#: Bead spacings the contact exclusion handles: special_bonds removes pair contacts up to
#: 1-4 neighbours (3 bonds); the 5th bead along a straight fibre (4b away) must then not
#: touch, so 4b > d, with a margin for bending (overlap needs curvature radius < ~0.6 d at
#: b = 0.3 d).
#: The default timestep is this much shorter with friction (``friction`` or
#: ``wall_friction`` above 0). Measured on smoke-scale wads at b = d (docs/friction.md):
#: with μ = μ_wall = 0.3, and a denser wad at 0.4, a bead was driven into another during a
#: ramp at ρ·d² 0.30–0.34 in four of four runs at 0.1·b (runs that stopped at 0.294 went
#: through); at 0.05·b both scenes ran on (one smoke seed stopped later, at 0.39, where
#: the contacts approach the limit of a sound Hertz overlap). It costs 1.3× per run.
FRICTION_TIMESTEP_FACTOR = 0.5
MIN_BEAD_SPACING = 0.3
MAX_BEAD_SPACING = 1.0
#: Largest bond damping ratio ζ allowed (see ``ModelParameters.bond_damping``).
MAX_BOND_DAMPING = 0.2


@dataclass(frozen=True)
class ModelParameters:
    """Knobs of the fibre model (each trades accuracy for speed; see the benchmark issue).

    Attributes
    ----------
    representation : str
        ``"bpm"`` (default, exact for crimped fibres) or ``"angle"`` (faster; exact only for
        straight fibres).
    poisson_ratio : float
        ν of the fibre material, in E_eff of contacts and in G = E/(2(1+ν)).
    axial_stiffness_scale : float
        Multiplies E·A: lowering it softens the axial springs (larger stable timestep) where
        bending dominates.
    contact_modulus_scale : float
        Multiplies the contact modulus relative to E_f.
    timestep : float or None
        Timestep [d·√(ρ_f/E_f)]; ``None`` means ``timestep_fraction``·b, halved with
        friction (``FRICTION_TIMESTEP_FACTOR``).
    timestep_fraction : float
        Timestep per bead spacing when ``timestep`` is None.
    allow_inexact : bool
        Allow the ``angle`` representation for crimped fibres (to measure its error).
    friction : float
        Coulomb friction coefficient μ between fibres; 0 (the default) is the paper's
        frictionless model. Above 0 contacts get Mindlin's tangential spring, capped at
        μ·N, with its contact history; the default timestep is then halved.
    wall_friction : float
        The same between fibres and the punches and lateral walls.
    bond_damping : float or None
        Damping ratio ζ of each bpm bond's four springs (stretch, shear, bend, twist);
        ``None`` means 0.05 for b < d with a viscous hold (``relaxation``,
        ``ramp_relaxation`` or the protocol check's second hold), else 0
        (``wadsim.scene.derived_bond_damping``; here, outside a scene, 0). A drag on the
        relative motion of the two beads a bond joins, it vanishes at rest and leaves a
        fibre's rigid motion and its slow bending free. The bead chain's fastest modes,
        a zig-zag of neighbouring beads, are otherwise damped only by the relaxation; a
        drag weak enough for the wad's slowest wave leaves them free, and one of them
        grew within a hold until its beads were driven into each other (the fair scene at
        ρ·d² 0.164, viscous holds, dt 0.4·b and 0.2·b alike; the smoke wad at b = d/2,
        seed 3, in the protocol check's viscous hold); ζ = 0.05 damped it
        (docs/relaxation.md, docs/limits.md). ``bpm`` only. Bounded well below 0.5: at
        ζ ≈ 0.5 a bond's damping itself went unstable at dt = 0.4·b within ten steps.

    Each key's allowed values are declared once, in :attr:`RANGES`.
    """

    #: The allowed values of each numeric key: what the checks enforce and docs/keys.md
    #: prints (ν stops short of the incompressible 1/2).
    RANGES: ClassVar[dict[str, Range]] = {
        "poisson_ratio": Range(0.0, 0.499),
        "axial_stiffness_scale": Range(0.0, 1.0, lo_open=True),
        "contact_modulus_scale": Range(1e-3, 1e3),
        "timestep": Range(0.0, 1.0, lo_open=True, unit=" d·sqrt(rho_f/E_f)"),
        "timestep_fraction": Range(0.0, 1.0, lo_open=True),
        "friction": Range(0.0, 10.0),
        "wall_friction": Range(0.0, 10.0),
        "bond_damping": Range(0.0, MAX_BOND_DAMPING),
    }

    representation: str = "bpm"
    poisson_ratio: float = 0.3
    axial_stiffness_scale: float = 1.0
    contact_modulus_scale: float = 1.0
    timestep: float | None = None
    timestep_fraction: float = TIMESTEP_FRACTION
    allow_inexact: bool = False
    friction: float = 0.0
    wall_friction: float = 0.0
    bond_damping: float | None = None

    def __post_init__(self) -> None:
        if self.representation not in REPRESENTATIONS:
            raise InputError(f"representation must be one of {REPRESENTATIONS}, "
                             f"got {self.representation!r}")
        check_ranges(self, self.RANGES)
        if not isinstance(self.allow_inexact, bool):
            raise InputError(f"allow_inexact must be true or false, got {self.allow_inexact!r}")
        if self.bond_damping and self.representation != "bpm":
            raise InputError("bond_damping needs representation = 'bpm' (the angle "
                             f"representation's bonds have no damping), got "
                             f"{self.bond_damping}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Coefficients:
    """Every number the LAMMPS model uses, in reduced units (see the module docstring)."""

    bead_spacing: float
    representation: str
    area: float
    second_moment: float
    polar_moment: float
    shear_modulus: float
    axial_rigidity: float        # E·A, after axial_stiffness_scale
    bending_rigidity: float      # E·I
    mass_per_length: float       # ρ_f·A
    bead_mass: float             # ρ_f·A·b
    bead_density: float          # data-file density giving bead_mass for a sphere of d
    bond_kr: float
    bond_ks: float
    bond_kt: float
    bond_kb: float
    harmonic_k: float
    cosine_shift_u: float
    contact_modulus: float       # E given to pair granular (bead pairs)
    wall_modulus: float          # E given to wall/gran fixes
    poisson_ratio: float
    timestep: float
    # Coulomb μ of bead pairs and of walls; build records written before friction lack them.
    friction: float = 0.0
    wall_friction: float = 0.0
    # bpm bond damping (bond_coeff's gamma_n, gamma_s, gamma_r, gamma_t); records written
    # before bond_damping lack them.
    bond_gn: float = 0.0
    bond_gs: float = 0.0
    bond_gr: float = 0.0
    bond_gt: float = 0.0

    @property
    def frictional(self) -> bool:
        """Contacts between beads carry Mindlin's tangential spring (μ > 0): the pair
        style, the contact dumps and the guards follow from this one test."""
        return self.friction > 0

    @property
    def walls_frictional(self) -> bool:
        """The punches and lateral walls hold beads by friction (μ_wall > 0)."""
        return self.wall_friction > 0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "Coefficients":
        """The coefficients as :meth:`to_dict` wrote them (a run's build record)."""
        return cls(**data)


#: The largest stable timestep measured on free chains, per bead spacing (``wadsim verify``:
#: 0.5-0.7·b for bpm chains, set by the bead rotations; ≥ 1·b for angle chains).
STABLE_TIMESTEP_FRACTION = {"bpm": 0.5, "angle": 1.0}
#: Contacts and walls stiffen a wad, so a timestep above this fraction of that limit is
#: warned about: 0.4·b for bpm, the largest timestep run on wads and woodpiles (b = d/2 and
#: d, up to 30,000 beads), where no run blew up and S stayed within the noise floor
#: (docs/benchmarks.md, docs/relaxation.md). Above it nothing has been measured.
WARNED_TIMESTEP_SHARE = 0.8


def timestep_warning(coeffs: "Coefficients") -> str | None:
    """What is wrong with the calibrated timestep, or None: above
    :data:`WARNED_TIMESTEP_SHARE` of the stable limit of free chains at this spacing. The
    timestep policy is here whole: its default (``timestep_fraction``, halved with
    friction, in :func:`calibrate`) and this limit."""
    limit = STABLE_TIMESTEP_FRACTION[coeffs.representation] * coeffs.bead_spacing
    # A relative margin, so that the timestep the limit allows does not warn by rounding.
    if coeffs.timestep <= WARNED_TIMESTEP_SHARE * limit * (1 + 1e-9):
        return None
    return (f"timestep {coeffs.timestep:g} is {coeffs.timestep / limit:.0%} of the "
            f"stable limit of free {coeffs.representation} chains at this bead "
            f"spacing ({limit:g}); contacts stiffen the wad, and the run may blow "
            f"up or report frames settled that only the damping held still: keep "
            f"it at most {WARNED_TIMESTEP_SHARE * limit:g}")


def check_bead_spacing(b: float) -> float:
    return _check_range("bead_spacing", b, MIN_BEAD_SPACING, MAX_BEAD_SPACING,
                        unit=" d (contact exclusion reaches 1-4 neighbours)")


def calibrate(bead_spacing: float, params: ModelParameters | None = None) -> Coefficients:
    """Coefficients of a bead chain of bond length ``bead_spacing`` [d].

    Formulas (E = E_f = 1, ρ_f = 1, d = 1 unless scaled):
    A = πd²/4, I = πd⁴/64, J = 2I, G = E/(2(1+ν));
    bead mass m = ρ_f·A·b (mass per length of the fibre, not the bead's volume), i.e. a
    data-file density m / (πd³/6);
    bpm: K_r = s_a·E·A/b, K_s = 12·E·I/b³, K_b = E·I/b, K_t = G·J/b;
    angle: harmonic K = s_a·E·A/(2b), cosine/shift U = 2·E·I/b;
    contacts: E_pair = √2·s_c·E_f (bead pair, R_eff = d/4, corrected to the crossed-cylinder
    R = d/2), E_wall = s_c·E_f (sphere on flat, R_eff = d/2);
    timestep dt = f·b unless given (f/2 with friction);
    friction μ and μ_wall as given (Mindlin's k_t comes from E and ν inside LAMMPS);
    bond damping (:func:`bond_damping_coefficients`).
    """
    p = params or ModelParameters()
    b = check_bead_spacing(bead_spacing)
    d, e, rho = FIBRE_DIAMETER, FIBRE_MODULUS, FIBRE_DENSITY
    area = math.pi * d**2 / 4
    inertia = math.pi * d**4 / 64
    polar = 2 * inertia
    shear = e / (2 * (1 + p.poisson_ratio))
    ea = p.axial_stiffness_scale * e * area
    ei = e * inertia
    mass = rho * area * b
    springs = {"bond_kr": ea / b, "bond_ks": 12 * ei / b**3, "bond_kt": shear * polar / b,
               "bond_kb": ei / b}
    return Coefficients(
        bead_spacing=b, representation=p.representation, area=area, second_moment=inertia,
        polar_moment=polar, shear_modulus=shear, axial_rigidity=ea, bending_rigidity=ei,
        mass_per_length=rho * area, bead_mass=mass, bead_density=mass / (math.pi * d**3 / 6),
        **springs, harmonic_k=ea / (2 * b), cosine_shift_u=2 * ei / b,
        contact_modulus=math.sqrt(2) * p.contact_modulus_scale * e,
        wall_modulus=p.contact_modulus_scale * e, poisson_ratio=p.poisson_ratio,
        timestep=p.timestep if p.timestep is not None else p.timestep_fraction * b * (
            FRICTION_TIMESTEP_FACTOR if p.friction > 0 or p.wall_friction > 0 else 1.0),
        friction=p.friction, wall_friction=p.wall_friction,
        **bond_damping_coefficients(p.bond_damping or 0.0, b, mass, springs["bond_kr"],
                                    springs["bond_ks"], springs["bond_kb"],
                                    springs["bond_kt"]))


def bead_moment_of_inertia(mass: float) -> float:
    """Moment of inertia of a bead of ``mass`` about its centre: a solid sphere of
    diameter d, I = m·d²/10 (LAMMPS' own for a bpm/sphere atom)."""
    return 0.1 * mass * FIBRE_DIAMETER**2


def bond_damping_coefficients(zeta: float, b: float, mass: float, kr: float, ks: float,
                              kb: float, kt: float) -> dict[str, float]:
    """bpm/rotational's damping constants for damping ratio ζ of each of a bond's springs.

    Each spring joins two beads of mass m and moment of inertia I
    (:func:`bead_moment_of_inertia`), so
    its relative coordinate has the reduced mass m/2 (I/2) and critical damping
    2·√(k·m/2). LAMMPS (Wang, Alonso-Marroquin & Guo 2015) applies γ_n and γ_s to the
    relative normal and sliding velocities as forces, γ_r as a torque ½·γ_r·b per unit
    relative rolling rate and γ_t as a torque ½·γ_t per unit relative twisting rate,
    hence γ_n = 2ζ√(K_r·m/2), γ_s = 2ζ√(K_s·m/2), γ_r = 4ζ√(K_b·I/2)/b and
    γ_t = 4ζ√(K_t·I/2).
    """
    inertia = bead_moment_of_inertia(mass)
    return {"bond_gn": 2 * zeta * math.sqrt(kr * mass / 2),
            "bond_gs": 2 * zeta * math.sqrt(ks * mass / 2),
            "bond_gr": 4 * zeta * math.sqrt(kb * inertia / 2) / b,
            "bond_gt": 4 * zeta * math.sqrt(kt * inertia / 2)}
