"""What sets the l_c slope: fit conditions side by side, with the realization as the unit.

Each condition is NAME=RUN [RUN ...], the run folders (or archives) of one case:

    python scripts/attribution.py -o docs/attribution \
        --condition fair25 docs/study_fair25/unrelaxed_rho0/seed* \
        --condition fibre31 docs/study_attribution/fibre31/unrelaxed_rho0/seed* \
        --baseline fair25 --scale fair20 fair25

writes attribution.csv (slope and n per condition and estimator: the paper's, the
Poisson ML L/(2N), and what censoring by fibre ends alone predicts; realization
intervals; the groups), attribution_realizations.csv, attribution_effects.csv (each
condition against the baseline: paired by seed where they share wads, Welch where not),
attribution_frames.csv (frame by frame against the baseline's run of the same wad at the
same density: the ratios of S and of both l_c estimators, and the holds),
attribution_frame_effects.csv (those ratios per frame over the seeds: geometric mean and
t interval),
attribution_extrapolation.csv (slope = s_inf + a*d/l_c(rho0) over the --scale
conditions), attribution_unpaired_frames.csv (each condition on other wads against the
baseline at the same rho/rho0, on the seeds' means) and fig_attribution.png, as one set (see
wadsim.study.attribution).
--rho-over-rho0 LO HI fits every condition over the same relative range, where their
runs compress to different ratios or keep different frames as settled.
"""

from __future__ import annotations

import argparse
import sys

from wadsim.errors import WadsimError
from wadsim.study.attribution import attribution


def main() -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("-o", "--output", "--out", required=True, help="folder for the tables and figure")
    parser.add_argument("--condition", nargs="+", action="append", required=True,
                        metavar=("NAME", "RUN"),
                        help="a condition's name, then its run folders (repeatable)")
    parser.add_argument("--baseline", help="compare every condition with this one")
    parser.add_argument("--scale", nargs="+", default=[], metavar="NAME",
                        help="conditions that differ in scale only: extrapolated in l_c(rho0)")
    parser.add_argument("--rho-over-rho0", type=float, nargs=2, metavar=("LO", "HI"),
                        help="fit every condition over LO <= rho/rho0 <= HI only "
                        "(1 <= LO < HI), to compare conditions that compress to different "
                        "ratios or keep different frames as settled")
    args = parser.parse_args()
    conditions = {}
    for name, *runs in args.condition:
        if not runs:
            print(f"attribution: condition {name!r} names no run folder", file=sys.stderr)
            return 2
        conditions[name] = runs
    try:
        table = attribution(conditions, args.output, baseline=args.baseline,
                            scale=args.scale, rho_over_rho0_range=args.rho_over_rho0)
    except WadsimError as exc:
        print(f"attribution: {exc}", file=sys.stderr)
        return 2
    cols = ["condition", "quantity", "estimator", "n_realizations", "exponent_mean",
            "exponent_lo", "exponent_hi", "lc0_over_d", "fibre_length_mean_over_lc0"]
    print(table[cols].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
