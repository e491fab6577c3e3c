"""Benchmark of the wad generator: wall time and peak memory for 10k, 50k and 200k beads.

Target (issue 3): 200k beads in under 60 s on the project's 2-core machine. Each size runs
in a fresh process so that peak memory (ru_maxrss) belongs to that size alone.

    python scripts/bench_generate.py [-o bench_results/bench_generate.csv]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
from benchtools import report

_CHILD = r"""
import json, resource, sys, time
from wadsim.fibres.generate import generate_wad
n_beads, lp, b = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
wad = generate_wad(persistence_length=lp, bead_spacing=b, total_length=n_beads * b, seed=1)
wall = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"beads": wad.n_beads, "fibres": wad.n_fibres, "wall_s": wall,
                  "beads_per_s": wad.n_beads / wall, "peak_rss_mib": peak / 1024,
                  "generator_rss_mib": (peak - base) / 1024,
                  "redrawn_steps": wad.stats["redrawn_steps"],
                  "box_h": float(wad.box[2])}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 50_000, 200_000])
    parser.add_argument("--persistence-length", type=float, default=50.0)
    parser.add_argument("--bead-spacing", type=float, default=0.5)
    parser.add_argument("-o", "--output", "--out", type=Path, default=Path("bench_results/bench_generate.csv"))
    args = parser.parse_args()
    rows = []
    for n in args.sizes:
        out = subprocess.run([sys.executable, "-c", _CHILD, str(n), str(args.persistence_length),
                              str(args.bead_spacing)], capture_output=True, text=True, check=True)
        rows.append({"target_beads": n, "persistence_length": args.persistence_length,
                     "bead_spacing": args.bead_spacing, **json.loads(out.stdout)})
    table = pd.DataFrame(rows)
    table["under_60s"] = table["wall_s"] < 60
    report(table, args.output)

if __name__ == "__main__":
    main()
