"""Friction and load–unload cycles at the smoke scale: one case per friction coefficient,
realizations by seed, each a resumable wadsim run, then the report (cycles.csv, the S(ρ)
loops of figc_cycles, and Figs. 2 and 4 of the loading branches).

Every case is the ``smoke`` preset (ρ0 at 1.5 times its measured load-bearing onset) with
μ = μ_wall = MU, compressed to ``--compaction`` ρ0, then unloaded back to ρ0's gap and
reloaded ``--cycles`` times with ``--cycle-frames`` frames a branch. Frictional wads are
stiffer and their contacts deeper at a given density, so ρ_max stays below the densities
where a frictional smoke wad's contacts reach the overlap guard (docs/friction.md).

    python scripts/study_friction_cycles.py -o friction --mu 0 0.1 0.3 --seeds 1 2
    python scripts/study_friction_cycles.py -o friction --report-only

A complete run folder (``OUT/mu<MU>/seed<k>``) is skipped and a killed one resumes.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from wadsim import run
from wadsim.errors import WadsimError
from wadsim.scene import Scene
from wadsim.study.report import SUMMARY_TXT, report


def scene(mu: float, seed: int, args: argparse.Namespace) -> Scene:
    return Scene.preset("smoke").with_settings([
        f"friction={mu!r}", f"wall_friction={mu!r}", f"seed={seed}",
        f"compaction_ratio={args.compaction!r}", f"n_frames={args.frames}",
        f"n_cycles={args.cycles}", f"cycle_frames={args.cycle_frames}",
        "unload_strain_fraction=0.0", "protocol_check=false"])


def folder(out: Path, mu: float, seed: int) -> Path:
    return out / f"mu{mu:g}" / f"seed{seed}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("-o", "--output", "--out", type=Path, required=True)
    parser.add_argument("--mu", type=float, nargs="+", default=[0.0, 0.1, 0.3])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--compaction", type=float, default=1.5, help="rho_max / rho0")
    parser.add_argument("--frames", type=int, default=4, help="loading frames from rho0")
    parser.add_argument("--cycles", type=int, default=2)
    parser.add_argument("--cycle-frames", type=int, default=3)
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args(argv)
    runs = [(mu, seed) for mu in args.mu for seed in args.seeds]
    if not args.report_only:
        for mu, seed in runs:
            start = time.perf_counter()
            try:
                run(folder(args.output, mu, seed), scene(mu, seed, args), quiet=True)
            except WadsimError as exc:
                print(f"mu {mu:g} seed {seed}: {exc}", file=sys.stderr, flush=True)
                continue
            print(f"mu {mu:g} seed {seed}: {time.perf_counter() - start:.0f} s", flush=True)
    done = [folder(args.output, mu, seed) for mu, seed in runs
            if (folder(args.output, mu, seed) / "results.csv").is_file()]
    if not done:
        print("no complete run to report", file=sys.stderr)
        return 1
    report(done, args.output / "report")
    print((args.output / "report" / SUMMARY_TXT).read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
