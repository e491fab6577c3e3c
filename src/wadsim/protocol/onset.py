"""The load-bearing onset: the density from which a wad carries load from punch to punch.

Pure functions. An onset scan is a compaction of the scene's own wad (same generation,
same seed) through frames log-spaced in ρ, each held as the scene holds its frames from
ρ0 on; :func:`onset_from_frames` reads the onset off its frames table. The onset is the
density of the first frame from which on every frame is load-bearing (the bottom punch
carries at least :data:`~.frames.LOAD_BEARING_TRANSMISSION` of the top punch's force).
"Every denser frame" is what makes it robust: near the onset a frictionless pile has no
unique equilibrium and its transmission swings above and below the threshold from one
frame to the next (a smoke run: 1.12, then 0.58, then 0.64 before settling near 1), so
the first frame above the threshold is not the onset, the last frame below it bounds it.
The onset is known to one frame spacing: it lies in (``lower``, ``density``].
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from ..errors import InputError
from .frames import LOAD_BEARING_TRANSMISSION, first_of_last_run, transmission

#: Density ratio between neighbouring frames of an onset scan: the onset's resolution.
#: 2^(1/4) resolves it to 19 % (the smoke run's own frames are 25 % apart).
ONSET_SPACING = 2.0 ** 0.25
#: The scan starts this factor above the generated wad's density (the wad starts a bit
#: below it: the top punch starts clear of the highest bead) ...
ONSET_START_FACTOR = 1.1
#: ... and ends this factor above it (capped at the volume fraction a scene may reach). A
#: generated wad has almost no contacts; the cubic wads measured became load-bearing at
#: 1.6-2.6x their generation density, a mat from its first frame (docs/onset.md).
ONSET_END_FACTOR = 8.0
#: A scan's holds end once the best force residual has not fallen by 10 % over this
#: fraction of the scene's longest hold. Near the onset frames creep rather than settle,
#: and the transmission is what the scan needs. Measured on the smoke wad (seeds 0, 1):
#: scans with 0.1 and with the preset's 0.25 put the onset one frame spacing apart, in
#: opposite directions (0.138 vs 0.103 and 0.115 vs 0.134), at 3-4x less cost.
ONSET_STALL_FRACTION = 0.1
#: Mean contacts per fibre of length L at density ρ by the random-contact law for
#: isotropic straight fibres (Toll 1998): L·ρ·d·π/2. A wad laid in planes has fewer.
RANDOM_CONTACT_FACTOR = math.pi / 2


#: Contacts per fibre (random-contact law, mean fibre length) at the onsets measured by
#: onset scans (docs/onset.md, bench/onset/onset_sizes.csv): 1.95-3.16 in the smoke wad
#: (fibres of 15-17 d), 3.76-4.95 in 40 d boxes (fibres of 28-41 d), at most 1.8 in a
#: mat of 85 d fibres (load-bearing from its scan's first frame). No wad measured carried
#: load below the low end; every one did above the high end.
MEASURED_ONSET_CONTACTS = (1.8, 5.0)


def contacts_per_fibre(density: float, mean_fibre_length: float,
                       diameter: float = 1.0) -> float:
    """Expected contacts per fibre, ρ·d·L·π/2 (:data:`RANDOM_CONTACT_FACTOR`), for fibres
    of mean length L [d] at density ρ [d⁻²]."""
    return RANDOM_CONTACT_FACTOR * density * diameter * mean_fibre_length


def load_bearing_outlook(density: float, mean_fibre_length: float) -> str:
    """Whether a wad is expected to carry load at ``density`` from the contacts per fibre
    there, against the onsets measured (:data:`MEASURED_ONSET_CONTACTS`): a sentence."""
    n = contacts_per_fibre(density, mean_fibre_length)
    lo, hi = MEASURED_ONSET_CONTACTS
    verdict = ("not expected to carry load there: a pile, not a network" if n < lo else
               "expected to carry load there" if n > hi else
               "near the onset, where some wads carry load and others do not")
    if n <= hi:
        loaded = hi / (RANDOM_CONTACT_FACTOR * mean_fibre_length)
        verdict += (f"; these fibres are expected to carry load from rho·d² {loaded:.3g} "
                    "(measure it: python -m wadsim onset, then reference_over_onset)")
    return (f"{n:.3g} contacts per fibre at rho0 (random-contact law, mean fibre length "
            f"{mean_fibre_length:.3g} d); the wads measured carried load from {lo:g}-{hi:g} "
            f"(docs/onset.md): {verdict}")


def scan_densities(generation_density: float, max_density: float,
                   min_density: float | None = None) -> np.ndarray:
    """Frame densities of an onset scan [d⁻²]: from :data:`ONSET_START_FACTOR` times the
    generation density (or ``min_density``) to :data:`ONSET_END_FACTOR` times it (at most
    ``max_density``), :data:`ONSET_SPACING` apart."""
    start = ONSET_START_FACTOR * generation_density if min_density is None \
        else max(min_density, ONSET_START_FACTOR * generation_density)
    end = min(ONSET_END_FACTOR * generation_density, max_density)
    if min_density is not None and end <= start * ONSET_SPACING:
        raise InputError(f"min_density must be below {end / ONSET_SPACING:.4g} d^-2 (two "
                         f"frames below the scan's end, {ONSET_END_FACTOR:g} x the "
                         f"generation_density or max_density), got {min_density:g}")
    if end <= start * ONSET_SPACING:
        raise InputError(f"generation_density {generation_density:g} d^-2 leaves no room "
                         f"for an onset scan below the densest allowed {max_density:.4g} "
                         f"d^-2: lower generation_density")
    n = int(math.floor(math.log(end / start) / math.log(ONSET_SPACING))) + 1
    return start * ONSET_SPACING ** np.arange(n)


@dataclass(frozen=True)
class Onset:
    """A measured load-bearing onset [d⁻²]: it lies in (``lower``, ``density``].

    ``density`` is the first frame from which on every frame of the scan was
    load-bearing, ``lower`` the frame before it (the last that was not; NaN if the scan
    was load-bearing from its first frame, when the onset lies at or below ``density``:
    a looser wad, a lower generation density, brackets it). ``transmission`` is
    S_bottom/S_top at ``density``; ``contacts_per_fibre`` there by the random-contact
    law. ``settled``: whether the hold at ``density`` passed the deck's settle test (None
    for a table without it). A stalled or capped hold's transmission says how the wad
    moved, not that it bears load at rest: a wad that creeps there may be a pile losing
    its load (docs/onset.md), so a reference built on such an onset must settle for
    itself."""

    density: float
    lower: float
    transmission: float
    contacts_per_fibre: float
    mean_fibre_length: float
    n_frames: int
    settled: bool | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def onset_from_frames(frames: pd.DataFrame, mean_fibre_length: float,
                      threshold: float = LOAD_BEARING_TRANSMISSION) -> Onset | None:
    """The onset (:class:`Onset`) of a scan's frames table (columns ``rho_d2``,
    ``S_top_over_Ef``, ``S_bottom_over_Ef``, in order of density), or None when its
    densest frame is not load-bearing (the onset lies above the scan)."""
    rho = frames["rho_d2"].to_numpy(dtype=float)
    share = transmission(frames)
    first = first_of_last_run(np.nan_to_num(share, nan=0.0) >= threshold)
    if first is None:
        return None
    lower = rho[first - 1] if first else math.nan
    settled = bool(frames["settled"].iloc[first]) if "settled" in frames else None
    return Onset(density=float(rho[first]), lower=float(lower),
                 transmission=float(share[first]),
                 contacts_per_fibre=contacts_per_fibre(float(rho[first]), mean_fibre_length),
                 n_frames=len(rho), mean_fibre_length=float(mean_fibre_length),
                 settled=settled)


#: Columns of ``onset.csv`` (:func:`wadsim.onset.measure_onset`), one row per seed.
ONSET_COLUMNS = ("seed", "onset_density", "onset_lower", "transmission", "settled",
                 "contacts_per_fibre", "mean_fibre_length", "n_frames", "run")


def combined_onset(table: pd.DataFrame) -> dict[str, float]:
    """The onset of a set of realizations (rows of :data:`ONSET_COLUMNS`): ``mean``,
    ``se`` (standard error over seeds; NaN for one), ``max`` (every realization is
    load-bearing from there on) and ``lower`` (the largest lower bracket; NaN if no scan
    bracketed its onset)."""
    rho = table["onset_density"].to_numpy(dtype=float)
    se = float(np.std(rho, ddof=1) / np.sqrt(len(rho))) if len(rho) > 1 else float("nan")
    lower = table["onset_lower"].to_numpy(dtype=float)
    return {"mean": float(np.mean(rho)), "se": se, "max": float(np.max(rho)),
            "lower": float(np.nanmax(lower)) if np.isfinite(lower).any() else math.nan}
