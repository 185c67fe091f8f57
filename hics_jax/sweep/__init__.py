"""Sweeps at scale: setups × scenarios × parameter grids × seeds, resumable and multi-host."""

from ._digest import digest_of, file_sha256, flat_fields
from ._run import assemble, run_sweep
from ._study import SweepStudy, load_study

__all__ = [
    "SweepStudy",
    "assemble",
    "digest_of",
    "file_sha256",
    "flat_fields",
    "load_study",
    "run_sweep",
]
