"""The Hertz contact law of the model, written once: for the deck's coefficients, the
wall guards, the analysis' recomputed forces and the verification's theory.

Two elastic bodies of one material (modulus E, Poisson ratio ν) pressed together by an
overlap δ with effective radius R push with F = (4/3)·E*·√R·δ^{3/2}, E* = E/(2(1−ν²)).
This is what ``pair granular hertz/material`` and ``fix wall/gran hertz/material`` apply.
Two fibres crossing at right angles touch like a sphere of radius d/2 on a flat; two beads
of diameter d have R = d/4, which is why the bead-pair modulus is √2·E_f
(:func:`wadsim.model.calibration.calibrate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .calibration import FIBRE_DIAMETER, FIBRE_MODULUS, Coefficients

#: Effective radius of two beads of diameter d [d].
BEAD_PAIR_RADIUS = FIBRE_DIAMETER / 4
#: Effective radius of a bead on a flat wall, and of two crossed fibres [d].
BEAD_WALL_RADIUS = FIBRE_DIAMETER / 2


def effective_modulus(modulus: float, poisson_ratio: float) -> float:
    """E* = E/(2(1−ν²)) of two bodies of the same material."""
    return modulus / (2 * (1 - poisson_ratio**2))


def hertz_stiffness(radius: float, modulus: float, poisson_ratio: float) -> float:
    """k of F = k·δ^{3/2}: (4/3)·E*·√R."""
    return 4.0 / 3.0 * effective_modulus(modulus, poisson_ratio) * math.sqrt(radius)


def hertz_force(overlap, radius: float, modulus: float, poisson_ratio: float):
    """Hertz F = (4/3)·E*·√R·δ^{3/2} for effective radius R and material modulus E."""
    return hertz_stiffness(radius, modulus, poisson_ratio) * overlap ** 1.5


def mindlin_stiffness(overlap, radius: float, modulus: float, poisson_ratio: float):
    """Mindlin's tangential stiffness k_t = 8·G*·√(R·δ) of two bodies of one material,
    G* = E/(4(2−ν)(1+ν)) (``tangential mindlin NULL`` of pair granular and the walls)."""
    shear = modulus / (4 * (2 - poisson_ratio) * (1 + poisson_ratio))
    return 8 * shear * np.sqrt(radius * np.asarray(overlap, dtype=float))


def crossed_fibre_force(overlap, poisson_ratio: float = 0.3, modulus: float = FIBRE_MODULUS):
    """Contact force of two fibres of diameter d crossing at right angles (R = d/2)."""
    return hertz_force(overlap, BEAD_WALL_RADIUS, modulus, poisson_ratio)


def wall_stiffness(coeffs: Coefficients) -> float:
    """k of a bead–wall contact, F = k·δ^{3/2} (R = d/2, the wall modulus)."""
    return hertz_stiffness(BEAD_WALL_RADIUS, coeffs.wall_modulus, coeffs.poisson_ratio)


@dataclass(frozen=True)
class ContactLaw:
    """Frictionless Hertz between two beads of diameter d, as ``pair granular
    hertz/material`` computes it: :func:`hertz_force` with R = d/4 and δ = d − r,
    repulsive along the line of centres.

    ``modulus`` is the pair modulus given to LAMMPS (``Coefficients.contact_modulus``).
    ``friction`` is the pairs' Coulomb μ: above 0 a contact also carries a tangential
    force of at most μ times its normal one, which depends on the contact's history and
    so is not a function of the positions (:meth:`forces` gives the normal part only).
    """

    modulus: float
    poisson_ratio: float
    diameter: float = FIBRE_DIAMETER
    friction: float = 0.0

    @classmethod
    def from_coefficients(cls, coeffs: Coefficients) -> "ContactLaw":
        """The bead-pair law of a run's calibrated coefficients."""
        return cls(modulus=float(coeffs.contact_modulus),
                   poisson_ratio=float(coeffs.poisson_ratio),
                   friction=float(coeffs.friction))

    def magnitude(self, distance: np.ndarray) -> np.ndarray:
        overlap = np.clip(self.diameter - np.asarray(distance, dtype=float), 0.0, None)
        return hertz_force(overlap, self.diameter / 4, self.modulus, self.poisson_ratio)

    def energy(self, distance: np.ndarray) -> np.ndarray:
        """Stored energy U = (2/5)·F·δ of each pair [E_f·d³]."""
        overlap = np.clip(self.diameter - np.asarray(distance, dtype=float), 0.0, None)
        return 0.4 * self.magnitude(distance) * overlap

    def forces(self, positions: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """(M, 3) normal force on bead i from bead j for each pair."""
        delta = positions[i] - positions[j]
        r = np.linalg.norm(delta, axis=1)
        return delta * (self.magnitude(r) / r)[:, None]
