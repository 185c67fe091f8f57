"""Per-step constants of the fixed-step solvers that precompute them (Lawson's propagators,
the linear car's RK4 maps): when a step may reuse them, and what it does when it may not."""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp


def same_step(h, h_ref, t1):
    """Whether a step of length ``h`` ending at ``t1`` is the step ``h_ref``.

    Whole steps differ only by the rounding of their ends: a few ulps of ``t1`` (in float32
    at t = 24 s, 1e-4 of a step), which no constant needs to be recomputed for.
    """
    eps = jnp.finfo(h.dtype).eps
    slack = jnp.maximum(1e-9 * jnp.abs(h_ref), 8 * eps * (jnp.abs(t1) + jnp.abs(h_ref)))
    return jnp.abs(h - h_ref) <= slack


def step_constants(kept, same, recompute, precomputed: bool):
    """The constants this step uses, and its result.

    ``precomputed`` (the engine's case: computed before the loop for its whole steps):
    ``kept`` as they are, and a step of another length fails the solve rather than use
    them. Otherwise (a bare solver in someone's own ``diffeqsolve``, whose last step may be
    clipped): ``kept`` for the same step, ``recompute()`` for any other.
    """
    if precomputed:
        return kept, diffrax.RESULTS.where(
            same, diffrax.RESULTS.successful, diffrax.RESULTS.internal_error)
    return jax.lax.cond(same, lambda: kept, recompute), diffrax.RESULTS.successful
