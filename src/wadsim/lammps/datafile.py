"""LAMMPS data files for a :class:`~wadsim.fibres.wad.Wad` and its calibrated coefficients.

Atom IDs are 1..N in wad order, molecule IDs are fibre index + 1 (so MDAnalysis finds the
fibres as fragments and residues). Coordinates are written with 17 significant digits:
the bpm bonds take their rest length and orientation from them.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fileio import atomic_write_text
from ..fibres.geometry import bend_angles
from ..model.calibration import Coefficients
from ..fibres.wad import Wad

#: Bends (rad) below which a fibre counts as straight for the ``angle`` representation.
STRAIGHT_TOLERANCE = 1e-9

#: MDAnalysis ``atom_style`` strings matching the Atoms sections written here.
MDANALYSIS_ATOM_STYLE = {"bpm": "id resid type diameter density x y z",
                         "angle": "id type x y z diameter density resid"}


def _rows(fmt: str, *columns) -> str:
    buf = io.StringIO()
    np.savetxt(buf, np.column_stack(columns), fmt=fmt)
    return buf.getvalue()


def rest_angles(wad: Wad) -> np.ndarray:
    """Rest angle (rad) of every angle i−1, i, i+1 in every fibre, in data-file order."""
    return np.concatenate([bend_angles(f) for f in wad.fibres() if len(f) >= 3] or
                          [np.zeros(0)])


def is_crimped(wad: Wad) -> bool:
    """True if any fibre bends by more than ``STRAIGHT_TOLERANCE`` anywhere."""
    angles = rest_angles(wad)
    return bool(len(angles) and np.max(np.pi - angles) > STRAIGHT_TOLERANCE)


def write_data(path: str | os.PathLike, wad: Wad, coeffs: Coefficients, *,
               box_lo, box_hi, allow_inexact: bool = False) -> Path:
    """Write the data file of ``wad`` for ``coeffs.representation``.

    ``box_lo``/``box_hi`` are the simulation box corners [d] (a scene chooses them: walls,
    punch travel). Refuses the ``angle`` representation for crimped fibres unless
    ``allow_inexact`` (angle potentials let crimp straighten at no energy cost).
    """
    if not np.isclose(wad.bead_spacing, coeffs.bead_spacing, rtol=1e-12):
        raise InputError(f"wad bead_spacing {wad.bead_spacing:g} differs from the model's "
                         f"{coeffs.bead_spacing:g}")
    lo, hi = np.asarray(box_lo, float), np.asarray(box_hi, float)
    if np.any(wad.positions < lo) or np.any(wad.positions > hi):
        raise InputError("box_lo/box_hi must contain every bead")
    n = wad.n_beads
    ids = np.arange(1, n + 1)
    mol = wad.fibre_id + 1
    same = np.diff(wad.fibre_id) == 0
    bond_i = ids[:-1][same]
    n_bonds = len(bond_i)
    angle_mid = ids[1:-1][same[:-1] & same[1:]]
    crimped = is_crimped(wad)
    representation = coeffs.representation
    if representation == "angle" and crimped and not allow_inexact:
        raise InputError("representation 'angle' cannot hold crimp: angle potentials let a "
                         "crimped fibre straighten at no energy cost; use 'bpm', or set "
                         "allow_inexact = true to measure that error")

    head = [f"wadsim data file: {wad.n_fibres} fibres, b = {wad.bead_spacing:g} d, "
            f"representation {representation}", "", f"{n} atoms", f"{n_bonds} bonds"]
    types = ["1 atom types", "1 bond types"]
    sections: list[tuple[str, str]] = []
    diameter = np.ones(n)
    density = np.full(n, coeffs.bead_density)
    x, y, z = wad.positions.T
    if representation == "bpm":
        sections.append(("Atoms # bpm/sphere",
                         _rows("%d %d 1 %.17g %.17g %.17g %.17g %.17g", ids, mol, diameter,
                               density, x, y, z)))
    else:
        theta0 = np.degrees(rest_angles(wad))
        n_angles = len(angle_mid)
        if crimped:
            angle_types, coeff_rows = np.arange(1, n_angles + 1), theta0
        else:
            angle_types, coeff_rows = np.ones(n_angles, dtype=int), np.array([180.0])
        head.append(f"{n_angles} angles")
        types.append(f"{max(len(coeff_rows), 1)} angle types")
        # atom_style hybrid wants per-type masses too, although per-atom ones are used.
        sections.append(("Masses", f"1 {coeffs.bead_mass:.17g}\n"))
        sections.append(("Bond Coeffs # harmonic",
                         f"1 {coeffs.harmonic_k:.17g} {coeffs.bead_spacing:.17g}\n"))
        if n_angles:
            sections.append(("Angle Coeffs # cosine/shift",
                             _rows("%d %.17g %.17g", np.arange(1, len(coeff_rows) + 1),
                                   np.full(len(coeff_rows), coeffs.cosine_shift_u),
                                   coeff_rows)))
        sections.append(("Atoms # hybrid",
                         _rows("%d 1 %.17g %.17g %.17g %.17g %.17g %d", ids, x, y, z,
                               diameter, density, mol)))
        if n_angles:
            sections.append(("Angles", _rows("%d %d %d %d %d", np.arange(1, n_angles + 1),
                                             angle_types, angle_mid - 1, angle_mid,
                                             angle_mid + 1)))
    if n_bonds:
        sections.append(("Bonds", _rows("%d 1 %d %d", np.arange(1, n_bonds + 1), bond_i,
                                        bond_i + 1)))
    box = [f"{lo[k]:.17g} {hi[k]:.17g} {a}lo {a}hi" for k, a in enumerate("xyz")]
    text = "\n".join(head + types + [""] + box) + "\n" + \
        "".join(f"\n{title}\n\n{rows}" for title, rows in sections)
    return atomic_write_text(path, text)


