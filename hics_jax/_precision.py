"""Float64 without a side effect at import: the engine's default precision, asked for.

JAX computes in float32 unless its x64 mode is on. Importing ``hics_jax`` leaves the mode as
the user has it; :func:`enable_x64` switches it on (the ``hics`` command does so for itself),
and the engine refuses to silently run float32 where float64 is asked for.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._errors import InputError


def enable_x64() -> None:
    """Switch on JAX's float64 support for this process (the engine's default precision).

    Call it once, before building arrays; ``hics_jax`` never changes JAX's global
    configuration on import.

    Example:
        >>> import hics_jax
        >>> hics_jax.enable_x64()
        >>> import jax.numpy as jnp
        >>> jnp.zeros(1).dtype
        dtype('float64')
    """
    jax.config.update("jax_enable_x64", True)


def run_dtype(dtype=None):
    """The dtype of a run: ``dtype``, or float64 by default, refused when x64 is off.

    Example:
        >>> import jax.numpy as jnp
        >>> run_dtype(jnp.float32)
        dtype('float32')
    """
    dt = jnp.dtype(jnp.float64 if dtype is None else dtype)
    if dt == jnp.float64 and not jax.config.jax_enable_x64:
        raise InputError(
            "dtype: float64 (the engine's default) needs JAX's x64 mode; call "
            "hics_jax.enable_x64() first, or pass dtype=jnp.float32"
        )
    if dt not in (jnp.dtype(jnp.float32), jnp.dtype(jnp.float64)):
        raise InputError(f"dtype: expected float32 or float64, got {dt}")
    return dt
