"""The damper law of Eq. (29): exact piecewise form, smooth C-infinity form, and linear.

Force is positive in compression, as the piston velocity ``v``. With the asymmetry factor
``A(v) = 1 - e_D`` in compression and ``1 / (1 - e_D)`` in rebound, Eq. (29) reads

    F(v) = C_D A(v) sign(v) [ |v|^λ / r + (1 - 1/r) min(|v|, l)^λ ]

which is ``C_D A |v|^λ`` below the knee ``l`` and ``C_D A [l^λ (1 - 1/r) + |v|^λ / r]`` above
it. The smooth form replaces each kink by a C-infinity blend of width ``ε``, built from
square roots only (they are several times cheaper than exp/log in the hot loop):

- ``|x| → sqrt(x² + ε²)``, hence ``clip(v, -l, l) = (|v + l| - |v - l|)/2`` is smoothed;
- ``sign(v)|v|^λ → v (v² + ε²)^((λ-1)/2)``: exactly ``v`` for λ = 1, smooth Coulomb
  ``v / sqrt(v² + ε²)`` for λ = 0, ``v sqrt(v² + ε²)`` for λ = 2;
- the compression/rebound switch ``→ ½ (1 + v / sqrt(v² + ε²))``.

Every piece tends to the exact one as ``ε → 0``. ``λ`` is a static choice of law shape
(Coulomb, viscous, quadratic …), not a tuned parameter, so each λ compiles to its own
cheapest form; the other five parameters are differentiable leaves.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .._setup import Damper


def _asym(d: Damper, compression: Array) -> Array:
    """Blend of the compression factor ``1 - e`` and the rebound factor ``1/(1 - e)``."""
    g = 1.0 - d.asymmetry
    return g * compression + (1.0 - compression) / g


def damper_force_exact(d: Damper, v: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
    """Eq. (29) exactly: piecewise, with kinks at ``v = 0`` and ``|v| = l``.

    Example:
        >>> import jax.numpy as jnp
        >>> from hics_jax import Damper
        >>> d = Damper(rate=1000.0, asymmetry=0.0, knee=0.2, progressivity=1.0,
        ...            high_speed_ratio=2.0, smoothing=1e-3, law="exact")
        >>> round(float(damper_force_exact(d, 0.1)), 9), round(float(damper_force_exact(d, 0.4)), 9)
        (100.0, 300.0)
    """
    v = jnp.asarray(v)
    w = jnp.abs(v)
    lam, r = d.progressivity, d.high_speed_ratio
    mag = w**lam / r + (1.0 - 1.0 / r) * jnp.minimum(w, d.knee) ** lam
    a = _asym(d, (v > 0).astype(v.dtype))
    return d.rate * a * jnp.sign(v) * mag


def _spow(v: Array, lam: float, eps: ArrayLike) -> Array:
    """sign(v)|v|^λ, smoothed, in its cheapest form for the common λ."""
    if lam == 1.0:
        return v
    r = jnp.sqrt(v * v + eps * eps)
    if lam == 0.0:
        return v / r
    if lam == 2.0:
        return v * r
    return v * r ** (lam - 1.0)


def _sclip(v: Array, knee: ArrayLike, eps: ArrayLike) -> Array:
    """clip(v, -l, l) = (|v + l| - |v - l|) / 2 with smooth absolute values."""
    e2 = eps * eps
    return 0.5 * (jnp.sqrt((v + knee) ** 2 + e2) - jnp.sqrt((v - knee) ** 2 + e2))


def damper_force_smooth(d: Damper, v: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
    """The C-infinity form of Eq. (29) with width ``d.smoothing`` (m/s).

    Finite, continuous derivatives everywhere (with respect to ``v`` and to every parameter),
    including ``v = 0``, the knees, and λ = 0.

    Example:
        >>> from hics_jax import Damper
        >>> d = Damper(rate=1000.0, asymmetry=0.0, knee=0.2, progressivity=1.0,
        ...            high_speed_ratio=2.0, smoothing=1e-4, law="smooth")
        >>> round(float(damper_force_smooth(d, 0.4)), 3)
        300.0
    """
    v = jnp.asarray(v)
    eps = d.smoothing
    r = d.high_speed_ratio
    psi = _spow(v, d.progressivity, eps) / r + (1.0 - 1.0 / r) * _spow(
        _sclip(v, d.knee, eps), d.progressivity, eps
    )
    compression = 0.5 + 0.5 * v / jnp.sqrt(v * v + eps * eps)
    return d.rate * _asym(d, compression) * psi


def damper_force(d: Damper, v: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
    """Damper force at piston velocity ``v`` (compression positive), by ``d.law``.

    ``"linear"`` gives ``C_D v`` exactly, whatever the other parameters.

    Example:
        >>> from hics_jax import Damper
        >>> d = Damper(rate=500.0, asymmetry=0.4, knee=0.2, progressivity=1.0,
        ...            high_speed_ratio=2.0, smoothing=1e-3, law="linear")
        >>> float(damper_force(d, -0.1))
        -50.0
    """
    if d.law == "linear":
        return d.rate * jnp.asarray(v)
    if d.law == "exact":
        return damper_force_exact(d, v)
    if d.law == "smooth":
        return damper_force_smooth(d, v)
    raise ValueError(f"unknown damper law {d.law!r}")


def low_speed_rate(d: Damper) -> Float[ArrayLike, ""]:
    """The rate used when the model is linearised: ``C_D``.

    ``C_D`` is the geometric mean of the compression rate ``C_D (1-e)`` and the rebound rate
    ``C_D / (1-e)``, and it is exactly the rate of the ``linear`` law, so a setup and its
    ``-linear`` variant have the same modes.

    Example:
        >>> from hics_jax import Damper
        >>> d = Damper(rate=800.0, asymmetry=0.3, knee=0.1, progressivity=0.8,
        ...            high_speed_ratio=2.0, smoothing=5e-3, law="smooth")
        >>> float(low_speed_rate(d))
        800.0
    """
    return d.rate
