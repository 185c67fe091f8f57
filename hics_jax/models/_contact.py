"""Tyre contact, travel stops and the static wheel loads: pure functions of the state.

Tyre (docs/models.md, "Tyre contact"). With ``F0_i`` the static load of wheel i at rest
(the model's coordinates are measured from that equilibrium, so the speed's downforce shows
up in ``x_i`` itself), the total tyre load is

    F_i = F0_i + k_t (y_i - x_i) + c_t (y'_i - x'_i).

A linear tyre puts ``F_i`` on the wheel, tension included; a unilateral tyre puts
``max(0, F_i)`` (exact) or ``½ (F_i + sqrt(F_i² + w²))`` (smooth, C-infinity, at most
``w/2`` above ``max(0, F_i)``, at ``F_i = 0``, and ``w² / (4 |F_i|)`` far from it). The wheel
is *lifted* while ``k_t (y_i - x_i) < -F0_i``, whichever law is used.

Both unilateral laws are passive: with the elastic potential ``V(δ) = ∫ g(F0 + k δ) dδ``
of the same law ``g``, the force minus ``g(F0 + k δ)`` has the sign of ``δ'`` because ``g``
is nondecreasing, so the tyre's damping part never gives energy back.

Stops (docs/models.md, "Travel limits"): progressive, ``rate δ² / (δ + ramp)`` for a stop
compression ``δ >= 0``, at the wheel-station deflection ``d`` (compression positive).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .._constants import GRAVITY
from .._setup import TravelStops, Tyre, Vehicle


def static_wheel_loads(vehicle: Vehicle) -> Float[Array, "4"]:
    """``F0_i``: each tyre's load at rest on a flat road, N (FL, FR, RL, RR).

    The sprung weight splits by the CG position (``m a2 / L`` on the front axle), half per
    side; each wheel adds its own unsprung weight.

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import static_wheel_loads
        >>> veh = hics_jax.load_vehicle("bs19")
        >>> f0 = static_wheel_loads(veh)
        >>> [round(float(x), 1) for x in f0], round(float(f0.sum() / 9.80665), 9)  # = total mass
        ([634.7, 634.7, 689.2, 689.2], 270.0)
    """
    v = vehicle
    front = 0.5 * v.m * v.sprung_front_share + v.m_f
    rear = 0.5 * v.m * (1.0 - v.sprung_front_share) + v.m_r
    return GRAVITY * jnp.stack([front, front, rear, rear])


def contact_force(tyre: Tyre, load: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
    """The force the tyre puts on the wheel for a total load ``load`` (its contact law), N.

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.models import contact_force
        >>> f = jnp.array([-100.0, 0.0, 100.0])
        >>> [float(x) for x in contact_force(hics_jax.Tyre(contact="linear"), f)]
        [-100.0, 0.0, 100.0]
        >>> [float(x) for x in contact_force(hics_jax.Tyre(contact="unilateral", law="exact"), f)]
        [0.0, 0.0, 100.0]
        >>> smooth = contact_force(hics_jax.Tyre(contact="unilateral", law="smooth"), f)
        >>> [round(float(x), 4) for x in smooth]  # w = 10 N: w/2 at 0, w²/(4|F|) far off
        [0.2494, 5.0, 100.2494]
    """
    f = jnp.asarray(load)
    if tyre.contact == "linear":
        return f
    if tyre.contact != "unilateral":
        raise ValueError(f"tyre contact: unknown model {tyre.contact!r}")
    if tyre.law == "exact":
        return jnp.maximum(f, 0.0)
    if tyre.law == "smooth":
        w = tyre.width.astype(f.dtype)
        return 0.5 * (f + jnp.sqrt(f * f + w * w))
    raise ValueError(f"tyre law: unknown law {tyre.law!r}")


def stop_force(
    stops: TravelStops | None, d: Float[Array, "4 ..."]
) -> Float[Array, "4 ..."]:
    """Force of the bump and droop stops at each wheel station, compression positive, N.

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.models import stop_force
        >>> stops = hics_jax.TravelStops.symmetric(gap_bump=0.02, rate_bump=1e5,
        ...                                        gap_droop=0.03, rate_droop=5e4, ramp=0.005)
        >>> d = jnp.array([0.01, 0.025, -0.04, 0.02])  # free, 5 mm on the bump stop, 10 mm droop
        >>> [round(float(x), 3) for x in stop_force(stops, d)]
        [0.0, 250.0, -333.333, 0.0]
    """
    if stops is None:
        return jnp.zeros_like(d)
    gb, kb, gd, kd = (
        x.astype(d.dtype).reshape((4,) + (1,) * (d.ndim - 1)) for x in stops.per_wheel()
    )
    ramp = stops.ramp.astype(d.dtype)
    bump = jnp.maximum(d - gb, 0.0)
    droop = jnp.maximum(-d - gd, 0.0)
    return kb * bump * bump / (bump + ramp) - kd * droop * droop / (droop + ramp)


def lifted(
    k_tyre: Float[Array, "4"],
    f0: Float[Array, "4"],
    wheel: Float[Array, "4 ..."],
    road: Float[Array, "4 ..."],
) -> Float[Array, "4 ..."]:
    """1.0 where the wheel is lifted, ``k_t (y - x) < -F0``, else 0.0 (any contact law).

    Example:
        >>> import jax.numpy as jnp
        >>> from hics_jax.models import lifted
        >>> k, f0 = jnp.full(4, 1e5), jnp.full(4, 700.0)
        >>> [float(x) for x in lifted(k, f0, jnp.array([0.0, 0.006, 0.008, -0.01]), jnp.zeros(4))]
        [0.0, 0.0, 1.0, 0.0]
    """
    shape = (4,) + (1,) * (wheel.ndim - 1)
    spring = k_tyre.reshape(shape) * (road - wheel)
    return (spring < -f0.reshape(shape)).astype(wheel.dtype)
