"""What a wad's fibres look like: the checks ``wadsim build`` reports for every wad it writes.

Pure numpy/scipy. The sharpest bend says whether the stress-free shape has hooks (a bend
above what the chain's bending law makes with non-negligible probability is a defect of
the generator, not crimp); the closest pair of beads the model lets touch says whether
the wad starts without contacts; the fitted persistence length says whether the crimp has
the statistics asked for.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..model.beadpairs import EXCLUDED_NEIGHBOURS
from .geometry import bend_angles
from .wad import Wad
from .wlc import fit_persistence_length, tangent_correlation

#: Tangent correlations are fitted up to this fraction of L_p: at longer lags the fibres
#: that stay inside the box long enough to contribute are a biased sample (the straighter
#: ones leave it sooner).
FIT_RANGE = 0.5


@dataclass(frozen=True)
class WadShape:
    """Shape checks of a wad (lengths in d, angles in degrees)."""

    max_bend_deg: float                 # largest angle between consecutive bonds
    min_13_distance_over_d: float       # closest pair of beads two bonds apart
    closest_pair_over_d: float          # closest pair the model lets touch (NaN: none < 1 + b)
    persistence_length_fit: float       # L_p from ⟨t(s)·t(0)⟩ = exp(−s/L_p), s ≤ FIT_RANGE·L_p

    def to_dict(self) -> dict:
        return asdict(self)


def wad_shape(wad: Wad, persistence_length: float) -> WadShape:
    """The :class:`WadShape` of ``wad``, its persistence length fitted over lags up to
    :data:`FIT_RANGE` × the ``persistence_length`` it was generated with."""
    fibres = wad.fibres()
    bends = [np.pi - bend_angles(f) for f in fibres if len(f) >= 3]
    bend = np.concatenate(bends) if bends else np.zeros(0)
    thirds = [np.linalg.norm(f[2:] - f[:-2], axis=1) for f in fibres if len(f) >= 3]
    third = np.concatenate(thirds) if thirds else np.zeros(0)
    b = wad.bead_spacing
    pairs = cKDTree(wad.positions).query_pairs(1.0 + b, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    eligible = (wad.fibre_id[i] != wad.fibre_id[j]) | (np.abs(i - j) > EXCLUDED_NEIGHBOURS)
    dist = np.linalg.norm(wad.positions[i[eligible]] - wad.positions[j[eligible]], axis=1)
    max_lag = max(1, int(FIT_RANGE * persistence_length / b))
    lp = fit_persistence_length(tangent_correlation(fibres, max_lag), b) if len(bend) \
        else float("nan")
    return WadShape(max_bend_deg=float(np.degrees(bend.max())) if len(bend) else 0.0,
                    min_13_distance_over_d=float(third.min()) if len(third) else float("nan"),
                    closest_pair_over_d=float(dist.min()) if len(dist) else float("nan"),
                    persistence_length_fit=float(lp))
