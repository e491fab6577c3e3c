"""Plan a fair study: for a budget in core-hours, the scene with the longest segments at ρ0
whose reference is load-bearing (docs/onset.md).

The dimensionless groups, for fibres of mean length L_f in a box of side L = 5 L_p:

- contacts per fibre at ρ0, n0 = ρ0·d·L_f·π/2 (random-contact law);
- the onset, where the wads measured began to carry load at
  n_on ∈ :data:`~wadsim.protocol.onset.MEASURED_ONSET_CONTACTS`, so ρ_on = n_on/(π/2·L_f);
- ρ0 = r·ρ_on (``reference_over_onset`` r), n0 = r·n_on;
- l_c(ρ0) ≈ 1/(π/2·ρ0·d)·c with c ∈ :data:`LC_RANDOM_CONTACT_RATIO` (measured), hence
  l_c(ρ0) ≈ c·L_f/(r·n_on): the segment length at a loaded reference is a fixed
  fraction of the fibre length, and only longer fibres (larger L_p, larger box) lengthen
  it; L_p/l_c ≈ L_p·r·n_on/(c·L_f) stays of order one.

Pure but for the generator, which measures L_f on a sample of each candidate's wad.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pandas as pd

from ..builder import ATOM_STEPS_PER_S, BYTES_PER_BEAD, expected_steps, hold_shares
from ..errors import InputError
from ..fibres.generate import generate_wad
from ..fibres.parameters import GenerationParameters
from ..model.calibration import calibrate
from ..protocol.compression import compression_deck
from ..protocol.onset import MEASURED_ONSET_CONTACTS, RANDOM_CONTACT_FACTOR
from ..protocol.parameters import PUNCH_CLEARANCE, schedule
from ..scene import MAX_VOLUME_FRACTION, Scene

#: l_c·ρ·d·π/2 over the load-bearing frames (transmission ≥ 0.5) of the four committed
#: studies (docs/study_*/curves.csv, ρ·d² 0.06-0.3): the load-bearing segment length
#: against the random-contact spacing, 0.8-1.25 (median near 1).
LC_RANDOM_CONTACT_RATIO = (0.8, 1.25)
#: Fraction of its hold steps an onset scan takes: its holds end on stalling at ≥ 10 %
#: of the cap; measured 13-63 % (mean ~30 %) on the smoke wad.
SCAN_HOLD_FRACTION = 0.3
#: Sample of each candidate's wad the fibre length is measured on [fibres' worth of box
#: sides of fibre]: 200-300 fibres, a mean to a few per cent, generated in seconds.
SAMPLE_FIBRES = 200

#: Columns of the planner's table, one row per candidate L_p.
PLAN_COLUMNS = ("persistence_length", "box_side", "total_length", "n_beads",
                "mean_fibre_length", "onset_density", "reference_density", "contacts_at_rho0",
                "lc_rho0_over_d", "lc_rho0_lo", "lc_rho0_hi", "lp_over_lc", "height_over_side",
                "compaction_ratio", "realization_core_hours", "scan_core_hours",
                "study_core_hours", "memory_gib", "feasible", "fits_budget", "note")


def mean_fibre_length(persistence_length: float, bead_spacing: float, seed: int = 0) -> float:
    """L_f [d] of the generator's fibres in a box of side 5 L_p, measured on a sample of
    :data:`SAMPLE_FIBRES` box sides of fibre."""
    side = 5.0 * persistence_length
    total = SAMPLE_FIBRES * side
    g = GenerationParameters(persistence_length=persistence_length, bead_spacing=bead_spacing,
                             total_length=total, reference_density=0.01,
                             generation_density=0.002, seed=seed)
    wad = generate_wad(g)
    return wad.total_length / wad.n_fibres


def run_steps(scene: Scene, fraction: float | None = None) -> int:
    """Steps ``scene``'s run is expected to take (every ramp, ``fraction`` of every hold,
    by default the protocol's shares by kind of hold, :func:`wadsim.builder.hold_shares`;
    :func:`wadsim.builder.expected_steps`), from its schedule and deck alone: the
    generated wad is as high as its generation density makes it."""
    if not scene.resolved:
        raise InputError("run_steps needs a scene whose rho0 is known: it follows an onset "
                         "the scene does not give (reference_over_onset without "
                         "onset_density); give onset_density, or measure it (wadsim onset)")
    g = scene.generation
    coeffs = calibrate(g.bead_spacing, scene.resolved_model())
    top = g.height + 0.5 + PUNCH_CLEARANCE
    frames = schedule(g.total_length, g.box_side, top, g.reference_density, scene.protocol,
                      coeffs.timestep, g.bead_spacing)
    deck = compression_deck(scene.protocol, coeffs, g.box_side, top, g.total_length, frames,
                            energy_floor=0.0)
    return expected_steps(frames, deck.total_steps,
                          hold_shares(scene.protocol) if fraction is None else fraction)


#: The paper's study: (reference, ρ0 as a multiple of the base ρ0) of each case.
STUDY_CASES = (("unrelaxed", 1.0), ("relaxed", 1.0), ("relaxed", 2.0))


def plan(budget_core_hours: float, base: Scene, persistence_lengths, *,
         reference_over_onset: float = 1.5, fibre_per_lp: float = 1500.0,
         realizations: int = 3, memory_gib: float | None = None,
         max_volume_fraction: float = MAX_VOLUME_FRACTION) -> pd.DataFrame:
    """One row per candidate L_p (:data:`PLAN_COLUMNS`): the wad of ``base``'s protocol and
    model with L = 5 L_p and ``fibre_per_lp``·L_p of fibre, ρ0 = ``reference_over_onset``
    × the onset expected from :data:`MEASURED_ONSET_CONTACTS` (its high end: every wad
    measured carried load from there), and the cost of the paper's study
    (:data:`STUDY_CASES`, ``realizations`` each, plus one onset scan per seed) at the
    project machine's measured rates. The compression stops at ``compaction_ratio`` or at
    ``max_volume_fraction`` (b = d chains pass through each other from ~0.37 on,
    docs/limits.md). ``fits_budget`` marks the rows
    within ``budget_core_hours`` (and ``memory_gib``); ``feasible`` is False, with the
    reason in ``note``, where the fibres are too short for a loaded ρ0 the scene allows."""
    if not budget_core_hours > 0:
        raise InputError(f"budget_core_hours must be positive, got {budget_core_hours}")
    b = base.generation.bead_spacing
    n_on = MEASURED_ONSET_CONTACTS[1]
    rate = ATOM_STEPS_PER_S[base.model.representation]
    rows = []
    for lp in map(float, persistence_lengths):
        lf = mean_fibre_length(lp, b)
        onset = n_on / (RANDOM_CONTACT_FACTOR * lf)
        rho0 = reference_over_onset * onset
        side, total = 5.0 * lp, fibre_per_lp * lp
        beads = total / b
        lc = 1.0 / (RANDOM_CONTACT_FACTOR * rho0)
        row = {"persistence_length": lp, "box_side": side, "total_length": total,
               "n_beads": int(round(beads)), "mean_fibre_length": lf,
               "onset_density": onset, "reference_density": rho0,
               "contacts_at_rho0": reference_over_onset * n_on, "lc_rho0_over_d": lc,
               "lc_rho0_lo": LC_RANDOM_CONTACT_RATIO[0] * lc,
               "lc_rho0_hi": LC_RANDOM_CONTACT_RATIO[1] * lc, "lp_over_lc": lp / lc,
               "height_over_side": total / (rho0 * side**3),
               "memory_gib": beads * BYTES_PER_BEAD / 2**30}
        # Each case's densest frame stays within the volume fraction allowed.
        densest = min(max_volume_fraction, MAX_VOLUME_FRACTION) * 4 / math.pi
        ratio = min(base.protocol.compaction_ratio, densest / rho0)
        try:
            generation = GenerationParameters(
                persistence_length=lp, bead_spacing=b, total_length=total,
                reference_density=rho0, generation_density=0.5 * onset, seed=0)
            steps = sum(run_steps(Scene(
                replace(generation, reference_density=factor * rho0), base.model,
                replace(base.protocol, reference=reference, compaction_ratio=min(
                    base.protocol.compaction_ratio, densest / (factor * rho0)))))
                for reference, factor in STUDY_CASES)
            scan = run_steps(Scene(generation, base.model,
                                   replace(base.protocol, compaction_ratio=ratio))
                             .onset_scan(), SCAN_HOLD_FRACTION)
        except InputError as exc:          # too dense a reference for these fibres
            rows.append({**row, "feasible": False, "fits_budget": False,
                         "note": str(exc)})
            continue
        hours = beads / rate / 3600
        study = realizations * (steps + scan) * hours
        rows.append({**row, "compaction_ratio": ratio,
                     "realization_core_hours": steps * hours, "scan_core_hours": scan * hours,
                     "study_core_hours": study, "feasible": True,
                     "fits_budget": bool(study <= budget_core_hours and
                                         (memory_gib is None or
                                          row["memory_gib"] <= memory_gib)),
                     "note": ""})
    return pd.DataFrame(rows, columns=list(PLAN_COLUMNS))


def best(table: pd.DataFrame) -> pd.Series | None:
    """The row within budget with the longest expected l_c(ρ0), or None."""
    ok = table[table["fits_budget"]]
    return None if ok.empty else ok.loc[ok["lc_rho0_over_d"].idxmax()]


def scene_settings(row: pd.Series, reference_over_onset: float = 1.5) -> list[str]:
    """``--set`` arguments for the chosen candidate (the onset to be measured with
    ``python -m wadsim onset`` and given as ``onset_density``). The wad is brought to
    ρ0 affinely, and compressed affinely from there: in boxes wider than the fibres a
    punch sweeps a loose wad into a layer ahead of it and reaches ρ0 with a pile that
    carries nothing, and from an affine reference the punch swept it again (bottom punch
    at 0.19 of the top's force one frame on; docs/onset.md, the compaction front)."""
    return [f"persistence_length={row['persistence_length']:g}",
            f"total_length={row['total_length']:g}",
            f"compaction_ratio={row['compaction_ratio']:.4g}",
            f"generation_density={0.5 * row['onset_density']:.4g}",
            f"reference_over_onset={reference_over_onset:g}",
            'compaction_drive="affine"', 'compression_drive="affine"']

