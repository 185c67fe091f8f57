"""The batched engine: diffrax solves over road seeds, online metrics, results, spectra."""

from .._xla import compiler_options
from ._core import (
    STATUS_DIVERGED,
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_SOLVER_FAILED,
    BatchSolution,
    prepare,
    solve_batch,
)
from ._executor import Executor
from ._mappings import release_if_crowded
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
from ._plan import seed_indices
from ._results import Results, summarize
from ._roads import make_roads, make_roads_into
from ._simulate import simulate, simulate_setups
from ._solver import SolverConfig
from ._spec import BatchConfig, RoadSpec
from ._spectral import spectral_prediction
from ._step_cache import StepCache, StepChoice, default_step_cache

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
    "Executor",
    "Results",
    "RoadSpec",
    "SolverConfig",
    "StepCache",
    "StepChoice",
    "compiler_options",
    "contact_observation",
    "default_step_cache",
    "finalize",
    "finalize_tracking",
    "lifted_time",
    "make_roads",
    "make_roads_into",
    "output_matrices",
    "outputs",
    "prepare",
    "release_if_crowded",
    "seed_indices",
    "simulate",
    "simulate_setups",
    "solve_batch",
    "spectral_prediction",
    "summarize",
    "track_start",
    "track_step",
]
