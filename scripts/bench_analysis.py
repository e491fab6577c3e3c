"""Benchmark of the contact analysis: wall time per frame for 10k, 50k and 200k beads.

Target (issue 6): one 200k-bead frame analysed in under 5 s on the project's 2-core
machine. Each size runs in a fresh process (peak memory belongs to it alone) and times the
whole per-frame path of ``wadsim analyze``: MDAnalysis reading the dump, the float64
re-read, the pair search, the force check against a contacts dump, merging, segments, the
threshold sweep and the exponential test.

The frames are generated wads (L_p = 50 d, b = d/2) squeezed along z to ``--density``
(default 0.03 d⁻², ten times the paper's ρ0): no LAMMPS run, so the fibres overlap as
phantoms would and a frame holds more, deeper bead contacts than a relaxed network of the
same density does — an upper bound on the work per frame. The contacts dump is written
from the frame's own Hertz forces in LAMMPS' format.

    python scripts/bench_analysis.py [-o bench_results/bench_analysis.csv]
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
import json, resource, sys, tempfile, time
from pathlib import Path
import numpy as np
import MDAnalysis as mda
from wadsim.analysis import LoadBearingContacts
from wadsim.model.beadpairs import near_pairs
from wadsim.model.hertz import ContactLaw
from wadsim.lammps.datafile import MDANALYSIS_ATOM_STYLE, write_data
from wadsim.lammps.dumps import PAIR_COLUMNS, write_atoms_dump
from wadsim.fibres.generate import generate_wad
from wadsim.model.calibration import calibrate

n_beads, density, b = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
wad = generate_wad(persistence_length=50, bead_spacing=b, total_length=n_beads * b, seed=1)
coeffs = calibrate(b)
law = ContactLaw.from_coefficients(coeffs)
side = float(wad.box[0])
height = wad.total_length / (side * side * density)
pos = wad.positions.copy()
pos[:, 2] = 0.5 + (pos[:, 2] - 0.5) * (height - 1) / (wad.box[2] - 1)
with tempfile.TemporaryDirectory() as tmp:
    tmp = Path(tmp)
    box = np.array([[0, side], [0, side], [0, max(height, wad.box[2])]])
    write_data(tmp / "wad.data", wad, coeffs, box_lo=box[:, 0], box_hi=box[:, 1])
    write_atoms_dump(tmp / "atoms.dump", 1, pos, wad.fibre_id + 1, box)
    pairs, contact = near_pairs(pos, wad.fibre_id, wad.contour, b)
    i, j = pairs.i[contact], pairs.j[contact]
    f = law.forces(pos, i, j)
    r = np.linalg.norm(pos[i] - pos[j], axis=1)
    rows = np.column_stack([i + 1, j + 1, r, f])
    with open(tmp / "contacts.dump", "w") as fh:
        fh.write(f"ITEM: TIMESTEP\n1\nITEM: NUMBER OF ENTRIES\n{len(i)}\n"
                 "ITEM: BOX BOUNDS ff ff ff\n" + "".join(f"{lo} {hi}\n" for lo, hi in box) +
                 f"ITEM: ENTRIES {' '.join(PAIR_COLUMNS)}\n")
        np.savetxt(fh, rows, fmt=["%d", "%d", "%.17g", "%.17g", "%.17g", "%.17g"])
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    u = mda.Universe(str(tmp / "wad.data"), str(tmp / "atoms.dump"), format="LAMMPSDUMP",
                     atom_style=MDANALYSIS_ATOM_STYLE["bpm"], dt=coeffs.timestep)
    t_open = time.perf_counter() - t0
    ana = LoadBearingContacts(u.atoms, wad.contour, law, b,
                              pair_dumps=[tmp / "contacts.dump"])
    t0 = time.perf_counter()
    ana.run()
    t_frame = time.perf_counter() - t0
    t0 = time.perf_counter()
    LoadBearingContacts(u.atoms, wad.contour, law, b, exponential_samples=0).run()
    t_bare = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    res = ana.results.frames.iloc[0]
    print(json.dumps({"beads": wad.n_beads, "fibres": wad.n_fibres, "rho_d2": density,
                      "bead_contacts": int(res["n_bead_contacts"]),
                      "crossings": int(res["n_geom_contacts"]),
                      "lc_over_d": float(res["lc_over_d"]),
                      "open_universe_s": t_open, "frame_s": t_frame,
                      "frame_no_check_no_test_s": t_bare,
                      "analysis_rss_mib": (peak - base) / 1024, "peak_rss_mib": peak / 1024}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 50_000, 200_000])
    parser.add_argument("--density", type=float, default=0.03,
                        help="ρ·d² the generated wads are squeezed to (default 0.03)")
    parser.add_argument("--bead-spacing", type=float, default=0.5)
    parser.add_argument("-o", "--output", "--out", type=Path, default=Path("bench_results/bench_analysis.csv"))
    args = parser.parse_args()
    rows = []
    for n in args.sizes:
        out = subprocess.run([sys.executable, "-c", _CHILD, str(n), str(args.density),
                              str(args.bead_spacing)], capture_output=True, text=True)
        if out.returncode:
            sys.exit(f"benchmark child for {n} beads failed:\n{out.stderr}")
        rows.append({"target_beads": n, "bead_spacing": args.bead_spacing,
                     **json.loads(out.stdout.splitlines()[-1])})
    table = pd.DataFrame(rows)
    table["under_5s"] = table["frame_s"] < 5
    report(table, args.output)

if __name__ == "__main__":
    main()
