"""The batched engine: diffrax solves over road seeds, online metrics, results, spectra."""

from .._xla import compiler_options
from ._metrics import (
    CONTACT_METRICS,
    METRICS,
    OUTPUTS,
    contact_observation,
    finalize,
    finalize_tracking,
    lifted_time,
    output_matrices,
    outputs,
    track_start,
    track_step,
)
from ._results import Results, summarize
from ._simulate import (
    STATUS_DIVERGED,
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_SOLVER_FAILED,
    BatchConfig,
    BatchSolution,
    RoadSpec,
    make_roads,
    make_roads_into,
    prepare,
    simulate,
    simulate_setups,
    solve_batch,
)
from ._solver import SolverConfig
from ._spectral import spectral_prediction

__all__ = [
    "CONTACT_METRICS",
    "METRICS",
    "OUTPUTS",
    "STATUS_DIVERGED",
    "STATUS_NONFINITE",
    "STATUS_OK",
    "STATUS_SOLVER_FAILED",
    "BatchConfig",
    "BatchSolution",
    "Results",
    "RoadSpec",
    "SolverConfig",
    "compiler_options",
    "contact_observation",
    "finalize",
    "finalize_tracking",
    "lifted_time",
    "make_roads",
    "make_roads_into",
    "output_matrices",
    "outputs",
    "prepare",
    "simulate",
    "simulate_setups",
    "solve_batch",
    "spectral_prediction",
    "summarize",
    "track_start",
    "track_step",
]
