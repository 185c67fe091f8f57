"""The engine's fixed-step methods: diffrax solvers that know their own stability limit.

A fixed-step method whose step the engine may choose (by the step pilot, or a priori from
the setup's stability bound) is a :class:`FixedStepMethod`: a diffrax solver with a name
(the one ``SolverConfig(method=...)``, the CLI's ``--solver`` and ``Results.solver`` use)
and the point where its stability region meets the negative real axis. Any other diffrax
solver object runs at the step the user gives it.
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp


class FixedStepMethod(eqx.Module):
    """What the engine needs of a fixed-step method it chooses the step for.

    Attributes:
        name: the method's name (``"rk4"``, ``"lawson4"``, …).
        stability_limit: ``|h λ|`` where the method's stability region meets the negative
            real axis, so that the largest stable step on a setup is ``limit / ρ``; None
            where the method has no such bound (Lawson RK4 takes the stiff linear part
            exactly: its step pilot finds the step).

    Example:
        >>> from hics_jax.engine import RK4, Heun
        >>> RK4().name, RK4().stability_limit, Heun().stability_limit
        ('rk4', 2.785, 2.0)
    """

    name: eqx.AbstractClassVar[str]
    stability_limit: eqx.AbstractClassVar[float | None]


def _axpy(y, h, k):
    return jax.tree_util.tree_map(lambda a, b: a + h * b, y, k)


class RK4(diffrax.AbstractSolver, FixedStepMethod):
    """The classic fourth-order Runge–Kutta method (diffrax ships none by that name).

    Its four stages are written out rather than read from a Butcher tableau: diffrax's
    generic explicit RK loops over the stages and keeps a ``(4, *state)`` stage buffer, which
    for a state of a few kilobytes per seed costs more than the vector field itself
    (benchmarks/results/HISTORY.md). The dense output is the cubic Hermite from the first and last
    stage, as for diffrax's own RK methods, so ``SaveAt(ts=...)`` works.
    """

    name: ClassVar[str] = "rk4"
    stability_limit: ClassVar[float] = 2.785

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        return 4

    def init(self, terms, t0, t1, y0, args):
        return None

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        h = t1 - t0
        half = 0.5 * h
        k1 = terms.vf(t0, y0, args)
        k2 = terms.vf(t0 + half, _axpy(y0, half, k1), args)
        k3 = terms.vf(t0 + half, _axpy(y0, half, k2), args)
        k4 = terms.vf(t1, _axpy(y0, h, k3), args)
        y1 = jax.tree_util.tree_map(
            lambda y, a, b, c, d: y + (h / 6.0) * (a + 2.0 * (b + c) + d), y0, k1, k2, k3, k4
        )
        k = jax.tree_util.tree_map(lambda a, b: jnp.stack([h * a, h * b]), k1, k4)
        return y1, None, dict(y0=y0, y1=y1, k=k), None, diffrax.RESULTS.successful

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)


class Heun(diffrax.Heun, FixedStepMethod):
    """diffrax's Heun method, at fixed steps the engine chooses."""

    name: ClassVar[str] = "heun"
    stability_limit: ClassVar[float] = 2.0


class Midpoint(diffrax.Midpoint, FixedStepMethod):
    """diffrax's explicit midpoint method, at fixed steps the engine chooses."""

    name: ClassVar[str] = "midpoint"
    stability_limit: ClassVar[float] = 2.0


class Ralston(diffrax.Ralston, FixedStepMethod):
    """diffrax's Ralston method, at fixed steps the engine chooses."""

    name: ClassVar[str] = "ralston"
    stability_limit: ClassVar[float] = 2.0


class FixedTsit5(diffrax.Tsit5, FixedStepMethod):
    """diffrax's Tsit5 without its error control, at fixed steps the engine chooses."""

    name: ClassVar[str] = "tsit5-fixed"
    stability_limit: ClassVar[float] = 3.5
