"""The ``[optimize]`` table of a config file, parsed by the library.

```toml
[optimize]
free = ["k_b", "c_b"]          # parameter names (default: the model's DEFAULT_FREE)
scenario = "both"              # constant | lap | both
speed = "25 m/s"               # constant-speed case; duration, track as for make_scenarios
seeds = 12                     # TrainConfig.n_train; val_seeds, val_offset, steps, lr ...
method = "adam"                # or "random" (samples, search_seed)
objective = "grip-pitch"       # or "laptime": the ride-coupled lap time on `track`
gradient = "auto"              # or "forward", "reverse" (TrainConfig.gradient)

[optimize.weights]             # Weights
grip = 0.7

[optimize.limits]              # Limits
ride_height = "35 mm"

[optimize.bounds]              # per parameter, [lower, upper], in the parameter's unit
k_b = ["200 N/mm", "500 N/mm"]
```

Every default comes from the dataclass or function that uses the setting (:class:`TrainConfig`,
:class:`Weights`, :class:`Limits`, :class:`Problem`, :func:`make_scenarios`,
:func:`random_search`), so there is one place to change each. Numeric values go through the
setup loader's :func:`~hics_jax._config.parse_table` (units, ranges, one-line errors naming the
key); the kind of a bound is the parameter registry's.
"""

from __future__ import annotations

import dataclasses
import inspect
from pathlib import Path
from typing import Any

from .. import _registry as registry
from .._config import Field, parse_table, read_toml
from .._errors import ConfigError, InputError
from ._constraints import Limits
from ._objective import Problem, Weights, make_scenarios
from ._train import TrainConfig, optimize, random_search

# Config key -> TrainConfig field (the config and the command line say "seeds").
_TRAIN_KEYS = {"seeds": "n_train", "val_seeds": "n_val", "val_offset": "val_offset",
               "steps": "steps", "lr": "lr", "clip_norm": "clip_norm",
               "val_every": "val_every", "patience": "patience", "bound_factor": "bound_factor",
               "gradient": "gradient"}
_INT_KEYS = ("seeds", "val_seeds", "val_offset", "steps", "val_every", "patience",
             "master_seed", "samples", "search_seed")
_STR_KEYS = ("scenario", "track", "method", "objective", "gradient")
_QUANTITIES = {"speed": Field("velocity", "positive"), "duration": Field("time", "positive"),
               "lr": Field("dimensionless", "positive"),
               "clip_norm": Field("dimensionless", "positive"),
               "bound_factor": Field("dimensionless", "positive")}
_WEIGHTS = {"grip": Field("dimensionless", "nonnegative"),
            "pitch": Field("dimensionless", "nonnegative")}
_LIMITS = {"roll_gradient": Field("dimensionless", "positive"),
           "ride_height": Field("length", "positive"),
           "aero_speed": Field("velocity", "positive"),
           "penalty": Field("dimensionless", "positive")}


def _defaults_of(cls) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


def _keyword_defaults(fn) -> dict[str, Any]:
    return {k: p.default for k, p in inspect.signature(fn).parameters.items()
            if p.default is not inspect.Parameter.empty}


def optimize_defaults() -> dict[str, Any]:
    """Every setting of ``hics optimize`` at its default, by config key.

    Example:
        >>> d = optimize_defaults()
        >>> d["seeds"], d["lr"], d["duration"], d["w_grip"], d["limit_ride_height"], d["samples"]
        (12, 0.05, 8.0, 0.5, 0.04, 100)
    """
    train = _defaults_of(TrainConfig)
    scen = _keyword_defaults(make_scenarios)
    search = _keyword_defaults(random_search)
    out: dict[str, Any] = {"free": None, "scenario": "constant", "method": "adam",
                           "objective": _keyword_defaults(optimize)["objective"],
                           "master_seed": _defaults_of(Problem)["master_seed"],
                           "speed": scen["speed"], "duration": scen["duration"],
                           "track": scen["track"], "samples": search["samples"],
                           "search_seed": search["seed"]}
    out.update({k: train[f] for k, f in _TRAIN_KEYS.items()})
    out.update({f"w_{k}": v for k, v in _defaults_of(Weights).items()})
    out.update({f"limit_{k}": v for k, v in _defaults_of(Limits).items() if k in _LIMITS})
    out["bounds"] = {}
    return out


