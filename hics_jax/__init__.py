"""hics_jax: batched Monte Carlo ride dynamics of a Formula Student car, passive vs HIS.

The public API. The engine computes in float64 by default, since its accuracy bars are set in
float64: call :func:`enable_x64` once (importing the package changes no JAX setting), or pass
``dtype=jnp.float32`` to :func:`simulate` for single precision.
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the names, for readers and type checkers; at run time they load lazily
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
        LapTimeParams,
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
    from .inputs import ConstantSpeed, Lap
    from .laptime import LapTimeConfig, LapTimeResult, lap_time

# Where each public name lives. Importing the package imports none of them (nor JAX), so the
# ``hics`` command can configure JAX and equinox before they load; the first use of a name
# imports its module.
_EXPORTS = {
    **dict.fromkeys(("BUILTIN_SETUPS", "damping_from_ratio", "load_setup", "load_vehicle",
                     "setup_from_dict"), "._config"),
    **dict.fromkeys(("ConfigError", "InputError"), "._errors"),
    "enable_x64": "._precision",
    **dict.fromkeys(("LapTimeConfig", "LapTimeResult", "lap_time"), ".laptime"),
    **dict.fromkeys(("Damper", "HISuspension", "LapSimParams", "LapTimeParams",
                     "PassiveSuspension", "Setup",
                     "TravelStops", "Tyre", "Vehicle"), "._setup"),
    **dict.fromkeys(("BatchConfig", "BatchSolution", "Results", "RoadSpec", "SolverConfig",
                     "simulate", "solve_batch"), ".engine"),
    **dict.fromkeys(("ConstantSpeed", "Lap"), ".inputs._scenario"),
    "models": None,
    "optimize": None,
}


def __getattr__(name: str):
    import importlib

    if name not in _EXPORTS:
        raise AttributeError(f"module 'hics_jax' has no attribute {name!r}")
    where = _EXPORTS[name]
    if where is None:
        value = importlib.import_module(f".{name}", __name__)
    else:
        value = getattr(importlib.import_module(where, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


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
    "LapTimeConfig",
    "LapTimeParams",
    "LapTimeResult",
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
    "lap_time",
    "load_setup",
    "load_vehicle",
    "models",
    "optimize",
    "setup_from_dict",
    "simulate",
    "solve_batch",
]
