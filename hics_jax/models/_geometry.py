"""Kinematics of the 7-DOF car: corner heights, suspension deflections and the mass matrix.

Coordinates (SPEC §3): ``q = [x, phi, theta, x_FL, x_FR, x_RL, x_RR]``, bounce up, roll
positive right side down, pitch positive nose down, wheel heights up, all from static
equilibrium. Wheel order is FL, FR, RL, RR everywhere.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._setup import Vehicle

N_DOF = 7
WHEELS = ("FL", "FR", "RL", "RR")
COORDINATES = ("bounce", "roll", "pitch", "x_FL", "x_FR", "x_RL", "x_RR")


def corner_matrix(vehicle: Vehicle) -> Float[Array, "4 3"]:
    """``G`` with ``z = G [x, phi, theta]``, the body corner heights above each wheel.

    ``z_FL = x + b1 phi - a1 theta``, ``z_FR = x - b1 phi - a1 theta``,
    ``z_RL = x + b2 phi + a2 theta``, ``z_RR = x - b2 phi + a2 theta``.
    """
    v = vehicle
    one = jnp.ones_like(v.a1)
    return jnp.stack(
        [
            jnp.stack([one, v.b1, -v.a1]),
            jnp.stack([one, -v.b1, -v.a1]),
            jnp.stack([one, v.b2, v.a2]),
            jnp.stack([one, -v.b2, v.a2]),
        ]
    )


def deflection_matrix(vehicle: Vehicle) -> Float[Array, "4 7"]:
    """``D`` with ``d = D q``: suspension deflection at each wheel station, compression positive.

    Compression is the wheel rising towards the body, so ``d_i = x_i - z_i``. (SPEC §3 writes
    ``z_i - x_i``, which is extension-positive; see docs/models.md. The sign only matters for
    the damper's compression/rebound asymmetry.)
    """
    g = corner_matrix(vehicle)
    return jnp.concatenate([-g, jnp.eye(4, dtype=g.dtype)], axis=1)


def wheel_selector(dtype=None) -> Float[Array, "4 7"]:
    """``E`` with ``x_wheels = E q``."""
    return jnp.concatenate([jnp.zeros((4, 3), dtype), jnp.eye(4, dtype=dtype)], axis=1)


def mass_diagonal(vehicle: Vehicle) -> Float[Array, "7"]:
    """Diagonal of the mass matrix: ``[m, I_r, I_p, m_f, m_f, m_r, m_r]``.

    Roll and pitch inertias are about the roll and pitch axes (Eq. 1).
    """
    v = vehicle
    return jnp.stack([v.m, v.I_r, v.I_p, v.m_f, v.m_f, v.m_r, v.m_r])


def corner_heights(vehicle: Vehicle, q: Float[Array, "7"]) -> Float[Array, "4"]:
    """Body corner heights ``z_i`` above each wheel."""
    return corner_matrix(vehicle) @ q[:3]
