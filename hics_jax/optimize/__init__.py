"""Gradient-based setup optimisation: optax on log-parameters through the solve.

``optimize(setup, free)`` tunes named suspension parameters for a grip-and-pitch objective
on fixed training seeds, under a roll-gradient and an aero ride-height limit, validating on
held-out seeds. ``random_search`` is the gradient-free baseline with a forward-solve budget.
See docs/optimisation.md.
"""

from ._constraints import (
    RAD2DEG,
    Limits,
    aero_ride_height_change,
    constraint_report,
    constraint_values,
    penalty,
    roll_gradient,
)
from ._io import setup_toml, write_setup_toml
from ._laptime import OBJECTIVES
from ._objective import (
    SCENARIOS,
    Problem,
    Weights,
    combine,
    evaluate_terms,
    make_scenarios,
    static_wheel_loads,
    summarize_terms,
    terms_from_metrics,
)
from ._params import (
    DEFAULT_FREE,
    HIS_PARAMS,
    PASSIVE_PARAMS,
    apply_params,
    get_values,
    log_bounds,
    parse_free,
    set_values,
)
from ._report import write_report
from ._settings import (
    optimize_defaults,
    read_optimize_config,
    train_config,
    weights_and_limits,
)
from ._train import OptimizeResult, TrainConfig, make_optimizer, optimize, random_search

__all__ = [
    "DEFAULT_FREE",
    "HIS_PARAMS",
    "OBJECTIVES",
    "PASSIVE_PARAMS",
    "RAD2DEG",
    "SCENARIOS",
    "Limits",
    "OptimizeResult",
    "Problem",
    "TrainConfig",
    "Weights",
    "aero_ride_height_change",
    "apply_params",
    "combine",
    "constraint_report",
    "constraint_values",
    "evaluate_terms",
    "get_values",
    "log_bounds",
    "make_optimizer",
    "make_scenarios",
    "optimize",
    "optimize_defaults",
    "parse_free",
    "penalty",
    "random_search",
    "read_optimize_config",
    "roll_gradient",
    "set_values",
    "setup_toml",
    "static_wheel_loads",
    "summarize_terms",
    "terms_from_metrics",
    "train_config",
    "weights_and_limits",
    "write_report",
    "write_setup_toml",
]
