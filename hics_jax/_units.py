"""Unit-checked parsing of config values with pint.

A config value is a plain number, taken as already in SI, or a string such as ``"7138 N/m"``
or ``"3407 N*m/deg"``, which pint converts to SI after checking its dimension.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING, Any

from ._errors import ConfigError

if TYPE_CHECKING:
    import pint

# Names of the SI unit each kind of quantity is stored in; pint checks the dimension.
SI_UNITS: dict[str, str] = {
    "dimensionless": "dimensionless",
    "length": "m",
    "mass": "kg",
    "inertia": "kg*m^2",
    "time": "s",
    "velocity": "m/s",
    "acceleration": "m/s^2",
    "stiffness": "N/m",
    "damping": "N*s/m",
    "roll_stiffness": "N*m/rad",
    "density": "kg/m^3",
    "area": "m^2",
    "power": "W",
    "force": "N",
    "angle": "rad",
    "inverse_length": "1/m",
}


@lru_cache(maxsize=1)
def unit_registry() -> pint.UnitRegistry:
    """The package's one pint registry (building one is slow, so it is cached).

    pint is imported here, on the first string with a unit, not with the module: a plain
    number (and ``hics --help``, or a refusal of a size) never pays its 0.25 s import.
    """
    import pint

    return pint.UnitRegistry()


def parse_quantity(value: Any, kind: str, where: str) -> float:
    """Convert a config value to a float in the SI unit of ``kind``.

    Args:
        value: a number (already SI) or a string with a unit, e.g. ``"0.2 m/s"``.
        kind: a key of :data:`SI_UNITS`, e.g. ``"stiffness"``.
        where: the config key, used in the error message, e.g. ``"[passive] k_f"``.

    Returns:
        The value in SI units, as a Python float.

    Raises:
        ConfigError: the value has the wrong type or dimension, or is not finite.

    Example:
        >>> parse_quantity("3407 N*m/deg", "roll_stiffness", "arb_f")
        195206.72...
        >>> parse_quantity(7138, "stiffness", "k_f")
        7138.0
    """
    si = SI_UNITS[kind]
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise ConfigError(
            f"{where}: expected a number or a string with a unit ({si}), "
            f"got {type(value).__name__} {value!r}"
        )
    if isinstance(value, str):
        ureg = unit_registry()
        try:
            q = ureg.Quantity(value.strip())
        except Exception as err:  # pint raises several unrelated types for bad strings
            raise ConfigError(f"{where}: cannot parse {value!r} as a quantity ({err})") from None
        if not isinstance(q, type(ureg.Quantity(1.0))):
            q = ureg.Quantity(float(q), "dimensionless")
        target = ureg.Quantity(1.0, si)
        if q.dimensionality != target.dimensionality:
            raise ConfigError(
                f"{where}: {value!r} has dimension {q.dimensionality}, "
                f"expected {target.dimensionality} ({si})"
            )
        try:
            out = float(q.to(si).magnitude)
        except Exception as err:
            raise ConfigError(f"{where}: cannot convert {value!r} to {si} ({err})") from None
    else:
        out = float(value)
    if not math.isfinite(out):
        raise ConfigError(f"{where}: value {value!r} is not a finite number")
    return out
