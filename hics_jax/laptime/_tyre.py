"""The load-sensitive tyre: Pacejka's pDy2 friction coefficient and what load variation costs.

``μ(Fz) = μ0 (1 + pdy2 (Fz - Fz0) / Fz0)`` with ``Fz0 = m g / 4``, the car's mean static wheel
load (Pacejka, *Tire and Vehicle Dynamics*, 3rd ed., Eq. 4.E14, the peak-friction factor
``(pDy1 + pDy2 dfz)``, relative to ``pDy1``). Because ``μ(Fz) Fz`` is quadratic in ``Fz``,
the grip of four tyres is

    Σ μ(F_j) F_j = μ0 (1 - pdy2) Σ F_j + μ0 pdy2 / Fz0 Σ F_j²
                 = μ(N/4) N + μ0 pdy2 / Fz0 Σ (F_j - N/4)²          with Σ F_j = N,

the point mass's grip at the total load ``N`` plus a term in the *spread* of the four loads
about their mean. Its expectation needs only the loads' first two moments; with
``pdy2 < 0`` any spread (load transfer, road-induced variation, a lifted wheel at
``F_j = 0``) costs grip, and with ``pdy2 = 0`` it costs exactly nothing.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._errors import InputError


def friction(mu0: ArrayLike, pdy2, fz0: ArrayLike, fz):
    """``μ(Fz)``, Pacejka's linear load sensitivity.

    Example:
        >>> round(float(friction(1.2, -0.2, 660.0, 2 * 660.0)), 3)  # twice the load: 20% less
        0.96
    """
    return mu0 * (1.0 + pdy2 * (jnp.asarray(fz) - fz0) / fz0)


def grip_change(
    mu0: ArrayLike, pdy2, fz0: ArrayLike, spread2: Float[ArrayLike, "..."]
) -> ArrayLike:
    """The grip the loads' spread costs, ``μ0 pdy2 / Fz0 Σ (F_j - N/4)²``, N.

    Example:
        >>> round(float(grip_change(1.2, -0.2, 660.0, 4 * 100.0**2)), 3)  # ±100 N on each tyre
        -14.545
    """
    return mu0 * pdy2 / fz0 * spread2


def load_spread(loads: Float[Array, "4 ..."]) -> Array:
    """``Σ_j (F_j - N/4)²`` with ``N = Σ_j F_j``: the spread of the four loads, N²."""
    mean = jnp.mean(loads, axis=0)
    return jnp.sum((loads - mean) ** 2, axis=0)


def check_friction(pdy2: ArrayLike, fz0: ArrayLike, fz_max: ArrayLike) -> None:
    """Refuse a ``pdy2`` that makes ``μ`` zero or negative for a load in ``[0, fz_max]``.

    Example:
        >>> check_friction(-0.2, 660.0, 3000.0)
        >>> try:
        ...     check_friction(-0.5, 660.0, 3000.0)
        ... except InputError as err:
        ...     print(str(err)[:60])
        vehicle [laptime] pdy2: -0.5 makes the friction coefficient
    """
    for load in (0.0, float(fz_max)):
        if not 1.0 + pdy2 * (load - fz0) / fz0 > 0:
            zero = fz0 * (1.0 - 1.0 / pdy2)
            raise InputError(
                f"vehicle [laptime] pdy2: {pdy2:g} makes the friction coefficient negative at "
                f"a tyre load of {zero:.0f} N (this lap reaches {float(np.round(fz_max)):.0f} N)"
            )
