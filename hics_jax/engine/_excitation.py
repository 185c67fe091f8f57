"""What drives the car at time ``t``: the road under the four wheels, its rate, and the loads."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from ..inputs import LapTrace, Road, RoadBatch, road_batch_eval, road_eval, trace_eval
from ..models import generalized_loads


@eqx.filter_jit  # traced once per program, however many stages read it (_simulate.py)
def excitation(vehicle, man: LapTrace, road: Road | RoadBatch, t):
    """Road under the four wheels, its rate, and the loads: ``(4,)`` per road, batch last."""
    s, v, a_long, a_lat = trace_eval(man, t)
    at = road_batch_eval if isinstance(road, RoadBatch) else road_eval
    # Rear wheels at s, front wheels one wheelbase ahead (docs/conventions.md): the rear sees
    # the same road wheelbase/v later, and the right delay in a lap with varying v.
    hf, sf = at(road, s + vehicle.wheelbase)
    hr, sr = at(road, s)
    y = jnp.concatenate([hf, hr])
    y_rate = v * jnp.concatenate([sf, sr])
    return y, y_rate, generalized_loads(vehicle, v, a_lat, a_long)
