"""hics_jax: batched Monte Carlo ride dynamics of a Formula Student car, passive vs HIS.

The public API. Float64 is switched on at import, since the models' accuracy bars (SPEC §10)
are set in float64; pass ``Setup.astype(jnp.float32)`` for single precision.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from . import models, optimize  # noqa: E402
from ._config import (  # noqa: E402
    BUILTIN_SETUPS,
    damping_from_ratio,
    load_setup,
    load_vehicle,
    setup_from_dict,
)
from ._errors import ConfigError, InputError  # noqa: E402
from ._setup import (  # noqa: E402
    Damper,
    HISuspension,
    LapSimParams,
    PassiveSuspension,
    Setup,
    TravelStops,
    Tyre,
    Vehicle,
)
from .engine import Results, RoadSpec, SolverConfig, simulate  # noqa: E402
from .inputs._scenario import ConstantSpeed, Lap  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "BUILTIN_SETUPS",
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
    "load_setup",
    "load_vehicle",
    "models",
    "optimize",
    "setup_from_dict",
    "simulate",
]
