"""Solver choices for the engine, by name (measured in docs/solver.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import diffrax
import jax
import jax.numpy as jnp

from .._errors import InputError

ADAPTIVE = {
    "tsit5": diffrax.Tsit5,
    "dopri5": diffrax.Dopri5,
    "dopri8": diffrax.Dopri8,
    "bosh3": diffrax.Bosh3,
    "kvaerno5": diffrax.Kvaerno5,
    "kvaerno3": diffrax.Kvaerno3,
}
FIXED = {
    "rk4": None,  # classic RK4, _RK4 below
    "lawson4": None,  # Lawson RK4 on the setup's linearisation, engine/_lawson.py
    "linear-rk4": None,  # RK4 as one product a step, exactly linear setups: _linear_rk4.py
    "heun": diffrax.Heun,
    "midpoint": diffrax.Midpoint,
    "ralston": diffrax.Ralston,
    "tsit5-fixed": diffrax.Tsit5,
}
# An RK4 step held by stability below this (the step at which accuracy binds on the paper's
# passive cars is 3-6 ms): the setup is stiff, and Lawson RK4 takes over under "auto".
STIFF_STEP = 2e-3
# Where each fixed-step method's stability region meets the negative real axis (|h λ|).
STABILITY_LIMIT = {"rk4": 2.785, "linear-rk4": 2.785, "heun": 2.0, "midpoint": 2.0,
                   "ralston": 2.0, "tsit5-fixed": 3.5}


def _axpy(y, h, k):
    return jax.tree_util.tree_map(lambda a, b: a + h * b, y, k)


class _RK4(diffrax.AbstractSolver):
    """The classic fourth-order Runge–Kutta method (diffrax ships none by that name).

    Its four stages are written out rather than read from a Butcher tableau: diffrax's
    generic explicit RK loops over the stages and keeps a ``(4, *state)`` stage buffer, which
    for a state of a few kilobytes per seed costs more than the vector field itself
    (benchmarks/results/HISTORY.md). The dense output is the cubic Hermite from the first and last
    stage, as for diffrax's own RK methods, so ``SaveAt(ts=...)`` works.
    """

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


@dataclass(frozen=True)
class SolverConfig:
    """How each seed is integrated: a method by name, or diffrax objects.

    Attributes:
        method: ``"auto"`` (default: ``"rk4"``; ``"lawson4"`` for a setup whose RK4 step
            would be held by stability below :data:`STIFF_STEP`, like the HIS; and
            ``"linear-rk4"`` for an exactly linear one, like ``bs19-passive-linear``), a
            name — ``"tsit5"``, ``"dopri5"``, ``"dopri8"``, ``"bosh3"``, ``"kvaerno5"``,
            ``"kvaerno3"`` (adaptive, PID step control) or ``"rk4"``, ``"heun"``,
            ``"midpoint"``, ``"ralston"``, ``"tsit5-fixed"``, ``"lawson4"``,
            ``"linear-rk4"`` (fixed step ``dt``; the last for exactly linear setups only)
            — or any ``diffrax.AbstractSolver`` instance.
        controller: a ``diffrax.AbstractStepSizeController`` to use instead of the method's
            default (PID for the adaptive names, constant steps otherwise). A solver object
            without a controller, or with ``diffrax.ConstantStepSize()``, takes fixed steps
            and then needs ``dt``.
        adjoint: a ``diffrax.AbstractAdjoint`` for reverse-mode gradients (default diffrax's
            ``RecursiveCheckpointAdjoint``).
        metric_tol: the relative accuracy asked of every RMS/std metric (default 1e-3, i.e.
            0.1%). With ``dt=None`` a fixed-step named method then takes the largest step a
            pilot batch shows to hold it (engine/_accuracy.py, docs/solver.md), never beyond
            ``safety`` times the stability bound. ``None``: the a-priori rule below.
        rtol, atol: tolerances of the adaptive named methods, on the 14 physical states only.
        dt: the fixed step, or the first step of an adaptive method, s. ``None`` (default)
            lets a fixed-step named method choose its step per setup: from ``metric_tol`` by
            a pilot, or (``metric_tol=None``, or a setup being differentiated, whose values
            are not at hand) ``min(dt_max, safety * limit / ρ)``, with ``ρ`` the spectral
            radius of the linearised model at the dampers' steepest slopes and ``limit`` the
            method's real-axis stability bound. A ``dt`` beyond the bound is refused.
        dt_max: the cap of the a-priori step, s.
        safety: fraction of the stability bound used by the automatic step.
        dt_min: below this automatic step a setup counts as diverging and is flagged.
        max_steps_per_second: step budget per simulated second of an adaptive method; a
            seed that needs more is flagged as failed.

    Example:
        >>> import diffrax, hics_jax
        >>> cfg = hics_jax.SolverConfig()  # fixed steps, method and step chosen per setup
        >>> cfg.method, cfg.adaptive, hics_jax.SolverConfig(method="tsit5", rtol=1e-8).adaptive
        ('auto', False, True)
        >>> own = hics_jax.SolverConfig(method=diffrax.Tsit5(),
        ...                             controller=diffrax.PIDController(rtol=1e-7, atol=1e-9))
        >>> own.adaptive, own.name
        (True, 'Tsit5')
        >>> hics_jax.SolverConfig(method="euler")
        Traceback (most recent call last):
        ...
        hics_jax._errors.InputError: solver: unknown method 'euler' (choose from auto, tsit5, ...)
    """

    method: str | diffrax.AbstractSolver = "auto"
    metric_tol: float | None = 1e-3
    rtol: float = 1e-6
    atol: float = 1e-8
    dt: float | None = None
    dt_max: float = 2e-3
    safety: float = 0.85
    dt_min: float = 2e-5
    max_steps_per_second: int = 10_000
    # Annotated loosely: a wrong object gets the one-line message below, naming the key.
    controller: diffrax.AbstractStepSizeController | Any = None
    adjoint: diffrax.AbstractAdjoint | None = None

    def __post_init__(self):
        if isinstance(self.method, diffrax.AbstractSolver):
            if not self.adaptive and self.dt is None:
                raise InputError(
                    "solver dt: a fixed-step diffrax solver object needs an explicit step dt"
                )
        elif self.method not in ADAPTIVE and self.method not in FIXED and self.method != "auto":
            names = ", ".join(["auto", *ADAPTIVE, *FIXED])
            raise InputError(f"solver: unknown method {self.method!r} (choose from {names})")
        if self.controller is not None and not isinstance(
            self.controller, diffrax.AbstractStepSizeController
        ):
            raise InputError("solver controller: expected a diffrax step-size controller")
        if self.adjoint is not None and not isinstance(self.adjoint, diffrax.AbstractAdjoint):
            raise InputError("solver adjoint: expected a diffrax adjoint")
        tol = self.metric_tol
        if tol is not None and not (
            isinstance(tol, int | float) and not isinstance(tol, bool) and 0 < tol < 1
        ):
            raise InputError(f"solver metric_tol: must lie in (0, 1), got {tol!r}")
        for key in ("rtol", "atol", "dt", "dt_max", "safety", "dt_min"):
            v = getattr(self, key)
            if v is None and key == "dt":
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"solver {key}: must be > 0, got {v!r}")

    @property
    def name(self) -> str:
        """The method's name (a diffrax object's class name)."""
        return self.method if isinstance(self.method, str) else type(self.method).__name__

    @property
    def adaptive(self) -> bool:
        if self.controller is not None:
            return not isinstance(self.controller, diffrax.ConstantStepSize)
        return isinstance(self.method, str) and self.method in ADAPTIVE

    @property
    def stability_limit(self) -> float | None:
        """Where the named method's stability region meets the negative real axis (None:
        not an explicit method's, or a diffrax object's, so no a-priori bound)."""
        if self.method == "auto":  # RK4 unless the driver resolves it (resolve_method)
            return STABILITY_LIMIT["rk4"]
        return STABILITY_LIMIT.get(self.method) if isinstance(self.method, str) else None

    def solver(self):
        if isinstance(self.method, diffrax.AbstractSolver):
            return self.method
        if self.method in ("rk4", "auto"):
            return _RK4()
        if self.method == "lawson4":
            from ._lawson import Lawson4

            return Lawson4()
        if self.method == "linear-rk4":
            from ._linear_rk4 import LinearRK4

            return LinearRK4()
        cls = ADAPTIVE.get(self.method) or FIXED[self.method]
        if self.method.startswith("kvaerno"):
            return cls(root_finder=diffrax.VeryChord(rtol=self.rtol, atol=self.atol))
        return cls()

    def step_controller(self):
        if self.controller is not None:
            return self.controller
        if not self.adaptive:
            return diffrax.ConstantStepSize()
        # Error control on the 14 physical states only; the metric integrals ride along.
        return diffrax.PIDController(
            rtol=self.rtol, atol=self.atol, norm=lambda e: jnp.sqrt(jnp.mean(e[0] ** 2))
        )

    def adjoint_method(self):
        return diffrax.RecursiveCheckpointAdjoint() if self.adjoint is None else self.adjoint

    def max_steps(self, duration: float) -> int:
        if not self.adaptive:
            return math.ceil(duration / (self.dt or self.dt_min)) + 1
        return math.ceil(self.max_steps_per_second * duration) + 16

    @property
    def first_step(self) -> float:
        return 1e-3 if self.dt is None else self.dt
