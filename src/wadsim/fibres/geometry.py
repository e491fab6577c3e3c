"""Pure geometry helpers shared by the generator and the hand-made verification fibres."""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError


def beads_on_segment(a, b_end, q, spacing):
    """Points on segment a→b_end at chord distance ``spacing`` from the last bead ``q`` and
    from each other, in order (each is the first crossing of the sphere around the bead
    before it). Scalar arithmetic: this runs once per random-walk step."""
    dx, dy, dz = b_end[0] - a[0], b_end[1] - a[1], b_end[2] - a[2]
    aa = dx * dx + dy * dy + dz * dz
    out = []
    if aa < 1e-24:
        return out
    t_prev = 0.0
    qx, qy, qz = q
    b2 = spacing * spacing
    while True:
        fx, fy, fz = a[0] - qx, a[1] - qy, a[2] - qz
        beta = dx * fx + dy * fy + dz * fz
        disc = beta * beta - aa * (fx * fx + fy * fy + fz * fz - b2)
        if disc < 0.0:
            break
        t = (-beta + math.sqrt(disc)) / aa
        if t > 1.0 + 1e-9 or t < t_prev - 1e-9:
            break
        t = min(t, 1.0)
        qx, qy, qz = a[0] + t * dx, a[1] + t * dy, a[2] + t * dz
        out.append((qx, qy, qz))
        t_prev = t
        if t >= 1.0:
            break
    return out


def resample_chord(polyline: np.ndarray, spacing: float) -> np.ndarray:
    """Beads along ``polyline`` (m, 3) starting at its first point, successive beads exactly
    ``spacing`` apart (chord), stopping before the polyline ends."""
    pts = [tuple(map(float, p)) for p in np.asarray(polyline, dtype=float)]
    beads = [pts[0]]
    for a, b in zip(pts[:-1], pts[1:]):
        beads.extend(beads_on_segment(a, b, beads[-1], spacing))
    return np.asarray(beads)


def sine_crimp(n_beads: int, spacing: float, amplitude: float, wavelength: float,
               samples_per_bead: int = 50) -> np.ndarray:
    """A planar crimped fibre y = A·sin(2πx/λ) in the xy plane, ``n_beads`` beads at chord
    ``spacing``, starting at the origin."""
    # The contour is longer than its projection; sample far enough in x for every bead.
    x = np.linspace(0.0, n_beads * spacing * 1.1 + wavelength, n_beads * samples_per_bead)
    line = np.column_stack([x, amplitude * np.sin(2 * np.pi * x / wavelength), np.zeros_like(x)])
    beads = resample_chord(line, spacing)
    if len(beads) < n_beads:
        raise InputError(f"sine_crimp: {n_beads} beads at spacing {spacing:g} d do not fit "
                         "the sampled crimp; lower n_beads or raise samples_per_bead")
    return beads[:n_beads]


def bend_angles(chain: np.ndarray) -> np.ndarray:
    """Angles θ_i (rad) at interior beads between bonds (i−1, i) and (i, i+1); π = straight."""
    u = np.diff(chain, axis=0)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", -u[:-1], u[1:])
    return np.arccos(np.clip(cos, -1.0, 1.0))


#: Golden-ratio step: fibre k's bead registry is frac(k·φ), spread evenly over [0, 1).
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def woodpile(side: float, span: float, n_layers: int, spacing: float,
             layer_pitch: float = 1.0) -> list[np.ndarray]:
    """Straight fibres in layers of alternating direction (x, y, x, ...) between lateral
    walls at 0 and ``side`` [d]: a "woodpile", a regular structure whose quasi-static path
    under compression is nearly unique (its frictionless fibres can still slide a little
    sideways and along their axes: a 1e-12 d shift changes S by 2-3 % on average).

    Layer k (at height 0.5 + k·``layer_pitch``) holds ``side / span`` fibres, at span/4 +
    i·span across its direction, shifted by span/2 in every other layer of the same
    direction: every fibre of an inner layer rests on the layer below at points ``span``
    apart and is loaded by the layer above midway between them (three-point-bending
    spans), so its loaded equilibrium is stable (the load sits where the span is softest).
    Every fibre is ``side`` − 2 long (the same for any ``spacing`` that divides it) and
    starts at 0.5 + frac(k·φ) [d], k its index, so the crossings sample the bead registries
    evenly (bead chains are bumpy at the scale b)."""
    per_layer = side / span
    if per_layer < 1 or abs(per_layer - round(per_layer)) > 1e-9:
        raise InputError(f"woodpile side must be a positive multiple of span ({span:g} d), "
                         f"got {side:g} d")
    length = side - 2.0
    n_bonds = length / spacing
    if abs(n_bonds - round(n_bonds)) > 1e-9:
        raise InputError(f"woodpile spacing must divide the fibre length {length:g} d, "
                         f"got {spacing:g} d")
    along = np.arange(int(round(n_bonds)) + 1) * (length / round(n_bonds))
    fibres = []
    for layer in range(n_layers):
        shift = span / 2 if (layer // 2) % 2 else 0.0
        z = 0.5 + layer * layer_pitch
        for i in range(int(round(per_layer))):
            across = span / 4 + shift + i * span
            start = 0.5 + (len(fibres) * _GOLDEN) % 1.0
            axis = start + along
            other = np.full_like(axis, across)
            x, y = (axis, other) if layer % 2 == 0 else (other, axis)
            fibres.append(np.column_stack([x, y, np.full_like(axis, z)]))
    return fibres
