"""Design constraints from the linearised model: roll gradient and aero ride-height change.

Both come from :func:`~hics_jax.models.static_equilibrium`, ``K q = Q``, so they are cheap,
exact for the linear springs, and differentiable in the setup:

- **Roll gradient**, deg/g: the body roll angle ``|φ|`` at rest under the loads of a steady
  1 g lateral acceleration (elastic, geometric and unsprung transfer, Eqs. 2–9), per g.
  It includes the tyres' compliance, as a roll gradient measured on the car would.
- **Aero ride-height change**, m: how far the body drops at the front and rear axle lines
  (``x - a1 θ`` and ``x + a2 θ``) under the downforce at ``aero_speed`` (Eq. 10), tyre
  deflection included. Reported as positive drops.

Constraints are ``value <= limit``. The optimiser adds the penalty
``μ Σ max(0, value / ((1 - margin) limit) - 1)²`` (a quadratic hinge on the relative
violation, starting 2% inside the limit), and every
report states each final value and whether it holds; a violated constraint is never hidden.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._constants import GRAVITY
from .._setup import Setup
from .._xla import filter_jit
from ..models import build_model, generalized_loads, static_equilibrium

RAD2DEG = 180.0 / 3.141592653589793


@dataclass(frozen=True)
class Limits:
    """Constraint limits (SI except the roll gradient).

    Attributes:
        roll_gradient: largest allowed roll gradient, deg/g. Both paper setups satisfy the
            default (passive 0.60, HIS 1.29 deg/g).
        ride_height: largest allowed static body drop at either axle line under downforce, m
            (passive 36.4 mm front, HIS 15.3 mm rear at 25 m/s).
        aero_speed: the reference speed of the downforce, m/s.
        penalty: ``μ``, the weight of the quadratic hinge penalty.
        margin: the penalty starts at ``(1 - margin) limit``, so that the small violation a
            penalty method settles at still lies inside the real limit.

    Example:
        >>> import hics_jax
        >>> lim = Limits(ride_height=0.030)  # 30 mm: tighter than the passive car's 36.4 mm
        >>> lim.roll_gradient, lim.ride_height
        (1.5, 0.03)
        >>> constraint_report(hics_jax.load_setup("bs19-passive"), lim)[
        ...     "ride_height_front_m"]["satisfied"]
        False
    """

    roll_gradient: float = 1.5
    ride_height: float = 0.040
    aero_speed: float = 25.0
    penalty: float = 100.0
    margin: float = 0.02


def roll_gradient(setup: Setup) -> Float[Array, ""]:
    """Roll angle per g of steady lateral acceleration, deg/g (linear model).

    Example:
        >>> import hics_jax
        >>> round(float(roll_gradient(hics_jax.load_setup("bs19-passive"))), 3)  # 0.595 without
        0.6
    """
    model = build_model(setup)
    dt = model.K.dtype
    loads = generalized_loads(setup.vehicle, jnp.zeros((), dt), jnp.asarray(GRAVITY, dt),
                              jnp.zeros((), dt))
    q = static_equilibrium(model, jnp.zeros(4, dt), loads)
    return jnp.abs(q[1]) * RAD2DEG


def aero_ride_height_change(setup: Setup, speed: float = 25.0) -> Float[Array, "2"]:
    """Static body drop at the front and rear axle lines under downforce at ``speed``, m.

    Example:
        >>> import hics_jax
        >>> [round(float(x) * 1e3, 1) for x in aero_ride_height_change(
        ...     hics_jax.load_setup("bs19-his"))]
        [15.1, 15.3]
    """
    model = build_model(setup)
    dt = model.K.dtype
    v = setup.vehicle
    loads = generalized_loads(v, jnp.asarray(speed, dt), jnp.zeros((), dt), jnp.zeros((), dt))
    q = static_equilibrium(model, jnp.zeros(4, dt), loads)
    front = q[0] - v.a1 * q[2]
    rear = q[0] + v.a2 * q[2]
    return -jnp.stack([front, rear])


# Compiled: the optimiser evaluates the constraints outside its compiled step too (each
# validation, report and lap-time step), where op-by-op dispatch of the two Newton solves
# cost a third of a second a call.
@filter_jit
def _constraint_arrays(setup: Setup, aero_speed: float) -> tuple[Array, Array]:
    return roll_gradient(setup), aero_ride_height_change(setup, aero_speed)


def constraint_values(setup: Setup, limits: Limits) -> dict[str, Array]:
    """``{"roll_gradient_deg_per_g", "ride_height_front_m", "ride_height_rear_m"}``.

    Example:
        >>> import hics_jax
        >>> v = constraint_values(hics_jax.load_setup("bs19-passive"), Limits())
        >>> sorted(v)
        ['ride_height_front_m', 'ride_height_rear_m', 'roll_gradient_deg_per_g']
        >>> rg, front = v["roll_gradient_deg_per_g"], v["ride_height_front_m"]
        >>> round(float(rg), 3), round(float(front) * 1e3, 1)  # deg/g, mm (body weight's moment in)
        (0.6, 36.6)
    """
    rg, rh = _constraint_arrays(setup, float(limits.aero_speed))
    return {
        "roll_gradient_deg_per_g": rg,
        "ride_height_front_m": rh[0],
        "ride_height_rear_m": rh[1],
    }


def _limit_of(name: str, limits: Limits) -> float:
    return limits.roll_gradient if name.startswith("roll") else limits.ride_height


def penalty(setup: Setup, limits: Limits) -> Float[Array, ""]:
    """``μ Σ max(0, value / ((1 - margin) limit) - 1)²``: zero well inside every limit.

    Example:
        >>> import hics_jax
        >>> s = hics_jax.load_setup("bs19-passive")  # roll gradient 0.595 deg/g
        >>> float(penalty(s, Limits()))
        0.0
        >>> bool(penalty(s, Limits(roll_gradient=0.5)) > 0)
        True
    """
    vals = constraint_values(setup, limits)
    scale = 1.0 - limits.margin
    viol = jnp.stack([jnp.maximum(v / (scale * _limit_of(k, limits)) - 1.0, 0.0)
                      for k, v in vals.items()])
    return limits.penalty * jnp.sum(viol * viol)


def constraint_report(setup: Setup, limits: Limits) -> dict[str, dict]:
    """Each constraint's value, limit and whether it holds, as plain floats (for JSON).

    Example:
        >>> import hics_jax
        >>> rep = constraint_report(hics_jax.load_setup("bs19-passive"),
        ...                         Limits(roll_gradient=0.5))
        >>> {k: c["satisfied"] for k, c in rep.items()}
        {'roll_gradient_deg_per_g': False, 'ride_height_front_m': True, 'ride_height_rear_m': True}
        >>> rep["roll_gradient_deg_per_g"]["limit"]
        0.5
    """
    vals = constraint_values(setup, limits)
    out = {}
    for k, v in vals.items():
        lim = _limit_of(k, limits)
        out[k] = {"value": float(v), "limit": float(lim), "satisfied": bool(float(v) <= lim)}
    return out
