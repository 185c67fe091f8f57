"""Aerodynamic and weight-transfer loads from ``v(t)``, ``a_lat(t)``, ``a_long(t)`` (Eqs. 2–10).

Signs (derived in docs/models.md): ``a_lat`` is positive towards the left, ``a_long`` positive
when accelerating. The result is the vector of generalised forces ``Q`` on
``q = [x, phi, theta, x_FL, x_FR, x_RL, x_RR]``, with gravity balanced out.

- Aero (Eq. 10): ``F = ½ ρ A_f C_L v²`` down, split ``front_share`` to the front axle line
  (``x - a1 θ``) and the rest to the rear (``x + a2 θ``).
- Elastic transfer (Eqs. 2–3): the inertial force of the sprung mass acting ``dz_roll`` above
  the roll axis and ``dz_pitch`` above the pitch axis: ``Q_phi = m a_lat dz_roll`` and
  ``Q_theta = -m a_long dz_pitch`` (nose down under braking).
- Geometric (Eqs. 4–6) and unsprung (Eqs. 7–9) transfer go straight into the wheels as
  vertical force pairs that sum to zero: they load the outside and the front tyres without
  working through the springs.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .._setup import Vehicle


def aero_downforce(vehicle: Vehicle, v: Float[ArrayLike, ""]) -> Float[Array, ""]:
    """Total downforce ``½ ρ A_f C_L v²`` (Eq. 10), N.

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import aero_downforce
        >>> veh = hics_jax.load_vehicle("bs19")
        >>> f10, f20 = aero_downforce(veh, 10.0), aero_downforce(veh, 20.0)
        >>> bool(f10 > 0), round(float(f20 / f10), 12)  # grows with v²
        (True, 4.0)
    """
    return 0.5 * vehicle.rho * vehicle.A_f * vehicle.C_L * jnp.asarray(v) ** 2


def weight_transfer_terms(
    vehicle: Vehicle, a_lat: Float[ArrayLike, ""], a_long: Float[ArrayLike, ""]
) -> dict[str, ArrayLike]:  # NumPy where the leaves are
    """The individual transfer terms of Eqs. (2)–(9), with the signs of docs/conventions.md.

    Returns a dict with ``R_lat`` and ``P_long`` (moments, N m) and ``WT_geo_f``,
    ``WT_geo_r``, ``WT_nsm_f``, ``WT_nsm_r``, ``WT_geo_long``, ``WT_nsm_long`` (forces, N).

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import weight_transfer_terms
        >>> veh = hics_jax.load_vehicle("bs19")
        >>> t = weight_transfer_terms(veh, a_lat=9.81, a_long=0.0)  # left-hand turn, 1 g
        >>> sorted(t)
        ['P_long', 'R_lat', 'WT_geo_f', 'WT_geo_long', 'WT_geo_r', 'WT_nsm_f', 'WT_nsm_long',
         'WT_nsm_r']
        >>> float(t["P_long"]), bool(t["R_lat"] > 0), bool(t["WT_geo_f"] > 0)
        (0.0, True, True)
    """
    v = vehicle
    wd = v.sprung_front_share
    return {
        "R_lat": v.m * a_lat * v.dz_roll,  # Eq. (2)
        "P_long": v.m * a_long * v.dz_pitch,  # Eq. (3)
        "WT_geo_f": v.m * wd * a_lat * v.h_rc_f / (2 * v.b1),  # Eq. (4)
        "WT_geo_r": v.m * (1 - wd) * a_lat * v.h_rc_r / (2 * v.b2),  # Eq. (5)
        "WT_geo_long": v.m * a_long * v.h_pc / v.wheelbase,  # Eq. (6)
        "WT_nsm_f": 2 * v.m_f * a_lat * v.h_nsm_f / (2 * v.b1),  # Eq. (7)
        "WT_nsm_r": 2 * v.m_r * a_lat * v.h_nsm_r / (2 * v.b2),  # Eq. (8)
        "WT_nsm_long": v.unsprung_mass * a_long * v.h_nsm_t / v.wheelbase,  # Eq. (9)
    }


def generalized_loads(
    vehicle: Vehicle,
    v: Float[ArrayLike, ""],
    a_lat: Float[ArrayLike, ""],
    a_long: Float[ArrayLike, ""],
) -> Float[Array, "7"]:
    """Generalised forces of aero and weight transfer on the 7 coordinates.

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import generalized_loads
        >>> veh = hics_jax.load_vehicle("bs19")
        >>> q = generalized_loads(veh, 0.0, -9.81, 0.0)   # right-hand turn, 1 g
        >>> bool(q[1] < 0), bool(q[3] < 0), bool(q[4] > 0)  # rolls left; FL pushed down
        (True, True, True)
    """
    veh = vehicle
    fz = aero_downforce(veh, v)
    f_front = veh.aero_front_share * fz
    f_rear = fz - f_front
    t = weight_transfer_terms(veh, a_lat, a_long)
    lat_f = t["WT_geo_f"] + t["WT_nsm_f"]
    lat_r = t["WT_geo_r"] + t["WT_nsm_r"]
    lon = 0.5 * (t["WT_geo_long"] + t["WT_nsm_long"])
    # A positive wheel force lifts the wheel (unloads its tyre). Left wheels get +lat: in a
    # right turn (a_lat < 0) that pushes them down, loading the outside tyres.
    return jnp.stack(
        [
            -fz,
            t["R_lat"],
            veh.a1 * f_front - veh.a2 * f_rear - t["P_long"],
            lat_f + lon,
            -lat_f + lon,
            lat_r - lon,
            -lat_r - lon,
        ]
    )
