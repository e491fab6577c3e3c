"""The smallest real compression, end to end: build, LAMMPS run, contact analysis, plots.

    python scripts/example_compression.py [OUTDIR]      (default: runs/smoke; ~1 minute)

Equivalent to ``python -m wadsim run --preset smoke -o OUTDIR`` followed by the plots.
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import wadsim  # noqa: E402
from wadsim.study.plotting import plot_segment_length, plot_stress, plot_wad  # noqa: E402
from wadsim.fibres.wad import Wad  # noqa: E402

out = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/smoke")
results = wadsim.run(out, wadsim.Scene.preset("smoke"))
print(results[["frame", "stage", "rho_d2", "S_top_over_Ef", "S_bottom_over_Ef", "settled",
               "n_load_contacts", "lc_over_d", "n_geom_contacts", "lc_geom_over_d"]]
      .to_string(index=False, float_format=lambda v: f"{v:.4g}"))

fig, (ax_wad, ax_s, ax_l) = plt.subplots(1, 3, figsize=(15, 4.5))
plot_wad(Wad.load(out / "wad.npz"), ax=ax_wad, projection="xz")
plot_stress(results, ax=ax_s)
ax_s.set_title("hollow: frame not settled")
plot_segment_length(results, ax=ax_l)
fig.tight_layout()
fig.savefig(out / "compression.png", dpi=120)
print(f"wrote {out / 'results.csv'} and {out / 'compression.png'}")
