"""The frames table of a compression and what it says about quasi-staticity: pure functions.

The deck appends one raw row per recorded frame (:data:`.compression.FRAME_COLUMNS`);
:func:`frames_table` adds what follows from the rows alone: the stage names, the punch
force mismatch and the stored elastic energy. :func:`transmission` and the two warnings
judge whether a frame is a loaded, settled state — the premise of every number the
analysis derives from it. :func:`wave_periods` says how long a hold must be for the wad as
a whole to come to rest: the period of its slowest compression wave.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..model.calibration import FIBRE_DENSITY, FIBRE_DIAMETER
from .compression import FRAME_COLUMNS, HOLD_ENDS, RESET_COLUMNS, STAGE_CODES

_STAGES = {code: name for name, code in STAGE_CODES.items()}
_HOLD_ENDS = {code: name for name, code in HOLD_ENDS.items()}
#: Columns a run folder written before wadsim recorded them lacks; they read as unknown.
_LATER_COLUMNS = ("force_residual", "hold_steps", "hold_end")

#: Columns of the frames table, in order.
FRAMES_TABLE_COLUMNS = ("frame", "stage", "cycle", "step", "t_over_tau", "h_over_d",
                        "rho_d2", "S_top_over_Ef", "S_bottom_over_Ef", "ke_over_Efd3",
                        "work_over_Efd3", "elastic_energy_over_Efd3", "settled",
                        "force_mismatch", "force_residual", "hold_steps", "hold_end",
                        "wave_period_over_tau", "hold_over_wave_period")
#: A frame is load-bearing when the bottom punch carries at least this fraction of the top
#: punch's force: the wad then transmits the load rather than being pushed into as a pile.
LOAD_BEARING_TRANSMISSION = 0.5
#: The relaxed frame (stress removed at ρ0) is settled when both punches feel at most this
#: fraction of the reference frame's stress. The deck's test cannot judge it: its
#: tolerances are relative to the frame's own load, which relaxation has brought to noise
#: (~1e-5 of the reference's on the fair scene). What matters for the relaxed case is
#: that the zero of ΔS is a stress-free state: what the frame keeps would bias every
#: ΔS = S − S(ρ0) at the first frames by this fraction of S(ρ0) at most.
RELAXED_STRESS_FRACTION = 0.01


def frames_table(raw: pd.DataFrame, side: float,
                 timestep: float | None = None) -> pd.DataFrame:
    """The recorded frames as a tidy table (one row per frame, :data:`FRAMES_TABLE_COLUMNS`)
    from the raw rows the deck wrote, the box side L [d] and the run's timestep [τ].

    Added: ``stage`` (name of the stage code); ``cycle``, the unload–reload cycle a frame
    belongs to (0 for the monotonic loading, 1 from the first unloading on);
    ``hold_end`` as a name (:data:`HOLD_ENDS`; missing, with ``force_residual`` and
    ``hold_steps``, in folders written before they were recorded); ``settled``, the
    deck's test but for the relaxed frame (:func:`relaxed_settled`); ``force_mismatch``
    |S_top − S_bottom|/|S_top|;
    ``elastic_energy_over_Efd3``, the stored energy as the quasi-static punch work ∫F dh
    between frames (trapezoidal, from the first frame or, for a relaxed reference, from
    the relaxed frame; bpm bonds and Hertz contacts tally no energy in LAMMPS). ``work``
    includes what damping took, so it is not that energy. ``wave_period_over_tau``:
    the period of the wad's slowest compression wave (:func:`wave_periods`);
    ``hold_over_wave_period``: the hold's length in such periods (NaN without
    ``timestep``).
    """
    missing = set(FRAME_COLUMNS) - set(raw.columns) - set(_LATER_COLUMNS)
    if missing:
        raise KeyError(f"frames rows lack columns {sorted(missing)}")
    table = raw.copy()
    for name in _LATER_COLUMNS:
        if name not in table:
            table[name] = np.nan
    table["frame"] = table["frame"].astype(int)
    table["stage"] = table.pop("stage_code").map(_STAGES)
    table["cycle"] = cycle_numbers(table["stage"].to_numpy())
    table["hold_end"] = table["hold_end"].map(_HOLD_ENDS)
    table["settled"] = relaxed_settled(table)
    top, bottom = table["S_top_over_Ef"], table["S_bottom_over_Ef"]
    with np.errstate(divide="ignore", invalid="ignore"):
        table["force_mismatch"] = (top - bottom).abs() / top.abs()
    force = top.to_numpy() * side * side
    gap = table["h_over_d"].to_numpy()
    steps = np.zeros(len(table))
    steps[1:] = 0.5 * (force[1:] + force[:-1]) * (gap[:-1] - gap[1:])
    start = np.flatnonzero(table["stage"].to_numpy() == "relaxed")
    if len(start):
        steps[: start[0] + 1] = 0.0
    table["elastic_energy_over_Efd3"] = np.cumsum(steps)
    stress = 0.5 * (top + bottom).to_numpy()
    modulus = tangent_modulus(table["rho_d2"].to_numpy(), stress,
                              table["stage"].to_numpy())
    period = wave_periods(table["rho_d2"].to_numpy(), gap, modulus)
    table["wave_period_over_tau"] = period
    hold_time = table["hold_steps"].to_numpy(dtype=float) * (
        np.nan if timestep is None else timestep)
    with np.errstate(divide="ignore", invalid="ignore"):
        table["hold_over_wave_period"] = hold_time / period
    return table[list(FRAMES_TABLE_COLUMNS)]


def resets_table(raw: pd.DataFrame, reference_stress: float | None = None) -> pd.DataFrame:
    """The rest-shape resets of a relaxed reference as a tidy table (one row per reset,
    :data:`~.compression.RESET_COLUMNS`, ``hold_end`` by name) from the rows the deck
    wrote; with the reference frame's stress S(ρ0), ``stress_fraction``: the larger punch
    stress over it, what the relaxed frame's test (:data:`RELAXED_STRESS_FRACTION`)
    compares."""
    missing = set(RESET_COLUMNS) - set(raw.columns)
    if missing:
        raise KeyError(f"reset rows lack columns {sorted(missing)}")
    table = raw[list(RESET_COLUMNS)].copy()
    for name in ("frame", "reset", "step", "hold_steps"):
        table[name] = table[name].astype(int)
    table["hold_end"] = table["hold_end"].map(_HOLD_ENDS)
    stress = np.maximum(table["S_top_over_Ef"].abs(), table["S_bottom_over_Ef"].abs())
    table["stress_fraction"] = stress / abs(reference_stress) if reference_stress else np.nan
    return table


def relaxed_settled(table: pd.DataFrame) -> np.ndarray:
    """The ``settled`` column with the relaxed frame judged by its own criterion: both its
    punch stresses at most :data:`RELAXED_STRESS_FRACTION` of the reference frame's mean
    stress (the reference is the frame just before it). Every other frame keeps the
    deck's test. Takes a table with ``stage``, ``settled`` and the punch stresses."""
    settled = table["settled"].to_numpy().astype(bool)
    stages = table["stage"].to_numpy()
    top = table["S_top_over_Ef"].to_numpy(dtype=float)
    bottom = table["S_bottom_over_Ef"].to_numpy(dtype=float)
    for k in np.flatnonzero(stages == "relaxed"):
        if k == 0 or stages[k - 1] != "reference":
            settled[k] = False       # no reference to measure against: cannot be judged
            continue
        scale = 0.5 * (top[k - 1] + bottom[k - 1])
        left = max(abs(top[k]), abs(bottom[k]))
        settled[k] = bool(scale > 0 and left <= RELAXED_STRESS_FRACTION * scale)
    return settled


