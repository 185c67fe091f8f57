"""Free parameters by name: read them from a Setup, write them back, in log space.

The optimiser works on ``θ = log(p / p0)``, one entry per free parameter, where ``p0`` is
the baseline value. ``θ = 0`` is the baseline, every ``p = p0 exp(θ)`` is positive, and one
unit of ``θ`` means the same relative change for a spring of 7 kN/m and a damper of 460 kN s/m,
so one learning rate fits all.

The names are those of the parameter registry (``hics_jax._registry``), wheel- or
unit-level and SI:

- HIS: ``k_b k_p k_r k_w`` (unit stiffnesses), ``c_b c_p c_r c_w`` (unit dampers' rates
  ``C_D``), ``mr_f mr_r`` (motion ratios) and ``area_ratios`` (the 4×4 ``|T|``).
- passive: ``k_f k_r`` (wheel rates), ``c_f c_r`` (wheel damping; the piston rate is
  ``c MR²``), ``arb_f arb_r`` (roll stiffness at the wheels, N m/rad), ``mr_f mr_r``.

Damping is held at the wheel: freeing ``mr_f`` of a passive car with ``c_f`` fixed keeps the
wheel rate ``c_f`` and rescales the piston rate to ``c_f mr_f²``.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from .. import _registry as registry
from .._errors import InputError
from .._setup import Setup

Params = dict[str, Float[ArrayLike, "..."]]  # NumPy leaves as loaded, JAX arrays in a solve

HIS_PARAMS: tuple[str, ...] = registry.names("his")
PASSIVE_PARAMS: tuple[str, ...] = registry.names("passive")
# The default free set: the model's stiffnesses and dampings. HIS k_w is left out because
# the paper's warp unit has k_w = 0 (warp is free), which no log parameterisation can start.
DEFAULT_FREE: dict[str, tuple[str, ...]] = {
    "his": ("k_b", "k_p", "k_r", "c_b", "c_p", "c_r", "c_w"),
    "passive": ("k_f", "k_r", "c_f", "c_r", "arb_f", "arb_r"),
}


def allowed_params(model: str) -> tuple[str, ...]:
    """The free-parameter names of a model (``"his"`` or ``"passive"``)."""
    return HIS_PARAMS if model == "his" else PASSIVE_PARAMS


def parse_free(text: str | Sequence[str] | None, model: str) -> tuple[str, ...]:
    """Validate a comma-separated (or listed) set of free-parameter names.

    Args:
        text: ``"k_b,c_b"``, ``["k_b", "c_b"]`` or None for the model's default set.
        model: ``"his"`` or ``"passive"``.

    Raises:
        InputError: an unknown or repeated name (one line, naming it).

    Example:
        >>> parse_free("k_b, c_b", "his")
        ('k_b', 'c_b')
    """
    if text is None:
        return DEFAULT_FREE[model]
    names = [n.strip() for n in text.split(",")] if isinstance(text, str) else list(text)
    names = [n for n in names if n]
    if not names:
        raise InputError("free parameters: give at least one parameter name")
    for n in names:
        if not isinstance(n, str):
            raise InputError(f"free parameters: expected names, got {n!r}")
    short = [registry.lookup(n, model)[model].name for n in names]
    dup = sorted({n for n in short if short.count(n) > 1})
    if dup:
        raise InputError(f"free parameters: parameter {dup[0]!r} given twice")
    return tuple(short)


def get_values(setup: Setup, names: Sequence[str]) -> Params:
    """The physical values of the named parameters (wheel/unit level, SI).

    Example:
        >>> import hics_jax
        >>> v = get_values(hics_jax.load_setup("bs19-passive"), ["c_f", "arb_f"])
        >>> round(float(v["c_f"]), 6)
        794.0
    """
    return {n: registry.get_value(setup, n) for n in names}


def set_values(setup: Setup, values: Params) -> Setup:
    """The setup with the named parameters replaced (differentiable in ``values``).

    Example:
        >>> import hics_jax, jax.numpy as jnp
        >>> s = set_values(hics_jax.load_setup("bs19-passive"), {"c_f": jnp.asarray(1000.0)})
        >>> round(float(s.suspension.damper_f.rate), 6)  # C_D = c MR², MR = 2
        4000.0
    """
    for n, v in values.items():
        setup = registry.set_value(setup, n, v)
    return setup


def check_startable(values: Params) -> None:
    """Refuse a free parameter whose baseline is not > 0 (log space cannot start there)."""
    for n, v in values.items():
        a = np.asarray(v)
        if not np.all(np.isfinite(a) & (a > 0)):
            raise InputError(
                f"free parameter {n}: baseline value {float(a.min()):g}, which log "
                "parameterisation cannot start from; set a positive value in the setup"
            )


def to_physical(theta: Params, base: Params) -> Params:
    """``p = p0 exp(θ)`` for every free parameter."""
    return {n: base[n] * jnp.exp(theta[n]) for n in theta}


def zero_params(base: Params) -> Params:
    """``θ = 0``: the baseline."""
    return {n: jnp.zeros_like(v) for n, v in base.items()}


def apply_params(setup: Setup, theta: Params, base: Params) -> Setup:
    """The setup at log-ratios ``θ`` from the baseline values ``base``.

    Example:
        >>> import hics_jax, jax.numpy as jnp
        >>> s = hics_jax.load_setup("bs19-passive")
        >>> base = get_values(s, ["k_f", "arb_r"])
        >>> s2 = apply_params(s, {"k_f": jnp.log(2.0), "arb_r": jnp.asarray(0.0)}, base)
        >>> round(float(s2.suspension.k_f / s.suspension.k_f), 12)  # θ = log 2: twice as stiff
        2.0
        >>> bool(s2.suspension.arb_r == s.suspension.arb_r)  # θ = 0: the baseline value
        True
    """
    return set_values(setup, to_physical(theta, base))


def log_bounds(
    base: Params, bounds: dict[str, tuple[float, float]], factor: float | None
) -> tuple[Params, Params]:
    """Lower and upper limits of ``θ`` from physical bounds and a default ±factor.

    A parameter without explicit bounds stays within ``[p0 / factor, p0 factor]`` (no limit
    if ``factor`` is None). Explicit bounds must bracket the baseline.

    Example:
        >>> import hics_jax, jax.numpy as jnp
        >>> base = get_values(hics_jax.load_setup("bs19-his"), ["k_b", "c_b"])  # 324 kN/m, ...
        >>> lo, hi = log_bounds(base, {"k_b": (1e5, 1e6)}, factor=4.0)
        >>> round(float(base["k_b"] * jnp.exp(lo["k_b"])), 6)  # the explicit lower bound
        100000.0
        >>> round(float(jnp.exp(hi["c_b"])), 12)  # no explicit bound: at most 4 × baseline
        4.0
    """
    lo, hi = {}, {}
    for n, v in base.items():
        p0 = np.asarray(v, float)
        if n in bounds:
            b_lo, b_hi = bounds[n]
            if not (0 < b_lo < b_hi):
                raise InputError(f"[optimize.bounds] {n}: need 0 < lower < upper")
            if np.any(p0 < b_lo * (1 - 1e-12)) or np.any(p0 > b_hi * (1 + 1e-12)):
                raise InputError(
                    f"[optimize.bounds] {n}: [{b_lo:g}, {b_hi:g}] does not contain the "
                    f"baseline value {float(p0.mean()):g}"
                )
            lo[n] = jnp.asarray(np.log(b_lo / p0))
            hi[n] = jnp.asarray(np.log(b_hi / p0))
        elif factor is not None:
            lo[n] = jnp.full(p0.shape, -np.log(factor))
            hi[n] = jnp.full(p0.shape, np.log(factor))
        else:
            lo[n] = jnp.full(p0.shape, -np.inf)
            hi[n] = jnp.full(p0.shape, np.inf)
    return lo, hi
