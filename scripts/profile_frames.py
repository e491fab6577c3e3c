"""Density profiles between the punches, frame by frame: is the wad compressed
homogeneously, or is a compaction front sweeping a loose pile (docs/onset.md)?

    python scripts/profile_frames.py RUN [--slabs 10] [-o profile.csv]

Reads the run's frames table and atom snapshots; prints, per frame, ρ·d², the centre of
mass over the gap (0.5 when homogeneous) and each slab's density over the frame's mean,
from the bottom punch up; writes the tidy table (one row per frame and slab).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wadsim.archive import frame_profiles
from wadsim.errors import WadsimError
from wadsim.fileio import atomic_write_text


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("run", type=Path, help="run folder (with frames/atoms.*.dump)")
    parser.add_argument("--slabs", type=int, default=10, help="slabs of the gap (default 10)")
    parser.add_argument("-o", "--output", "--out", type=Path, help="CSV to write (default: none)")
    args = parser.parse_args(argv)
    try:
        if args.slabs < 1:
            raise WadsimError(f"--slabs must be >= 1, got {args.slabs}")
        table = frame_profiles(args.run, args.slabs)
    except (WadsimError, OSError) as exc:
        print(f"profile_frames: {exc}", file=sys.stderr)
        return 2
    print("frame  rho_d2   zcm/h  slab density / mean, bottom -> top")
    for k, rows in table.groupby("frame", sort=True):
        first = rows.iloc[0]
        print(f"{k:5d}  {first['rho_d2']:.4f}  {first['zcm_over_h']:.3f}  "
              + " ".join(f"{v:4.2f}" for v in rows["rho_slab_over_mean"]))
    if args.output:
        atomic_write_text(args.output, table.to_csv(index=False))
        print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
