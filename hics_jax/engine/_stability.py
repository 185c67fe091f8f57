"""The stability bound of an explicit fixed-step method on a setup, and the a-priori step."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from ._solver import SolverConfig


def _steepest_slopes(model) -> Array:
    """Each element damper's largest dF/dv over its working range, over its rate ``C_D``."""
    from ..models import damper_force

    factors = []
    for d in model.dampers:
        if d.law == "linear":
            factors.append(jnp.ones((), d.rate.dtype))
            continue
        dt = d.rate.dtype
        span = jnp.maximum(4.0 * d.knee, 1.0)
        v = jnp.concatenate([
            span * jnp.linspace(-1.0, 1.0, 129, dtype=dt),
            d.smoothing * jnp.linspace(-3.0, 3.0, 25, dtype=dt),
            jnp.stack([-d.knee, d.knee]),
        ])
        slope = jax.vmap(jax.grad(lambda x, d=d: damper_force(d, x)))(v)
        factors.append(jnp.max(jnp.abs(slope)) / jnp.maximum(d.rate, 1e-30))
    return jnp.stack(factors)


def stability_bound(model, cfg: SolverConfig) -> Array:
    """The largest stable fixed step of ``cfg.method``: ``limit / ρ`` (not differentiated).

    ``ρ`` is the spectral radius of the linearised model with every damper at its steepest
    slope, and ``limit`` where the method's stability region meets the negative real axis.
    """
    from ..models import linear_matrices, state_space

    model = jax.lax.stop_gradient(model)
    if model.stops is not None:
        # a travel stop stiffens its station up to its asymptotic rate
        _, kb, _, kd = model.stops.per_wheel()
        k_stop = jnp.maximum(kb, kd).astype(model.K.dtype)
        model = eqx.tree_at(lambda m: m.K, model,
                            model.K + model.D.T @ (k_stop[:, None] * model.D))
    _, c, _ = linear_matrices(model)
    pd = model.P @ model.D
    c_steep = c + pd.T @ (((_steepest_slopes(model) - 1.0) * model.element_rates)[:, None] * pd)
    a, _, _ = state_space(model, damping=c_steep)
    rho = jnp.max(jnp.abs(jnp.linalg.eigvals(a)))
    return (cfg.stability_limit / rho).astype(a.dtype)


def stable_step(model, cfg: SolverConfig) -> Array:
    """The automatic fixed step: ``min(dt_max, safety * limit / ρ)``."""
    bound = stability_bound(model, cfg)
    return jnp.minimum(jnp.asarray(cfg.dt_max, bound.dtype), cfg.safety * bound)
