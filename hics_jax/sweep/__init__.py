"""Sweeps at scale: setups × scenarios × parameter grids × seeds, resumable and multi-host."""

from ._run import assemble, run_sweep
from ._study import SweepStudy, load_study

__all__ = ["SweepStudy", "assemble", "load_study", "run_sweep"]
