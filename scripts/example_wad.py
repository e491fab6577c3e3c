"""Generate a small wad, save it, and plot two projections of it.

    python scripts/example_wad.py [OUTDIR]     (default: runs/example)
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from wadsim.fibres.generate import generate_wad  # noqa: E402
from wadsim.study.plotting import plot_wad  # noqa: E402

parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
parser.add_argument("outdir", nargs="?", default="runs/example",
                    help="folder for wad.npz and wad.png (default: %(default)s)")
out = Path(parser.parse_args().outdir)
# L_p = 20 d in a 5 L_p × 5 L_p box, 1500 L_p of fibre (the paper's proportions), generated
# at half the paper's reference density.
wad = generate_wad(persistence_length=20, seed=1)
wad.save(out / "wad.npz")
fig, (ax_xz, ax_xy) = plt.subplots(1, 2, figsize=(10, 6))
plot_wad(wad, ax=ax_xz, projection="xz")
plot_wad(wad, ax=ax_xy, projection="xy")
fig.tight_layout()
fig.savefig(out / "wad.png", dpi=120)
print(f"{wad.n_fibres} fibres, {wad.n_beads} beads, box {wad.box.round(1).tolist()} d, "
      f"ρ·d² = {wad.density:.4g}; wrote {out / 'wad.npz'} and {out / 'wad.png'}")
