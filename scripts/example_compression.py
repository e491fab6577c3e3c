"""The smallest real compression, end to end: build, LAMMPS run, contact analysis, plots.

    python scripts/example_compression.py [OUTDIR]      (default: runs/smoke; ~1 minute)

Equivalent to ``python -m wadsim run --preset smoke -o OUTDIR`` followed by the plots.
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import wadsim  # noqa: E402
from wadsim.fibres.wad import Wad  # noqa: E402
from wadsim.lammps.dumps import read_atoms_dump  # noqa: E402
from wadsim.rundir import RunDir  # noqa: E402
from wadsim.study.plotting import plot_segment_length, plot_stress, plot_wad  # noqa: E402

parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
parser.add_argument("outdir", nargs="?", default="runs/smoke",
                    help="run folder: the smoke preset is built there unless the folder holds "
                         "a build, and run unless complete (default: %(default)s)")
out = Path(parser.parse_args().outdir)
results = wadsim.run(out, None if RunDir(out).is_built() else wadsim.Scene.preset("smoke"))
print(results[["frame", "stage", "rho_d2", "S_top_over_Ef", "S_bottom_over_Ef", "settled",
               "n_load_contacts", "lc_over_d", "n_geom_contacts", "lc_geom_over_d"]]
      .to_string(index=False, float_format=lambda v: f"{v:.4g}"))

wad = Wad.load(out / "wad.npz")
run_dir = RunDir(out)
last = run_dir.frames().iloc[-1]
# The wad as the last frame holds it, between the punches (bonds stretch a little, so it
# is the generated wad's topology with the snapshot's positions).
squashed = Wad(positions=read_atoms_dump(run_dir.snapshot("atoms", int(last["frame"])))
               .positions, fibre_id=wad.fibre_id, contour=wad.contour,
               box=[wad.box[0], wad.box[1], last["h_over_d"]], bead_spacing=wad.bead_spacing,
               centreline=wad.centreline[:0], centreline_fibre=wad.centreline_fibre[:0])
fig, (ax_wad, ax_last, ax_s, ax_l) = plt.subplots(
    1, 4, figsize=(19, 4.8), gridspec_kw={"width_ratios": [0.8, 1.3, 1.3, 1.3]})
plot_wad(wad, ax=ax_wad, projection="xz")
ax_wad.set_title(f"generated, ρ·d² = {wad.density:.3g}\n{wad.n_fibres} fibres, "
                 f"{wad.n_beads} beads", fontsize=10)
# The squashed wad at its own height (on the generated wad's scale it would fill a
# tenth of its panel): the title says how far it was squeezed.
plot_wad(squashed, ax=ax_last, projection="xz")
ax_last.set_title(f"frame {int(last['frame'])}, ρ·d² = {last['rho_d2']:.3g}\n"
                  f"h = {wad.box[2]:.3g} d → {last['h_over_d']:.3g} d", fontsize=10)
plot_stress(results, ax=ax_s)
plot_segment_length(results, ax=ax_l)
fig.tight_layout()
fig.savefig(out / "compression.png", dpi=120)
print(f"wrote {out / 'results.csv'} and {out / 'compression.png'}")