def read_optimize_config(path: str | Path) -> dict[str, Any]:
    """The settings a config file's ``[optimize]`` table gives, validated, in SI.

    Only the keys the file sets are returned (the caller lays them over
    :func:`optimize_defaults` and under its own options); ``weights`` and ``limits`` become
    ``w_<key>`` and ``limit_<key>``, ``bounds`` a dict of ``(lower, upper)``.

    Raises:
        ConfigError: one line naming the key.

    Example:
        >>> import tempfile
        >>> p = Path(tempfile.mkdtemp()) / "opt.toml"
        >>> _ = p.write_text('''
        ... [optimize]
        ... free = ["k_b"]
        ... speed = "90 km/h"
        ... seeds = 4
        ... [optimize.limits]
        ... ride_height = "35 mm"
        ... [optimize.bounds]
        ... k_b = ["200 N/mm", "500 N/mm"]
        ... ''')
        >>> c = read_optimize_config(p)
        >>> c["free"], c["speed"], c["seeds"], c["limit_ride_height"], c["bounds"]["k_b"]
        ('k_b', 25.0, 4, 0.035, (200000.0, 500000.0))
        >>> _ = p.write_text('[optimize]\\nstpes = 3\\n')
        >>> try:
        ...     read_optimize_config(p)
        ... except ValueError as err:  # a ConfigError
        ...     print(str(err)[:42])
        opt.toml [optimize]: unknown key 'stpes' (
    """
    path = Path(path)
    table = read_toml(path, "optimize config").get("optimize")
    if not isinstance(table, dict):
        raise ConfigError(f"{path.name}: missing table [optimize]")
    where = f"{path.name} [optimize]"
    allowed = sorted({*optimize_defaults(), "weights", "limits", "bounds"}
                     - {k for k in optimize_defaults() if k.startswith(("w_", "limit_"))})
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(allowed)})")
    out: dict[str, Any] = {}
    numbers = {k: v for k, v in table.items() if k in _QUANTITIES}
    out.update(parse_table(numbers, {k: _QUANTITIES[k] for k in numbers}, where))
    for k, v in table.items():
        w = f"{where} {k}"
        if k == "free":
            if isinstance(v, str):
                out[k] = v
            elif isinstance(v, list) and v and all(isinstance(x, str) for x in v):
                out[k] = ",".join(v)
            else:
                raise ConfigError(f"{w}: expected a list of parameter names")
        elif k in _STR_KEYS:
            if not isinstance(v, str):
                raise ConfigError(f"{w}: expected a string, got {v!r}")
            out[k] = v
        elif k in _INT_KEYS:
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ConfigError(f"{w}: expected an integer >= 0, got {v!r}")
            out[k] = v
    for sub, schema, prefix in (("weights", _WEIGHTS, "w_"), ("limits", _LIMITS, "limit_")):
        if sub in table:
            given = table[sub]
            if not isinstance(given, dict):
                raise ConfigError(f"{where}.{sub}: expected a table")
            unknown = sorted(set(given) - set(schema))
            if unknown:
                raise ConfigError(f"{where}.{sub}: unknown key {unknown[0]!r} "
                                  f"(allowed: {', '.join(schema)})")
            vals = parse_table(given, {k: schema[k] for k in given}, f"{where}.{sub}")
            out.update({prefix + k: x for k, x in vals.items()})
    if "bounds" in table:
        out["bounds"] = _bounds(table["bounds"], f"{where}.bounds")
    return out


def _bounds(table: Any, where: str) -> dict[str, tuple[float, float]]:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table")
    out = {}
    for name, pair in table.items():
        try:
            kind = registry.kind_of(name)
        except InputError:
            raise ConfigError(f"{where}: unknown parameter {name!r}") from None
        if not (isinstance(pair, list) and len(pair) == 2):
            raise ConfigError(f"{where} {name}: expected [lower, upper]")
        lo_hi = parse_table({"lower": pair[0], "upper": pair[1]},
                            {"lower": Field(kind), "upper": Field(kind)}, f"{where} {name}")
        out[name] = (lo_hi["lower"], lo_hi["upper"])
    return out


def train_config(cfg: dict[str, Any]) -> TrainConfig:
    """The :class:`TrainConfig` of merged settings (config keys, see the module docstring)."""
    def value(k):
        if k in _STR_KEYS:
            return str(cfg[k])
        return int(cfg[k]) if k in _INT_KEYS else float(cfg[k])

    return TrainConfig(**{f: value(k) for k, f in _TRAIN_KEYS.items()})


def weights_and_limits(cfg: dict[str, Any]) -> tuple[Weights, Limits]:
    """The :class:`Weights` and :class:`Limits` of merged settings."""
    w = Weights(**{k: float(cfg[f"w_{k}"]) for k in _WEIGHTS})
    lim = Limits(**{k: float(cfg[f"limit_{k}"]) for k in _LIMITS})
    return w, lim
