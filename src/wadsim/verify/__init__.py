"""``wadsim verify``: LAMMPS runs of hand-made fibres against beam theory and Hertz."""

from .scenes import SCENES, Check, run_verification

__all__ = ["SCENES", "Check", "run_verification"]
