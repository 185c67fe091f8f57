"""hics_jax: batched Monte Carlo ride dynamics of a Formula Student car, passive vs HIS.

The public API. The engine computes in float64 by default, since its accuracy bars are set in
float64: call :func:`enable_x64` once (importing the package changes no JAX setting), or pass
``dtype=jnp.float32`` to :func:`simulate` for single precision.
"""

from . import models, optimize
from ._config import (
    BUILTIN_SETUPS,
    damping_from_ratio,
    load_setup,
    load_vehicle,
    setup_from_dict,
)
from ._errors import ConfigError, InputError
from ._precision import enable_x64
from ._setup import (
    Damper,
    HISuspension,
    LapSimParams,
    PassiveSuspension,
    Setup,
    TravelStops,
    Tyre,
    Vehicle,
)
from .engine import (
    BatchConfig,
    BatchSolution,
    Results,
    RoadSpec,
    SolverConfig,
    simulate,
    solve_batch,
)
from .inputs._scenario import ConstantSpeed, Lap

__version__ = "0.1.0"

__all__ = [
    "BUILTIN_SETUPS",
    "BatchConfig",
    "BatchSolution",
    "ConfigError",
    "ConstantSpeed",
    "Damper",
    "HISuspension",
    "InputError",
    "Lap",
    "LapSimParams",
    "PassiveSuspension",
    "Results",
    "RoadSpec",
    "Setup",
    "SolverConfig",
    "TravelStops",
    "Tyre",
    "Vehicle",
    "damping_from_ratio",
    "enable_x64",
    "load_setup",
    "load_vehicle",
    "models",
    "optimize",
    "setup_from_dict",
    "simulate",
    "solve_batch",
]
