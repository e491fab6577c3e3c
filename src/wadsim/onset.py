"""``wadsim onset``: measure the load-bearing onset of a scene's wad, for one or several
seeds, by an onset scan (:mod:`wadsim.protocol.onset`).

Each seed's scan is a run folder of its own (``OUT/seed_<n>``: built, run, resumable
like any other, with its onset in ``onset.json``) and ``OUT/onset.csv`` tabulates the
onsets. A scene that sets ρ0 relative to an onset it does not give has the same scan of
the wad it compresses as its first stage (:func:`wadsim.builder.build_scene`).
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import replace
from pathlib import Path

import pandas as pd

from .errors import InputError
from .fileio import atomic_write_text
from .pipeline import scan_onset
from .protocol.onset import ONSET_COLUMNS, combined_onset
from .scene import Scene

log = logging.getLogger(__name__)

ONSET_CSV = "onset.csv"


def measure_onset(scene: Scene, out: str | os.PathLike, seeds: list[int] | None = None,
                  **run_options) -> pd.DataFrame:
    """The onset of ``scene``'s wad for each of ``seeds`` (default: the scene's seed):
    one scan folder per seed under ``out``, and the table (:data:`ONSET_COLUMNS`, NaN
    where a wad was not load-bearing by the scan's end) written to ``out/onset.csv``.
    ``run_options`` (``max_density`` and ``min_density`` among them) go to
    :func:`wadsim.pipeline.scan_onset`."""
    seeds = [scene.generation.seed] if seeds is None else list(seeds)
    if not seeds or len(set(seeds)) != len(seeds):
        raise InputError(f"seeds must be distinct integers, got {seeds}")
    scene.onset_scan(run_options.get("max_density"),        # bad input fails before
                     run_options.get("min_density"))        # any scan
    out = Path(out)
    rows = []
    for seed in seeds:
        seeded = Scene(replace(scene.generation, seed=seed), scene.model, scene.protocol)
        folder = out / f"seed_{seed}"
        log.info("onset scan of seed %d in %s", seed, folder)
        onset = scan_onset(seeded, folder, **run_options)
        values = onset.to_dict() if onset else {}
        rows.append({"seed": seed, "onset_density": values.get("density", math.nan),
                     "onset_lower": values.get("lower", math.nan),
                     **{k: values.get(k, math.nan) for k in
                        ("transmission", "settled", "contacts_per_fibre",
                         "mean_fibre_length", "n_frames")},
                     "run": str(folder)})
    table = pd.DataFrame(rows, columns=list(ONSET_COLUMNS))
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / ONSET_CSV, table.to_csv(index=False))
    return table


def onset_summary(table: pd.DataFrame) -> str:
    """What a table of :func:`measure_onset` says, and the scene keys that use it."""
    found = table.dropna(subset=["onset_density"])
    lines = []
    missing = table[table["onset_density"].isna()]["seed"].tolist()
    if missing:
        lines.append(f"seeds {missing}: not load-bearing by the scan's densest frame")
    if found.empty:
        return "\n".join(lines + ["no onset found: the wads carry no load in the scan's "
                                  "range (raise total_length or the fibre length)"])
    unbracketed = found[found["onset_lower"].isna()]["seed"].tolist()
    if unbracketed:
        lines.append(f"seeds {unbracketed}: load-bearing from the scan's first frame, so "
                     "their onset lies at or below it (generate the wad looser, a lower "
                     "generation_density, to bracket it)")
    # NaN (a table without the test) is neither settled nor unsettled.
    unsettled = found["settled"].astype("boolean").eq(False).fillna(False) \
        if "settled" in found else pd.Series(False, index=found.index)
    creeping = found[unsettled]["seed"].tolist()
    if creeping:
        lines.append(f"seeds {creeping}: the hold at the onset frame did not settle (it "
                     "stalled or ran to its cap): the wad moved there, and may be a pile "
                     "losing its load; a run's reference built on this onset must settle "
                     "with load for itself (its first frame: docs/onset.md)")
    c = combined_onset(found)
    spread = f" ± {c['se']:.2g} (standard error over {len(found)} seeds)" \
        if len(found) > 1 else " (one seed: its bracket is the uncertainty)"
    bracket = "" if math.isnan(c["lower"]) else \
        f" (each onset lies above the frame before it, at most {c['lower']:.4g})"
    lines.append(f"load-bearing onset rho·d²: mean {c['mean']:.4g}{spread}; every seed "
                 f"load-bearing from {c['max']:.4g} on{bracket}; contacts per fibre there "
                 f"{found['contacts_per_fibre'].min():.3g}-"
                 f"{found['contacts_per_fibre'].max():.3g} (random-contact law)")
    lines.append(f"for realizations that share rho0: --set onset_density={c['max']:.4g} "
                 "--set reference_over_onset=1.5 (with this scene's generation_density)")
    return "\n".join(lines)
