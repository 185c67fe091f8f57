"""The batched engine: diffrax solves over road seeds, online metrics, results, spectra.

Beyond the driver (:func:`simulate`) and its compiled programs (:class:`Executor`), a few of
the solve's own parts are public so that a caller can count, time or differentiate them on
their own (the benchmarks count one vector-field evaluation's FLOPs with XLA's
``cost_analysis``): :func:`vector_field` and :func:`observe_contact` with their ``args``
``(model, drive(vehicle), trace, roads, o_ref)``, :func:`initial_batch` for the start state
and ``o_ref``, :func:`drive` for the vehicle as a solve holds it, :func:`stable_step` for the
a-priori fixed step and :func:`whole_step` for the step a run takes (whole steps of its
duration).
"""

from .._xla import compiler_options
from ._accuracy import PILOT_SEEDS, whole_step
from ._core import (
    STATUS_DIVERGED,
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_SOLVER_FAILED,
    BatchSolution,
    initial_batch,
    observe_contact,
    prepare,
    solve_batch,
    solver_for,
    vector_field,
)
from ._excitation import Drive, drive
from ._executor import Executor
from ._lawson import Lawson4
from ._linear_rk4 import LinearRK4
from ._mappings import release_if_crowded
from ._methods import RK4, FixedStepMethod, FixedTsit5, Heun, Midpoint, Ralston
from ._metrics import (
    CONTACT_METRICS,
    METRICS,
    OUTPUTS,
    UNITS,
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
from ._results import STATUS_MEANING, Results, summarize
from ._roads import make_roads, make_roads_into
from ._simulate import simulate, simulate_setups
from ._solver import STIFF_STEP, SolverConfig, choose_solver
from ._spec import BatchConfig, RoadSpec
from ._spectral import spectral_prediction
from ._stability import setup_stability_bound, stable_step
from ._step_cache import StepCache, StepChoice, enclosing_step_cache

__all__ = [
    "CONTACT_METRICS",
    "METRICS",
    "OUTPUTS",
    "PILOT_SEEDS",
    "RK4",
    "STATUS_DIVERGED",
    "STATUS_MEANING",
    "STATUS_NONFINITE",
    "STATUS_OK",
    "STATUS_SOLVER_FAILED",
    "STIFF_STEP",
    "UNITS",
    "BatchConfig",
    "BatchSolution",
    "Drive",
    "Executor",
    "FixedStepMethod",
    "FixedTsit5",
    "Heun",
    "Lawson4",
    "LinearRK4",
    "Midpoint",
    "Ralston",
    "Results",
    "RoadSpec",
    "SolverConfig",
    "StepCache",
    "StepChoice",
    "choose_solver",
    "compiler_options",
    "contact_observation",
    "drive",
    "enclosing_step_cache",
    "finalize",
    "finalize_tracking",
    "initial_batch",
    "lifted_time",
    "make_roads",
    "make_roads_into",
    "observe_contact",
    "output_matrices",
    "outputs",
    "prepare",
    "release_if_crowded",
    "seed_indices",
    "setup_stability_bound",
    "simulate",
    "simulate_setups",
    "solve_batch",
    "solver_for",
    "spectral_prediction",
    "stable_step",
    "summarize",
    "track_start",
    "track_step",
    "vector_field",
    "whole_step",
]
