"""The load-bearing onset on wads of several sizes (docs/onset.md): one onset scan per
scene and seed (``wadsim onset``), and the onset in contacts per fibre.

Scenes are the smoke wad (L_p 10 d, box 20 d, 800 d of fibre, b = d) and the same model and
protocol with longer fibres: a 40 d box at L_p 10 and 20 d, and a 100 d box at L_p 20 d
(a mat, generated at two densities).
Each scan is a resumable run folder (``WORKDIR/<scene>/seed_<n>``), so the benchmark can be
stopped and started again; a complete scan is read, not run again.

    python scripts/bench_onset.py --workdir WORKDIR [--scenes smoke lp20_box40] [-o CSV]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd
from benchtools import report

from wadsim.errors import WadsimError
from wadsim.onset import measure_onset
from wadsim.scene import Scene

#: name -> (settings over the smoke preset, seeds)
SCENES = {
    "smoke": ([], [0, 1, 2, 3, 4]),
    "lp10_box40": (["box_side=40", "total_length=3200"], [0, 1, 2]),
    "lp20_box40": (["persistence_length=20", "box_side=40", "total_length=3200"], [0, 1, 2]),
    "lp20_box100": (["persistence_length=20", "box_side=100", "total_length=6000",
                     "generation_density=0.012"], [0]),
    # The same scene generated at half the density (a slab twice as high): its scan
    # starts below the first one's.
    "lp20_box100_loose": (["persistence_length=20", "box_side=100", "total_length=6000",
                           "generation_density=0.006"], [0]),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--workdir", type=Path, required=True,
                        help="folder of the scans (resumable run folders)")
    parser.add_argument("--scenes", nargs="+", choices=list(SCENES), default=list(SCENES))
    parser.add_argument("-o", "--output", "--out", type=Path,
                        default=Path("docs/bench/onset/onset_sizes.csv"),
                        help="CSV of the onsets (default: %(default)s)")
    args = parser.parse_args()
    tables = []
    try:
        for name in args.scenes:
            settings, seeds = SCENES[name]
            scene = Scene.preset("smoke").with_settings(settings)
            table = measure_onset(scene, args.workdir / name, seeds=seeds, ranks=1)
            g = scene.generation
            tables.append(table.assign(
                scene=name, persistence_length=g.persistence_length, box_side=g.box_side,
                total_length=g.total_length, generation_density=g.generation_density,
                run=[str(Path(r).relative_to(args.workdir)) for r in table["run"]]))
    except WadsimError as exc:
        print(f"bench_onset: {exc}", file=sys.stderr)
        return 2
    front = ["scene", "persistence_length", "box_side", "total_length", "generation_density"]
    table = pd.concat(tables, ignore_index=True)
    report(table[front + [c for c in table.columns if c not in front]], args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
