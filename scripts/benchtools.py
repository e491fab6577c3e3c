"""Shared by the benchmark scripts: print a result table and write it as CSV atomically."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from wadsim.fileio import atomic_write_text


def report(table: pd.DataFrame, out: Path) -> None:
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    atomic_write_text(out, table.to_csv(index=False))
    print(f"written {out}")


if __name__ == "__main__":
    import sys

    print(__doc__.strip())
    print("A module the benchmark scripts import (report); it has nothing to "
          "run. The benchmarks are scripts/bench_*.py: `python scripts/bench_NAME.py "
          "--help`.")
    sys.exit(0)
