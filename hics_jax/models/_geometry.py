"""Kinematics of the 7-DOF car: corner heights, suspension deflections and the mass matrix.

Coordinates (docs/conventions.md): ``q = [x, phi, theta, x_FL, x_FR, x_RL, x_RR]``, bounce up, roll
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

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import corner_matrix
        >>> g = corner_matrix(hics_jax.load_vehicle("bs19"))
        >>> g.shape, [float(x) for x in g[:, 0]]  # bounce lifts every corner alike
        ((4, 3), [1.0, 1.0, 1.0, 1.0])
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

    Compression is the wheel rising towards the body, so ``d_i = x_i - z_i``. (``z_i - x_i``,
    as an earlier statement had it, is extension-positive; see docs/models.md. The sign only
    matters for the damper's compression/rebound asymmetry.)

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.models import deflection_matrix
        >>> d = deflection_matrix(hics_jax.load_vehicle("bs19"))
        >>> q = jnp.zeros(7).at[3].set(0.01)  # FL wheel 10 mm up, body still
        >>> [float(x) for x in d @ q]  # compresses the FL station only
        [0.01, 0.0, 0.0, 0.0]
    """
    g = corner_matrix(vehicle)
    return jnp.concatenate([-g, jnp.eye(4, dtype=g.dtype)], axis=1)


def wheel_selector(dtype=None) -> Float[Array, "4 7"]:
    """``E`` with ``x_wheels = E q``.

    Example:
        >>> import jax.numpy as jnp
        >>> from hics_jax.models import wheel_selector
        >>> [float(x) for x in wheel_selector() @ jnp.arange(7.0)]
        [3.0, 4.0, 5.0, 6.0]
    """
    return jnp.concatenate([jnp.zeros((4, 3), dtype), jnp.eye(4, dtype=dtype)], axis=1)


def mass_diagonal(vehicle: Vehicle) -> Float[Array, "7"]:
    """Diagonal of the mass matrix: ``[m, I_r, I_p, m_f, m_f, m_r, m_r]``.

    Roll and pitch inertias are about the roll and pitch axes (Eq. 1).

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import mass_diagonal
        >>> veh = hics_jax.load_vehicle("bs19")
        >>> m = mass_diagonal(veh)
        >>> m.shape, bool(m[0] == veh.m), bool(m[3] == veh.m_f)
        ((7,), True, True)
    """
    v = vehicle
    return jnp.stack([v.m, v.I_r, v.I_p, v.m_f, v.m_f, v.m_r, v.m_r])


def corner_heights(vehicle: Vehicle, q: Float[Array, "7"]) -> Float[Array, "4"]:
    """Body corner heights ``z_i`` above each wheel.

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.models import corner_heights
        >>> z = corner_heights(hics_jax.load_vehicle("bs19"), jnp.zeros(7).at[1].set(0.01))
        >>> bool(z[0] > 0 > z[1]), bool(z[2] > 0 > z[3])  # positive roll lifts the left side
        (True, True)
    """
    return corner_matrix(vehicle) @ q[:3]
