"""The contact spacing frame by frame against random contacts of the frame's orientation:
is the l_c slope the contact network's own, and how far is that from random contacts
(docs/results.md, "What sets the slope")?

    python scripts/contact_spacing.py RUN [RUN ...] [-o spacing.csv]

Reads each run's results.csv (a run folder or its archive) and prints, for every frame of
the monotonic loading from ρ0 on, ρ·d², the share of the crossings that carry load,
ρ·d·l_c (load-bearing), ρ·d·l_geom (all crossings), ⟨t_z²⟩ of the bonds, the random-contact
value of ρ·d·l for that orientation (:func:`wadsim.analysis.mechanism.random_contact_spacing`:
an isotropic wad flattened affinely) and the crossings' excess over it
(random spacing / measured spacing); then the same from the count alone, ρ·d·L/(2N) for
N crossings of fibres of total length L ("count", "count excess"), which the random value
is strictly about: the mean segment (l_geom) leaves out the dangling ends, and with few
contacts per fibre it is shorter than L/(2N). Where the run folder still holds
crossings.csv (an archive does not), it adds the share of the crossings that repeat a pair
of fibres already in contact at that frame (1 − distinct pairs / crossings): long straight
random fibres cross once at most, so repeats are crossings a random-contact count of pairs
would not give. Last, the same two numbers for the wad as generated, squashed affinely to the
frame's density (:func:`wadsim.analysis.mechanism.affine_crossings`: no fibre moved
sideways), as the ratio of the run's crossings to its crossings ("over affine") and its
repeat share: what the compaction's rearrangements added. An archive's wad is generated
again from its scene and checked against its build's data file
(:func:`wadsim.builder.built_wad`). With several runs of one case it prints their mean.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from wadsim.analysis.mechanism import affine_crossings, random_contact_spacing
from wadsim.builder import built_wad
from wadsim.errors import WadsimError
from wadsim.fileio import atomic_write_text
from wadsim.rundir import CROSSINGS_CSV, RESULTS_CSV, RunDir

#: Stages of the monotonic loading from ρ0 on.
LOADING = ("reference", "relaxed", "compression")


def spacing_table(run: Path) -> pd.DataFrame:
    """One row per frame of ``run``'s loading from ρ0 on (see the module docstring)."""
    table = RunDir(run).read_table(RESULTS_CSV)
    needed = {"stage", "rho_d2", "lc_over_d", "lc_geom_over_d", "lc_geom_count_over_d",
              "n_load_contacts", "n_geom_contacts", "orientation_zz"}
    missing = needed - set(table.columns)
    if missing:
        raise WadsimError(f"{run}/{RESULTS_CSV} lacks {sorted(missing)}")
    t = table[table["stage"].isin(LOADING)].reset_index(drop=True)
    random = np.array([random_contact_spacing(min(float(zz), 1 / 3))
                       for zz in t["orientation_zz"]])
    rho = t["rho_d2"].to_numpy(dtype=float)
    geom = rho * t["lc_geom_over_d"].to_numpy(dtype=float)
    count = rho * t["lc_geom_count_over_d"].to_numpy(dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        share = t["n_load_contacts"] / t["n_geom_contacts"]
    wad = built_wad(RunDir(run))
    # A relaxed run's reference and relaxed frames share their density: count it once.
    by_density = {r: affine_crossings(wad, r) for r in np.unique(rho)}
    affine = np.array([by_density[r] for r in rho], dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        over_affine = t["n_geom_contacts"].to_numpy(dtype=float) / affine[:, 0]
        affine_repeats = 1.0 - affine[:, 1] / affine[:, 0]
    return pd.DataFrame({
        "run": str(run), "frame": t["frame"], "stage": t["stage"], "rho_d2": rho,
        "load_share": share, "rho_lc_d": rho * t["lc_over_d"].to_numpy(dtype=float),
        "rho_lgeom_d": geom, "orientation_zz": t["orientation_zz"],
        "rho_lrandom_d": random, "crossing_excess": random / geom,
        "rho_lcount_d": count, "count_excess": random / count,
        "repeat_share": repeat_share(run, t["frame"]),
        "affine_crossings": affine[:, 0], "crossings_over_affine": over_affine,
        "affine_repeat_share": affine_repeats})


def repeat_share(run: Path, frames: pd.Series) -> np.ndarray:
    """Per frame, the share of the crossings (self-contacts included, as in
    n_geom_contacts) beyond the first between the same two fibres; NaN without
    crossings.csv."""
    path = Path(run) / CROSSINGS_CSV
    if not path.is_file():
        return np.full(len(frames), np.nan)
    crossings = pd.read_csv(path, usecols=["frame", "fibre_a", "fibre_b"])
    n = crossings.groupby("frame").size()
    a, b = crossings["fibre_a"], crossings["fibre_b"]
    pairs = crossings.assign(fibre_a=np.minimum(a, b), fibre_b=np.maximum(a, b)) \
        .drop_duplicates().groupby("frame").size()
    return (1.0 - pairs / n).reindex(frames.to_numpy()).to_numpy(dtype=float)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("runs", type=Path, nargs="+",
                        help="run folders or archives of one case (results.csv)")
    parser.add_argument("-o", "--output", "--out", type=Path, help="CSV to write (default: none)")
    args = parser.parse_args(argv)
    try:
        tables = [spacing_table(run) for run in args.runs]
        if len({len(t) for t in tables}) != 1 or not all(
                np.allclose(t["rho_d2"], tables[0]["rho_d2"], rtol=1e-9) for t in tables):
            raise WadsimError("the runs do not share their frames' densities: give the "
                              "realizations of one case")
    except (WadsimError, OSError) as exc:
        print(f"contact_spacing: {exc}", file=sys.stderr)
        return 2
    table = pd.concat(tables, ignore_index=True)
    mean = table.drop(columns=["run", "stage"]).groupby("frame", sort=True).mean()
    print(f"{len(tables)} run(s); means over them")
    print("  rho_d2  load share  rho*lc*d  rho*lgeom*d  <tz^2>  random rho*l*d  excess"
          "  count  count excess  repeats  over affine  affine repeats")
    for row in mean.itertuples():
        print(f"  {row.rho_d2:.4f}  {row.load_share:10.3f}  {row.rho_lc_d:8.3f}  "
              f"{row.rho_lgeom_d:11.3f}  {row.orientation_zz:6.3f}  {row.rho_lrandom_d:14.3f}"
              f"  {row.crossing_excess:6.2f}  {row.rho_lcount_d:5.3f}"
              f"  {row.count_excess:12.2f}  {row.repeat_share:7.3f}"
              f"  {row.crossings_over_affine:11.2f}  {row.affine_repeat_share:14.3f}")
    if args.output:
        atomic_write_text(args.output, table.to_csv(index=False))
        print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
