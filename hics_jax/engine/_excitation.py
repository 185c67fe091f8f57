"""What drives the car at time ``t``: the road under the four wheels, its rate, and the loads."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._setup import Vehicle
from ..inputs import LapTrace, Road, RoadBatch, road_batch_eval, road_eval, trace_eval
from ..models import generalized_loads


class Drive(eqx.Module):
    """What the excitation reads of the vehicle, formed once per solve rather than per stage.

    The generalised loads are linear in ``v²``, ``a_lat`` and ``a_long`` (aero and weight
    transfer), so three columns hold them: at each stage the loads are three scaled adds, and
    a gradient in the vehicle's parameters carries cotangents for these arrays only, not for
    every term of the transfer equations at every stage.

    Attributes:
        wheelbase: front axle ahead of the rear, m.
        per_v2, per_a_lat, per_a_long: the loads on the 7 coordinates per unit ``v²``
            (m²/s²), ``a_lat`` and ``a_long`` (m/s²).

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import generalized_loads
        >>> veh = hics_jax.load_vehicle("bs19")
        >>> d = drive(veh)
        >>> q = d.per_v2 * 20.0**2 + d.per_a_lat * -9.81 + d.per_a_long * 3.0
        >>> bool(jnp.allclose(q, generalized_loads(veh, 20.0, -9.81, 3.0), rtol=1e-13))
        True
    """

    wheelbase: Float[Array, ""]
    per_v2: Float[Array, "7"]
    per_a_lat: Float[Array, "7"]
    per_a_long: Float[Array, "7"]


def drive(vehicle: Vehicle | Drive) -> Drive:
    """The :class:`Drive` of a vehicle (a :class:`Drive` is returned as it is)."""
    if isinstance(vehicle, Drive):
        return vehicle
    one = jnp.ones_like(jnp.asarray(vehicle.m))
    zero = jnp.zeros_like(one)
    return Drive(
        wheelbase=jnp.asarray(vehicle.wheelbase, one.dtype),
        per_v2=generalized_loads(vehicle, one, zero, zero),
        per_a_lat=generalized_loads(vehicle, zero, one, zero),
        per_a_long=generalized_loads(vehicle, zero, zero, one),
    )


@eqx.filter_jit  # traced once per program, however many stages read it (_simulate.py)
def excitation(vehicle: Vehicle | Drive, man: LapTrace, road: Road | RoadBatch, t):
    """Road under the four wheels, its rate, and the loads: ``(4,)`` per road, batch last.

    ``vehicle`` is the setup's :class:`~hics_jax.Vehicle` or, inside a solve, its
    :class:`Drive` (the same numbers to rounding).
    """
    vehicle = drive(vehicle)
    s, v, a_long, a_lat = trace_eval(man, t)
    at = road_batch_eval if isinstance(road, RoadBatch) else road_eval
    # Rear wheels at s, front wheels one wheelbase ahead (docs/conventions.md): the rear sees
    # the same road wheelbase/v later, and the right delay in a lap with varying v.
    hf, sf = at(road, s + vehicle.wheelbase)
    hr, sr = at(road, s)
    y = jnp.concatenate([hf, hr])
    y_rate = v * jnp.concatenate([sf, sr])
    loads = v * v * vehicle.per_v2 + a_lat * vehicle.per_a_lat + a_long * vehicle.per_a_long
    return y, y_rate, loads