def tangent_modulus(rho: np.ndarray, stress: np.ndarray, stages: np.ndarray) -> np.ndarray:
    """The wad's constrained (uniaxial-strain) modulus M = dS/dε at each frame [E_f], with
    ε = ln ρ the compressive strain of a wad squeezed between punches at a fixed
    section: the secant from the frame before where both are on one loading branch (the
    later one denser, of stage ``compaction``, ``reference``, ``compression`` or
    ``reload``; a branch may start at the ``relaxed`` frame), else the secant to the
    frame after. NaN where the frame has no such neighbour (unloading frames) or where
    the secant is not positive (a wad that softens has no restoring wave to wait for).
    """
    rho = np.asarray(rho, dtype=float)
    stress = np.asarray(stress, dtype=float)
    stages = np.asarray(stages)
    if len(rho) < 2:
        return np.full(len(rho), np.nan)
    loading = np.isin(stages, ("compaction", "reference", "compression", "reload"))
    joins = (loading[:-1] | (stages[:-1] == "relaxed")) & loading[1:] & (np.diff(rho) > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        secant = np.where(joins, np.diff(stress) / np.diff(np.log(rho)), np.nan)
    backward, forward = np.r_[np.nan, secant], np.r_[secant, np.nan]
    modulus = np.where(np.isfinite(backward), backward, forward)
    with np.errstate(invalid="ignore"):
        return np.where(modulus > 0, modulus, np.nan)


def wave_periods(rho: np.ndarray, gap: np.ndarray, modulus: np.ndarray,
                 mass_per_length: float = FIBRE_DENSITY * np.pi * FIBRE_DIAMETER**2 / 4
                 ) -> np.ndarray:
    """Period of the wad's slowest compression wave [τ]: T = 2h/c, c = √(M/ρ_m).

    The wad between two still punches a gap h apart is an elastic column held at both
    ends; its fundamental mode has wavelength 2h. Its mass density is ρ_m = ρ·μ (fibre
    length per volume times mass per length), its stiffness the tangent modulus M
    (:func:`tangent_modulus`). Near the load-bearing onset M is tiny and T exceeds the
    holds that settle a dense wad many times: damping removes a fraction of the wave's
    energy per period, so a hold shorter than a period cannot bring the wad as a whole
    to rest, whatever its bead-level residual says.
    """
    rho, gap, modulus = (np.asarray(a, dtype=float) for a in (rho, gap, modulus))
    with np.errstate(divide="ignore", invalid="ignore"):
        return 2.0 * gap * np.sqrt(rho * mass_per_length / modulus)


def cycle_numbers(stages: np.ndarray) -> np.ndarray:
    """The cycle of each frame: how many unloadings have begun by it (a frame of stage
    ``unload`` after one of another stage begins one)."""
    stages = np.asarray(stages)
    unload = stages == "unload"
    begins = unload & ~np.concatenate([[False], unload[:-1]])
    return np.cumsum(begins).astype(int)


def transmission(table: pd.DataFrame) -> np.ndarray:
    """S_bottom / S_top per frame (NaN where the top punch feels no load), from any table
    with the columns ``S_top_over_Ef`` and ``S_bottom_over_Ef``."""
    top = table["S_top_over_Ef"].to_numpy(dtype=float)
    bottom = table["S_bottom_over_Ef"].to_numpy(dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(top > 0, bottom / top, np.nan)


def first_of_last_run(ok: np.ndarray) -> int | None:
    """Index of the first element of the run of True values that ends ``ok`` (None if its
    last element is False): the frame from which on every frame passes."""
    ok = np.asarray(ok, dtype=bool)
    if not len(ok) or not ok[-1]:
        return None
    return 0 if ok.all() else len(ok) - int(np.argmin(ok[::-1]))


def load_bearing_from(table: pd.DataFrame,
                      threshold: float = LOAD_BEARING_TRANSMISSION) -> float | None:
    """ρ·d² of the first frame from which on every frame is load-bearing (column
    ``transmission`` ≥ ``threshold``); None if the last frame is not. The relaxed frame
    is left out: it carries no load by construction, so its ratio is one of noise."""
    table = table[table["stage"] != "relaxed"]
    first = first_of_last_run(table["transmission"].to_numpy(dtype=float) >= threshold)
    return None if first is None else float(table["rho_d2"].iloc[first])


def _unsettled_advice(bad: pd.DataFrame) -> str:
    """What to change, by how the holds ended: a hold that reached its cap wants a longer
    one; a hold that stalled (its residual stopped falling) would not settle in a longer
    one, so its advice is another."""
    ends = bad["hold_end"].astype(str) if "hold_end" in bad else pd.Series(dtype=str)
    stalled, capped = int((ends == "stalled").sum()), int((ends == "cap").sum())
    advice = []
    if capped or not stalled:
        advice.append((f"{capped} reached the hold's cap: " if capped else "")
                      + "raise relax_steps (or relax_time) or lower punch_speed")
    if stalled:
        advice.append(f"{stalled} stalled (the residual stopped falling, so a longer cap "
                      "would not help): lower punch_speed, or raise stall_wave_periods to "
                      "wait longer before a hold is called stalled")
    return "; ".join(advice)


def unsettled_warning(table: pd.DataFrame) -> str | None:
    """A one-line warning when frames from ρ0 on did not settle within their hold (the
    frames before ρ0 cannot: the bottom punch feels nothing yet), or None. Takes the frames
    or the results table."""
    loaded = table[table["stage"] != "compaction"]
    bad = loaded[~loaded["settled"].astype(bool)]
    if bad.empty:
        return None
    mismatch = bad["force_mismatch"]
    worst = np.nanmax(mismatch.to_numpy()) if mismatch.notna().any() else np.nan
    apart = f"punch forces up to {worst:.0%} apart" if np.isfinite(worst) else \
        "the top punch felt no force at some" if np.isinf(worst) else "punch forces unknown"
    message = (f"{len(bad)} of {len(loaded)} frames from rho0 on did not settle (frames "
               f"{', '.join(str(int(k)) for k in bad['frame'])}; {apart}): they are not "
               "quasi-static; " + _unsettled_advice(bad))
    periods = bad["hold_over_wave_period"] if "hold_over_wave_period" in bad else None
    if periods is not None and (periods < 1).any():
        short = bad[periods < 1]
        return message + (
            f"; {len(short)} of them held less than the wad's slowest wave period "
            f"(holds {np.nanmin(short['hold_over_wave_period']):.2g}-"
            f"{np.nanmax(short['hold_over_wave_period']):.2g} periods, the longest period "
            f"{np.nanmax(short['wave_period_over_tau']):.3g} tau), too short for the wad as "
            "a whole to come to rest")
    return message


def unloaded_reference_warning(table: pd.DataFrame) -> str | None:
    """A one-line warning when the wad is not load-bearing at ρ0 (its reference frame:
    the bottom punch carries less than :data:`LOAD_BEARING_TRANSMISSION` of the top
    punch's force), or None. Takes the frames or the results table."""
    ref = table[table["stage"] == "reference"]
    if ref.empty:
        return None
    share = float(transmission(ref)[0])       # NaN where the top punch feels nothing
    if share >= LOAD_BEARING_TRANSMISSION:
        return None
    share = 0.0 if np.isnan(share) else share
    return (f"at rho0 the wad is not load-bearing yet: the bottom punch carries {share:.0%} "
            f"of the top punch's force (load-bearing from {LOAD_BEARING_TRANSMISSION:.0%}), "
            "so the reference state is a pile being pushed, not a loaded network; raise "
            "reference_density to start from one")


def physics_warnings(table: pd.DataFrame) -> list[str]:
    """Every warning of this module that applies to ``table`` (frames or results)."""
    return [w for w in (unloaded_reference_warning(table), unsettled_warning(table)) if w]
