"""Generation parameters of a wad (paper, section 2), validated. Lengths in d, densities
in d⁻².

The fields and their ranges are documented on :class:`GenerationParameters`; values left
``None`` default to the paper's proportions (:func:`derived_defaults`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar

from ..errors import InputError
from ..model.calibration import MAX_BEAD_SPACING, MIN_BEAD_SPACING, check_bead_spacing
from ..validation import Of, Range, reject_unknown

#: Reference density ρ0·d² of the paper's main case (Figs. 2 and 4).
PAPER_REFERENCE_DENSITY = 2.93e-3
#: Default generation density as a fraction of ρ0: loose enough that almost no bead
#: touches another, dense enough that the punches reach ρ0 after 50 % strain.
GENERATION_FRACTION = 0.5


def derived_defaults(persistence_length: float, bead_spacing: float,
                     reference_density: float | None) -> dict[str, float]:
    """The generation values that default to functions of L_p, b and ρ0 (the paper's
    proportions: L = 5 L_p, 1500 L_p of fibre). ρ0 ``None`` (set from an onset still to
    be measured) derives no generation density."""
    derived = {"box_side": 5.0 * persistence_length,
               "total_length": 1500.0 * persistence_length, "step_length": bead_spacing,
               "generation_density": None if reference_density is None
               else GENERATION_FRACTION * reference_density,
               "self_exclusion_length": 3.0 * bead_spacing}
    return {k: v for k, v in derived.items() if v is not None}


@dataclass(frozen=True)
class GenerationParameters:
    """How the fibre wad is generated (paper, section 2).

    Attributes
    ----------
    persistence_length : float
        L_p [d]: tangent correlation ⟨cos θ(s)⟩ = exp(−s/L_p).
    box_side : float or None
        L [d], side of the square cross-section between the lateral walls; ``None`` means
        5·L_p as in the paper.
    total_length : float or None
        Total fibre contour length [d]; ``None`` means 1500·L_p. The last fibre is cut to
        hit it (to within one bead spacing).
    bead_spacing : float
        b [d], bond length of the bead chain, exactly the rest length of every bond.
        Beads of diameter d must overlap along the chain (b ≤ d) so that no other
        fibre can slip between neighbouring beads, and the model's contact exclusion
        (1-4 neighbours) must cover every bead pair that touches along a straight fibre.
    step_length : float or None
        l_s [d], step of the random walk of the centreline; ``None`` means equal to
        ``bead_spacing`` (beads then sit on the walk's vertices).
    reference_density : float or None
        ρ0 [d⁻²], fibre length per volume the first compression reaches.
        With ``reference_over_onset`` it is that times the onset (and ``None`` until the
        onset is measured).
    reference_over_onset : float or None
        ρ0 as a multiple of the load-bearing onset, the density from which the wad
        carries load from punch to punch (docs/onset.md), in place of
        ``reference_density``. Needs ``generation_density``, so that the wad the onset
        is measured on and the run's are generated alike.
    onset_density : float or None
        The onset [d⁻²] that ``reference_over_onset`` multiplies. Measure it beforehand
        (``python -m wadsim onset``, over several seeds for a study, so that its
        realizations share ρ0), or leave it unset for ``build`` to measure it on the
        wad it builds (a compaction of that wad: minutes for the smoke wad, hours for
        the paper's).
    generation_density : float or None
        Fibre length per volume [d⁻²] of the generated wad, setting its height H;
        ``None`` means ``GENERATION_FRACTION``·ρ0. Must be below ρ0.
    max_fibre_length : float or None
        A fibre ends at this contour length [d] if it has not reached a lateral wall;
        ``None`` means no limit other than ``total_length``.
    self_exclusion_length : float or None
        Beads of the same fibre at most this far apart along the contour [d] are not
        checked for overlap; ``None`` means 3·b. That is the 1-4 neighbours the model
        excludes from contacts, so every pair the model lets touch starts apart.
    max_attempts : int
        Redraws of a step (it would overlap, or leave the slab) before the walk backtracks.
    seed : int
        Seed of the random generator; the same seed gives a bit-identical wad.

    Each key's allowed values are declared once, in :attr:`RANGES` (some bounds follow
    other keys: :class:`wadsim.validation.Of`).
    """

    #: The allowed values of each numeric key: what the checks enforce and docs/keys.md
    #: prints. A fibre, and the wad, hold at least two bonds; the walk's step resolves
    #: the persistence length; ρ0 is reached by compressing the generated wad.
    RANGES: ClassVar[dict[str, Range]] = {
        "persistence_length": Range(1.0, 1e5, unit=" d"),
        "box_side": Range(4.0, 1e6, unit=" d"),
        "bead_spacing": Range(MIN_BEAD_SPACING, MAX_BEAD_SPACING, unit=" d"),
        "reference_density": Range(0.0, 0.5, lo_open=True, unit=" d^-2"),
        "reference_over_onset": Range(1.0, 100.0),
        "onset_density": Range(0.0, 0.5, lo_open=True, unit=" d^-2"),
        "max_attempts": Range(1, 10000, integer=True),
        "total_length": Range(Of("bead_spacing", 2.0), 1e9, unit=" d"),
        "step_length": Range(0.05, Of("persistence_length", 0.5), unit=" d"),
        "generation_density": Range(0.0, Of("reference_density", otherwise=0.5),
                                    lo_open=True, hi_open=True, unit=" d^-2"),
        "max_fibre_length": Range(Of("bead_spacing", 2.0), 1e9, unit=" d"),
        "self_exclusion_length": Range(Of("bead_spacing"), 10.0, unit=" d"),
    }

    persistence_length: float = 50.0
    box_side: float | None = None
    total_length: float | None = None
    bead_spacing: float = 0.5
    step_length: float | None = None
    reference_density: float | None = PAPER_REFERENCE_DENSITY
    reference_over_onset: float | None = None
    onset_density: float | None = None
    generation_density: float | None = None
    max_fibre_length: float | None = None
    self_exclusion_length: float | None = None
    max_attempts: int = 50
    seed: int = 0

    def __post_init__(self) -> None:
        lp = self._checked("persistence_length", self.persistence_length)
        b = check_bead_spacing(self.bead_spacing)
        rho0, ratio, onset = self._reference(self.reference_density)
        default = derived_defaults(lp, b, rho0)
        side = default["box_side"] if self.box_side is None else \
            self._checked("box_side", self.box_side)
        known = {"persistence_length": lp, "bead_spacing": b, "reference_density": rho0}

        def given_or_default(name: str):
            value = getattr(self, name)
            return default.get(name) if value is None else \
                self.RANGES[name].check(name, value, known)

        total = given_or_default("total_length")
        step = given_or_default("step_length")
        rho_gen = given_or_default("generation_density")
        max_len = given_or_default("max_fibre_length")
        excl = given_or_default("self_exclusion_length")
        self._checked("max_attempts", self.max_attempts)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"seed must be an integer >= 0, got {self.seed!r}")
        height = total / (rho_gen * side * side)
        if height < 1.0:
            raise InputError(f"generation_density {rho_gen:g} d^-2 gives a wad only "
                             f"{height:.3g} d high; lower it or raise total_length")
        for name, value in [("persistence_length", lp), ("bead_spacing", b), ("box_side", side),
                            ("total_length", total), ("step_length", step),
                            ("reference_density", rho0), ("reference_over_onset", ratio),
                            ("onset_density", onset), ("generation_density", rho_gen),
                            ("max_fibre_length", max_len), ("self_exclusion_length", excl)]:
            object.__setattr__(self, name, value)

    def _checked(self, name: str, value):
        return self.RANGES[name].check(name, value)

    def _reference(self, given: float | None) -> tuple[float | None, float | None,
                                                        float | None]:
        """(ρ0, reference_over_onset, onset_density), checked; ρ0 is None while the onset
        it follows is unmeasured."""
        ratio, onset = self.reference_over_onset, self.onset_density
        if ratio is None:
            if onset is not None:
                raise InputError("onset_density is used only with reference_over_onset "
                                 "(rho0 as a multiple of it): give both, or neither")
            return self._checked("reference_density", given), None, None
        ratio = self._checked("reference_over_onset", ratio)
        if self.generation_density is None:
            raise InputError("reference_over_onset needs generation_density (the density "
                             "the wad is generated at, below the onset), so that the wad "
                             "the onset is measured on and the run's are generated alike")
        if onset is None:
            return None, ratio, None
        onset = self._checked("onset_density", onset)
        if ratio * onset > 0.5:
            raise InputError(f"reference_over_onset {ratio:g} times onset_density "
                             f"{onset:g} puts rho0 at {ratio * onset:.4g} d^-2; it must be "
                             f"at most 0.5 (reference_over_onset at most {0.5 / onset:.4g})")
        return ratio * onset, ratio, onset

    @property
    def resolved(self) -> bool:
        """True once ρ0 is known (False while it waits for an onset to be measured)."""
        return self.reference_density is not None

    def with_onset(self, onset_density: float | None) -> "GenerationParameters":
        """These parameters with ρ0 = ``reference_over_onset`` × ``onset_density`` (None:
        ρ0 waits for an onset to be measured)."""
        if self.reference_over_onset is None:
            raise InputError("with_onset needs reference_over_onset set")
        return GenerationParameters(**{**self.to_dict(), "onset_density": onset_density,
                                       "reference_density": None})

    @property
    def height(self) -> float:
        """H [d], generation height: total_length / (generation_density · L²)."""
        return self.total_length / (self.generation_density * self.box_side ** 2)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "GenerationParameters":
        reject_unknown("generation parameter", data, {f.name for f in fields(cls)})
        return cls(**data)


#: Generation keys that place ρ0 but do not make the wad.
REFERENCE_KEYS = ("reference_density", "reference_over_onset", "onset_density")
#: The generation keys that make the wad (with the seed): two scenes that agree on these
#: hold the same wad seed by seed, and an onset measured on one wad is not another's.
WAD_KEYS = tuple(f.name for f in fields(GenerationParameters)
                 if f.name not in REFERENCE_KEYS and f.name != "seed")
