"""The stability bound of an explicit fixed-step method on a setup, and the a-priori step."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from .._xla import filter_jit
from ._solver import SolverConfig


def _steepest_slopes(model) -> Array:
    """Each element damper's largest dF/dv over its working range, over its rate ``C_D``."""
    from ..models import element_forces

    dampers = model.dampers
    if all(d.law == "linear" for d in dampers):
        return jnp.ones(4, dampers[0].rate.dtype)
    dt = dampers[0].rate.dtype
    # 129 points over ±max(4 l, 1) m/s, 25 over ±3 ε about zero, and both knees, per damper
    span = jnp.stack([jnp.maximum(4.0 * d.knee, 1.0) for d in dampers])[:, None]
    eps = jnp.stack([d.smoothing for d in dampers])[:, None]
    knee = jnp.stack([d.knee for d in dampers])[:, None]
    v = jnp.concatenate([
        span * jnp.linspace(-1.0, 1.0, 129, dtype=dt)[None, :],
        eps * jnp.linspace(-3.0, 3.0, 25, dtype=dt)[None, :],
        jnp.concatenate([-knee, knee], axis=1),
    ], axis=1)  # (4, 156)
    # Each law is elementwise in v, so a JVP along ones is the slope at every point; row i
    # runs through damper i (one stacked evaluation when the four share a law).
    slopes = jax.jvp(lambda x: element_forces(model, x), (v,), (jnp.ones_like(v),))[1]
    rates = jnp.stack([jnp.maximum(d.rate, 1e-30) for d in dampers])
    factors = jnp.max(jnp.abs(slopes), axis=1) / rates
    linear = jnp.asarray([d.law == "linear" for d in dampers])
    return jnp.where(linear, 1.0, factors)


def stability_bound(model, cfg: SolverConfig) -> Array:
    """The largest stable fixed step of ``cfg.solver``: ``limit / ρ`` (not differentiated).

    ``ρ`` is :func:`spectral_radius`, and ``limit`` where the method's stability region
    meets the negative real axis (its ``stability_limit``).
    """
    rho = spectral_radius(model)
    return (cfg.stability_limit / rho).astype(rho.dtype)


def spectral_radius(model) -> Array:
    """``ρ``: the spectral radius of the linearised model with every damper at its steepest
    slope (and every travel stop at its asymptotic rate), 1/s; not differentiated."""
    from ..models import linear_matrices, state_space

    model = jax.lax.stop_gradient(model)
    if model.stops is not None:
        # a travel stop stiffens its station up to its asymptotic rate
        _, kb, _, kd = model.stops.per_wheel()
        k_stop = jnp.maximum(kb, kd).astype(model.K.dtype)
        model = eqx.tree_at(lambda m: m.K, model,
                            model.K + model.D.T @ (k_stop[:, None] * model.D))
    _, c, _ = linear_matrices(model)
    pd = model.PD
    c_steep = c + pd.T @ (((_steepest_slopes(model) - 1.0) * model.element_rates)[:, None] * pd)
    a, _, _ = state_space(model, damping=c_steep)
    return jnp.max(jnp.abs(jnp.linalg.eigvals(a))).astype(a.dtype)


def stable_step(model, cfg: SolverConfig) -> Array:
    """The automatic fixed step: ``min(dt_max, safety * limit / ρ)``."""
    bound = stability_bound(model, cfg)
    return jnp.minimum(jnp.asarray(cfg.dt_max, bound.dtype), cfg.safety * bound)


@filter_jit
def _setup_spectral_radius(setup) -> Array:
    from ..models import build_model

    return spectral_radius(build_model(setup))


def setup_stability_bound(setup, cfg: SolverConfig) -> float:
    """:func:`stability_bound` of ``cfg``'s method for a concrete setup, for the driver.

    The model and its linearisation are one compiled program per model structure, shared by
    every method and setup name: built op by op, they would be about a hundred one-op
    programs, seconds of compiling in a fresh process before its first solve.

    Example:
        >>> import hics_jax
        >>> b = setup_stability_bound(hics_jax.load_setup("bs19-his"), hics_jax.SolverConfig())
        >>> round(b * 1e3, 3)  # ms: RK4 on the HIS is stable below 0.8 ms
        0.797
    """
    return cfg.stability_limit / float(_setup_spectral_radius(setup.nameless()))
