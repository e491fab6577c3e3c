"""Unload–reload cycles of a run: the energy each loop dissipates and the density the wad
is set to when it is unloaded. Pure functions of a results (or frames) table.

A loop of cycle k runs from the frame before its first unloading frame (ρ_max, or the last
reloading frame of cycle k − 1) through its unloading and reloading frames. Its dissipated
energy is the net quasi-static work of the top punch around it, ∮ F dh by the trapezoidal
rule over the frames (F = S_top·L²): zero for an elastic wad whose path is unique,
positive where friction slides, of either sign where the network rearranges. The set density is where the
unloading stress falls to :data:`SET_FRACTION` of the loop's largest, interpolated in the
punch gap between the frames on either side; NaN when the wad still presses on the punch
at the end of the unloading.

The loop work is the energy dissipated only if the loop closes: a wad whose network
rearranges in a cycle (a frictionless wad's first cycle, measured: the stress back at
ρ_max 17 % below where it began) ends in another state, and the work then also holds the
change of the stored energy, which LAMMPS does not tally for bpm bonds and Hertz contacts.
``closure`` = S(end)/S(start) − 1 of the loop says how far it is from closed (later cycles
may close as the network shakes down, or not: docs/friction.md).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

#: Stages of the cycles (:mod:`wadsim.protocol.parameters`, ``n_cycles``).
CYCLE_STAGES = ("unload", "reload")
#: The wad is unloaded (it has set) once the top punch feels less than this fraction of
#: the loop's largest stress: the first frames of an unloading shed most of the load, and
#: a contact or two still touching the punch do not make a loaded state.
SET_FRACTION = 0.01
CYCLE_COLUMNS = ("cycle", "rho_max_d2", "S_max_over_Ef", "rho_unloaded_d2",
                 "S_unloaded_over_Ef", "rho_set_d2", "S_end_over_Ef", "closure",
                 "dissipated_energy_over_Efd3", "reload_work_over_Efd3", "loss_factor",
                 "n_frames", "all_settled")


def loop_work(stress: np.ndarray, gap: np.ndarray, area: float) -> float:
    """Net work of the top punch over consecutive frames, Σ ½(F_a + F_b)(h_a − h_b)
    [E_f·d³] with F = S·``area``: positive when the punch puts in more than it gets back."""
    force = np.asarray(stress, dtype=float) * area
    gap = np.asarray(gap, dtype=float)
    return float(np.sum(0.5 * (force[1:] + force[:-1]) * (gap[:-1] - gap[1:])))


def set_density(stress: np.ndarray, gap: np.ndarray, rho: np.ndarray,
                fraction: float = SET_FRACTION) -> float:
    """ρ·d² where the unloading stress (frames from ρ_max on, in order) first falls to
    ``fraction`` of its first value, by linear interpolation of S in the gap h; ρ·h is
    the same in every frame. NaN if it never does."""
    stress, gap, rho = (np.asarray(a, dtype=float) for a in (stress, gap, rho))
    level = fraction * stress[0]
    below = np.flatnonzero(stress <= level)
    if not len(below) or below[0] == 0:
        return float("nan")
    k = int(below[0])
    t = (stress[k - 1] - level) / (stress[k - 1] - stress[k])
    h_set = gap[k - 1] + t * (gap[k] - gap[k - 1])
    return float(rho[k] * gap[k] / h_set)


def cycles_table(results: pd.DataFrame, area: float) -> pd.DataFrame:
    """One row per unload–reload cycle of a run (:data:`CYCLE_COLUMNS`) from its results
    or frames table (columns ``stage``, ``cycle``, ``h_over_d``, ``rho_d2``,
    ``S_top_over_Ef``, ``settled``) and the punch area L² [d²]; empty without cycles.
    ``loss_factor`` is the dissipated energy over the reloading branch's work;
    ``S_end_over_Ef`` the stress where the loop ends (ρ_max again) and ``closure`` its
    ratio to where it began, less 1."""
    rows = []
    table = results.reset_index(drop=True)
    for cycle in sorted(set(table.loc[table["stage"].isin(CYCLE_STAGES), "cycle"])):
        members = np.flatnonzero((table["cycle"] == cycle).to_numpy()
                                 & table["stage"].isin(CYCLE_STAGES).to_numpy())
        start = int(members[0]) - 1
        if start < 0:
            continue
        loop = table.iloc[[start, *members]]
        unload = loop[loop["stage"] != "reload"]
        reload = table.iloc[[int(unload.index[-1]),
                             *loop.index[(loop["stage"] == "reload").to_numpy()]]]
        s, h, rho = (loop[c].to_numpy(dtype=float)
                     for c in ("S_top_over_Ef", "h_over_d", "rho_d2"))
        dissipated = loop_work(s, h, area)
        reload_work = loop_work(reload["S_top_over_Ef"], reload["h_over_d"], area)
        rows.append({
            "cycle": int(cycle), "rho_max_d2": rho[0], "S_max_over_Ef": s[0],
            "rho_unloaded_d2": float(unload["rho_d2"].iloc[-1]),
            "S_unloaded_over_Ef": float(unload["S_top_over_Ef"].iloc[-1]),
            "rho_set_d2": set_density(unload["S_top_over_Ef"], unload["h_over_d"],
                                      unload["rho_d2"]),
            "S_end_over_Ef": s[-1],
            "closure": s[-1] / s[0] - 1 if s[0] > 0 else float("nan"),
            "dissipated_energy_over_Efd3": dissipated,
            "reload_work_over_Efd3": reload_work,
            "loss_factor": dissipated / reload_work if reload_work > 0 else float("nan"),
            "n_frames": len(loop), "all_settled": bool(loop["settled"].astype(bool).all())})
    return pd.DataFrame(rows, columns=list(CYCLE_COLUMNS))
