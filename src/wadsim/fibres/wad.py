"""The :class:`Wad`: bead positions of every fibre, their contour positions, and the box.

A wad is the hand-over between the generator (pure numpy) and the model builder. It is
shape-checked at construction and stored as one compressed ``.npz`` file.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FileFormatError, InputError
from ..fileio import atomic_write
from .parameters import GenerationParameters

_FORMAT = "wadsim-wad-1"


def _as_array(name: str, value: Any, dtype, shape: tuple) -> np.ndarray:
    arr = np.ascontiguousarray(value, dtype=dtype)
    if arr.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"{name} must have shape {want}, got {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class Wad:
    """A generated fibre wad in an L × L × H box with its lower corner at the origin.

    Attributes
    ----------
    positions : (N, 3) float64
        Bead centres [d], fibre after fibre, each fibre's beads in contour order.
    fibre_id : (N,) int64
        Fibre index of each bead, 0..n_fibres−1, non-decreasing.
    contour : (N,) float64
        Contour position s of each bead along its fibre's bead chain [d] (k·b).
    box : (3,) float64
        Box lengths (L, L, H) [d].
    bead_spacing : float
        Bond length b of every fibre [d].
    centreline : (M, 3) float64
        Vertices of the continuous random-walk centreline the beads were placed on [d].
    centreline_fibre : (M,) int64
        Fibre index of each centreline vertex.
    parameters : GenerationParameters or None
        The parameters that generated the wad.
    stats : dict
        Generation statistics (fibre count, redrawn steps, fibres ended by overlap, ...).
    """

    positions: np.ndarray
    fibre_id: np.ndarray
    contour: np.ndarray
    box: np.ndarray
    bead_spacing: float
    centreline: np.ndarray
    centreline_fibre: np.ndarray
    parameters: GenerationParameters | None = None
    stats: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        pos = _as_array("positions", self.positions, np.float64, (None, 3))
        n = len(pos)
        fid = _as_array("fibre_id", self.fibre_id, np.int64, (n,))
        s = _as_array("contour", self.contour, np.float64, (n,))
        box = _as_array("box", self.box, np.float64, (3,))
        cl = _as_array("centreline", self.centreline, np.float64, (None, 3))
        clf = _as_array("centreline_fibre", self.centreline_fibre, np.int64, (len(cl),))
        if n and (fid[0] != 0 or np.any(np.diff(fid) < 0) or np.any(np.diff(fid) > 1)):
            raise InputError("fibre_id must number fibres 0, 1, 2, ... in bead order")
        if not (self.bead_spacing > 0):
            raise InputError(f"bead_spacing must be > 0, got {self.bead_spacing}")
        for name, arr in [("positions", pos), ("contour", s), ("box", box),
                          ("centreline", cl)]:
            if not np.all(np.isfinite(arr)):
                raise InputError(f"{name} contains NaN or infinite values")
        for name, arr in [("positions", pos), ("fibre_id", fid), ("contour", s), ("box", box),
                          ("centreline", cl), ("centreline_fibre", clf)]:
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "bead_spacing", float(self.bead_spacing))

    @classmethod
    def from_fibres(cls, fibres: list[np.ndarray], box, bead_spacing: float) -> "Wad":
        """A wad from hand-made bead chains (verification scenes, tests).

        Every bond must have length ``bead_spacing`` (to 1e-9 relative), as the model's
        rest lengths and the contour positions assume it.
        """
        chains = [np.asarray(f, dtype=float) for f in fibres]
        for k, chain in enumerate(chains):
            if chain.ndim != 2 or chain.shape[1] != 3 or len(chain) < 2:
                raise InputError(f"fibre {k} must be an (n >= 2, 3) array, got {chain.shape}")
            bonds = np.linalg.norm(np.diff(chain, axis=0), axis=1)
            if not np.allclose(bonds, bead_spacing, rtol=1e-9, atol=0):
                raise InputError(f"fibre {k} has bond lengths {bonds.min():.6g}..."
                                 f"{bonds.max():.6g}, not bead_spacing {bead_spacing:g}")
        positions = np.concatenate(chains)
        fibre_id = np.concatenate([np.full(len(c), k) for k, c in enumerate(chains)])
        # Hand-made fibres are their own centrelines.
        return cls(positions=positions, fibre_id=fibre_id,
                   contour=np.concatenate([np.arange(len(c)) * bead_spacing for c in chains]),
                   box=box, bead_spacing=bead_spacing, centreline=positions,
                   centreline_fibre=fibre_id)

    # -- derived quantities -------------------------------------------------------------
    @property
    def n_beads(self) -> int:
        return len(self.positions)

    @property
    def n_fibres(self) -> int:
        return int(self.fibre_id[-1]) + 1 if self.n_beads else 0

    def fibre_offsets(self) -> np.ndarray:
        """Index of each fibre's first bead, plus ``n_beads`` at the end (n_fibres + 1)."""
        return np.searchsorted(self.fibre_id, np.arange(self.n_fibres + 1))

    def fibres(self) -> list[np.ndarray]:
        """Bead positions of each fibre, as views."""
        off = self.fibre_offsets()
        return [self.positions[a:b] for a, b in zip(off[:-1], off[1:])]

    def fibre_lengths(self) -> np.ndarray:
        """Contour length of each fibre's bead chain [d]."""
        off = self.fibre_offsets()
        return self.contour[off[1:] - 1] - self.contour[off[:-1]]

    @property
    def total_length(self) -> float:
        """Total fibre contour length [d]."""
        return float(self.fibre_lengths().sum())

    @property
    def volume(self) -> float:
        return float(np.prod(self.box))

    @property
    def density(self) -> float:
        """ρ = fibre length per volume [d⁻²]."""
        return self.total_length / self.volume

    # -- storage ------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write the wad to a compressed ``.npz`` file atomically."""
        meta = {"format": _FORMAT, "bead_spacing": self.bead_spacing, "stats": self.stats,
                "parameters": None if self.parameters is None else self.parameters.to_dict()}
        arrays = dict(positions=self.positions, fibre_id=self.fibre_id, contour=self.contour,
                      box=self.box, centreline=self.centreline,
                      centreline_fibre=self.centreline_fibre,
                      meta=np.array(json.dumps(meta)))
        return atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays), binary=True)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Wad":
        """Read a wad written by :meth:`save`.

        Raises
        ------
        FileFormatError
            If the file is missing, truncated, or not a wadsim wad.
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise FileFormatError(f"cannot read wad file {path}: {exc}") from exc
        try:
            meta = json.loads(str(arrays.pop("meta")))
            if meta.get("format") != _FORMAT:
                raise FileFormatError(f"{path} is not a wadsim wad file ({meta.get('format')})")
            params = meta["parameters"]
            return cls(bead_spacing=meta["bead_spacing"], stats=meta["stats"],
                       parameters=None if params is None else
                       GenerationParameters.from_dict(params), **arrays)
        except (KeyError, TypeError, json.JSONDecodeError, InputError) as exc:
            raise FileFormatError(f"wad file {path} is incomplete or inconsistent: {exc}") \
                from exc
