"""Shared by the benchmark scripts: print a result table and write it as CSV atomically;
run a benchmark deck under LAMMPS on one rank or several."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pandas as pd

from wadsim.fileio import atomic_write_text


def report(table: pd.DataFrame, out: Path) -> None:
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    atomic_write_text(out, table.to_csv(index=False))
    print(f"written {out}")


#: The LAMMPS of this environment (the lammps wheel's ``lmp`` and mpich's ``mpiexec``).
BIN = Path(sys.executable).parent
#: LAMMPS' summary of a run: wall time, ranks, steps, atoms.
LOOP = re.compile(r"Loop time of ([\d.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")


def run_bench_deck(folder: Path, deck_text: str, ranks: int,
                   seconds: float | None = None) -> str:
    """Run ``deck_text`` in ``folder`` (as ``in.bench``; under ``mpiexec -n ranks`` above
    one rank; stopped by ``timer timeout`` after ``seconds`` where given) and return its
    log; a failed deck stops the script with LAMMPS' first error."""
    deck = folder / "in.bench"
    timer = f"timer timeout {seconds} every 10\n" if seconds else ""
    deck.write_text(timer + deck_text)
    cmd = [str(BIN / "mpiexec"), "-n", str(ranks)] if ranks > 1 else []
    cmd += [str(BIN / "lmp"), "-in", deck.name, "-log", "bench.log", "-screen", "none"]
    # One thread a rank: a user's OMP_NUM_THREADS would otherwise multiply the timed ranks.
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, cwd=folder, capture_output=True, text=True, env=env)
    log = (folder / "bench.log").read_text()
    if proc.returncode:
        errors = [ln for ln in log.splitlines() if "ERROR" in ln] or [proc.stderr[-500:]]
        sys.exit(f"benchmark deck failed ({ranks} ranks): {errors[0]}")
    return log


if __name__ == "__main__":
    print(__doc__.strip())
    print("A module the benchmark scripts import (report); it has nothing to "
          "run. The benchmarks are scripts/bench_*.py: `python scripts/bench_NAME.py "
          "--help`.")
    sys.exit(0)
