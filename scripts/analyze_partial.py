"""Analyse the frames an unfinished run has recorded so far, as `wadsim analyze` does a
finished one (the same threshold, force floor from the reference frame, and LAMMPS'
contact dumps to check against), to look at a long run before it ends.

    python scripts/analyze_partial.py runs/punch/unrelaxed_rho0/seed2 -o partial.csv

Writes one row per recorded frame (frame, stage, rho_d2, S_top/S_bottom, settled, l_c of
the paper's estimator, load-bearing contacts, lammps_checked). Nothing is written into the
run folder, which may be running: `wadsim analyze` analyses it whole once it has ended.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from wadsim.analysis.loadbearing import (DEFAULT_FLOOR_FRACTION, DEFAULT_THRESHOLD,
                                         LoadBearingContacts, _snapshots, _universe)
from wadsim.errors import WadsimError
from wadsim.fileio import atomic_write_text
from wadsim.model.hertz import ContactLaw
from wadsim.rundir import RunDir


def partial_results(run: Path) -> pd.DataFrame:
    run_dir = RunDir(run)
    record = run_dir.record()
    frames = run_dir.frames()
    whole = [run_dir.snapshot("atoms", int(k)).is_file()
             and run_dir.snapshot("contacts", int(k)).is_file() for k in frames["frame"]]
    frames = frames[whole].reset_index(drop=True)
    reference = np.flatnonzero(frames["stage"].to_numpy() == "reference")
    if not len(reference):
        raise WadsimError(f"{run} has not recorded its reference frame yet")
    atoms, pairs = _snapshots(run_dir, frames)
    wad = run_dir.wad()
    analysis = LoadBearingContacts(
        _universe(run_dir, atoms).atoms, wad.contour,
        ContactLaw.from_coefficients(record.coefficients), wad.bead_spacing,
        threshold=DEFAULT_THRESHOLD, floor_fraction=DEFAULT_FLOOR_FRACTION,
        reference_frame=int(reference[0]), pair_dumps=pairs,
        punch_gaps=frames["h_over_d"].to_numpy())
    analysis.run()
    found = analysis.results.frames
    return pd.DataFrame({
        **{c: frames[c] for c in ("frame", "stage", "step", "rho_d2", "S_top_over_Ef",
                                  "S_bottom_over_Ef", "settled")},
        **{c: found[c].to_numpy() for c in ("lc_over_d", "n_load_contacts",
                                            "lammps_checked")}})


def main() -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("run", type=Path, help="run folder (running or stopped)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="CSV to write")
    args = parser.parse_args()
    try:
        table = partial_results(args.run)
    except WadsimError as exc:
        print(f"analyze_partial: {exc}", file=sys.stderr)
        return 2
    atomic_write_text(args.output, table.to_csv(index=False))
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
