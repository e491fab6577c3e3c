"""What friction costs: the same compression without and with Coulomb friction, timed in
one session, one run after the other.

Each variant is the ``smoke`` preset's wad compressed from its generated density to
``--compaction``·ρ0 (no protocol check, no cycles), with μ = μ_wall = MU. LAMMPS' own loop
times (every ``run`` of the deck, from ``log.lammps``) give the cost per atom-step; the
whole run's steps and wall time give the cost of the run, which also holds the halved
default timestep of a frictional scene (``FRICTION_TIMESTEP_FACTOR``) and holds that end
earlier or later. ``--same-timestep`` adds a variant per μ > 0 at the frictionless
timestep, which isolates the per-step cost of the contact history (it may blow up at the
higher densities: such a row says so).

    python scripts/bench_friction.py [--mu 0 0.1 0.3] [--compaction 1.5] [--same-timestep]
"""

from __future__ import annotations

import argparse
import re
import tempfile
import time
from pathlib import Path

import pandas as pd
from benchtools import report

from wadsim import run
from wadsim.errors import WadsimError
from wadsim.rundir import RunDir
from wadsim.scene import Scene

_LOOP = re.compile(r"Loop time of ([\d.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")


def loop_totals(log: str) -> tuple[float, int, int]:
    """Wall seconds, steps and atoms of every ``run`` in a LAMMPS log."""
    loops = [(float(m[1]), int(m[3]), int(m[4])) for m in _LOOP.finditer(log)]
    return sum(w for w, _, _ in loops), sum(s for _, s, _ in loops), max(a for *_, a in loops)


def measure(folder: Path, scene: Scene) -> dict:
    start = time.perf_counter()
    try:
        frames = run(folder, scene, quiet=True, analyse=False)
        failure = ""
    except WadsimError as exc:
        frames, failure = None, str(exc).split(":")[0]
    wall = time.perf_counter() - start
    lammps_s, steps, atoms = loop_totals((folder / "log.lammps").read_text())
    row = {"timestep": RunDir(folder).record().coefficients.timestep, "steps": steps,
           "lammps_s": lammps_s, "wall_s": wall, "atom_steps_per_s": atoms * steps / lammps_s,
           "failure": failure}
    if frames is not None:
        last = frames.iloc[-1]
        row.update(frames=len(frames), settled=int(frames["settled"].sum()),
                   rho_max_d2=last["rho_d2"], S_max_over_Ef=last["S_top_over_Ef"])
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--mu", type=float, nargs="+", default=[0.0, 0.1, 0.3])
    parser.add_argument("--compaction", type=float, default=1.5)
    parser.add_argument("--same-timestep", action="store_true")
    parser.add_argument("-o", "--output", "--out", type=Path, default=Path("bench_results/bench_friction.csv"))
    args = parser.parse_args()
    base = Scene.preset("smoke").with_settings([f"compaction_ratio={args.compaction!r}",
                                                "protocol_check=false"])
    variants = [(mu, None) for mu in args.mu]
    if args.same_timestep:
        dt = base.model.timestep_fraction * base.generation.bead_spacing
        variants += [(mu, dt) for mu in args.mu if mu > 0]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (mu, dt) in enumerate(variants):
            settings = [f"friction={mu!r}", f"wall_friction={mu!r}"]
            if dt is not None:
                settings.append(f"timestep={dt!r}")
            row = measure(Path(tmp) / f"v{k}", base.with_settings(settings))
            rows.append({"mu": mu, "timestep_given": dt is not None, **row})
            print(f"mu {mu:g}{' (frictionless dt)' if dt else ''}: {row['wall_s']:.0f} s",
                  flush=True)
    table = pd.DataFrame(rows)
    plain = table[(table["mu"] == 0)].iloc[0]
    table["cost_per_step_ratio"] = plain["atom_steps_per_s"] / table["atom_steps_per_s"]
    table["run_cost_ratio"] = table["lammps_s"] / plain["lammps_s"]
    report(table, args.output)


if __name__ == "__main__":
    main()
