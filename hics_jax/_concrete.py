"""Concrete values of leaves that may be traced: what sizes arrays and builds lap traces.

Some inputs must be known in Python before anything is compiled (the length of a road, the
speed profile of a lap). Under ``jax.grad`` the setup's leaves are tracers that still carry
their values; under ``jax.jit`` they carry none, and asking for one is an error that names
what needed it.
"""

from __future__ import annotations

import jax
import numpy as np

from ._errors import InputError

try:  # jax >= 0.10 exports it here
    from jax.extend.core import concrete_or_error
except ImportError:  # older jax (the supported 0.6.1 on): the same function in jax.core
    from jax.core import concrete_or_error


def concrete_float(x, what: str) -> float:
    """The value of a scalar leaf as a float, held fixed under differentiation.

    Args:
        x: a number, an array, or a tracer of ``jax.grad`` (whose value is known).
        what: what needs the value, for the message.

    Raises:
        InputError: ``x`` is traced by ``jax.jit`` (or ``vmap``), so it has no value.

    Example:
        >>> import jax
        >>> concrete_float(2.5, "mass")
        2.5
        >>> float(jax.grad(lambda m: m * concrete_float(m, "mass"))(3.0))  # the value: held fixed
        3.0
    """
    try:
        value = concrete_or_error(None, jax.lax.stop_gradient(x), what)
    except jax.errors.ConcretizationTypeError:
        raise InputError(
            f"{what}: needs a concrete value, but it is traced by jax.jit or jax.vmap; "
            "keep it outside the jitted function (jax.grad alone is fine)"
        ) from None
    return float(np.asarray(value))
