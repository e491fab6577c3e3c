"""Independent beam theory: a planar Euler–Bernoulli frame solved with numpy.

Used to check the LAMMPS bead chains. Nodes are connected in order by straight frame
elements (axial rigidity EA, bending rigidity EI); each node has (u, v, θ). Supports fix
any of those; loads are nodal forces (and moments).
"""

from __future__ import annotations

import math

import numpy as np


def _element_stiffness(length: float, ea: float, ei: float) -> np.ndarray:
    """Local 6×6 stiffness of a 2D Euler–Bernoulli frame element (u1 v1 θ1 u2 v2 θ2)."""
    L = length
    a = ea / L
    k = ei / L**3
    return np.array([
        [a, 0, 0, -a, 0, 0],
        [0, 12 * k, 6 * k * L, 0, -12 * k, 6 * k * L],
        [0, 6 * k * L, 4 * k * L**2, 0, -6 * k * L, 2 * k * L**2],
        [-a, 0, 0, a, 0, 0],
        [0, -12 * k, -6 * k * L, 0, 12 * k, -6 * k * L],
        [0, 6 * k * L, 2 * k * L**2, 0, -6 * k * L, 4 * k * L**2],
    ])


def frame_stiffness(nodes: np.ndarray, ea: float, ei: float) -> np.ndarray:
    """Global stiffness (3n × 3n) of a chain of frame elements through ``nodes`` (n, 2)."""
    nodes = np.asarray(nodes, dtype=float)
    n = len(nodes)
    K = np.zeros((3 * n, 3 * n))
    for e in range(n - 1):
        dx, dy = nodes[e + 1] - nodes[e]
        L = float(np.hypot(dx, dy))
        c, s = dx / L, dy / L
        R = np.zeros((6, 6))
        rot = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
        R[:3, :3] = rot
        R[3:, 3:] = rot
        ke = R.T @ _element_stiffness(L, ea, ei) @ R
        idx = np.r_[3 * e:3 * e + 6]
        K[np.ix_(idx, idx)] += ke
    return K


def solve_frame(nodes: np.ndarray, ea: float, ei: float, fixed: dict[int, tuple[bool, bool, bool]],
                loads: dict[int, tuple[float, float, float]]) -> np.ndarray:
    """Nodal displacements (n, 3) = (u, v, θ) of the loaded, supported frame (linear)."""
    n = len(nodes)
    K = frame_stiffness(nodes, ea, ei)
    f = np.zeros(3 * n)
    for node, load in loads.items():
        f[3 * node:3 * node + 3] += load
    free = np.ones(3 * n, dtype=bool)
    for node, mask in fixed.items():
        for k, is_fixed in enumerate(mask):
            if is_fixed:
                free[3 * node + k] = False
    u = np.zeros(3 * n)
    u[free] = np.linalg.solve(K[np.ix_(free, free)], f[free])
    return u.reshape(n, 3)


def pinned_bending_frequency(span: float, bending_rigidity: float,
                             mass_per_length: float, factor: float = math.pi) -> float:
    """ω1 = (β1ℓ/ℓ)²·√(E·I/μ) [1/time]: the slowest bending mode of a straight span ℓ
    (Euler–Bernoulli), with ``factor`` β1ℓ = π pinned at both ends (the default, the mode
    a quasi-static hold waits for) or 1.875 clamped–free."""
    return (factor / span) ** 2 * math.sqrt(bending_rigidity / mass_per_length)


def critical_damping_time(span: float, bending_rigidity: float,
                          mass_per_length: float) -> float:
    """Damping time m/γ of a viscous drag that damps the slowest bending mode of a pinned
    span ℓ critically (γ = 2·m·ω1), i.e. 1/(2·ω1) [time]: every mode then decays at least
    at the rate ω1, the fastest any drag can make the slowest one decay."""
    return 0.5 / pinned_bending_frequency(span, bending_rigidity, mass_per_length)
