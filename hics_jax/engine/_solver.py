"""Solver choices for the engine, by name (measured in docs/solver.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import diffrax
import jax.numpy as jnp
import numpy as np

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
    "rk4": None,  # classic RK4 as an explicit Butcher tableau, below
    "heun": diffrax.Heun,
    "midpoint": diffrax.Midpoint,
    "ralston": diffrax.Ralston,
    "tsit5-fixed": diffrax.Tsit5,
}
# Where each fixed-step method's stability region meets the negative real axis (|h λ|).
STABILITY_LIMIT = {"rk4": 2.785, "heun": 2.0, "midpoint": 2.0, "ralston": 2.0,
                   "tsit5-fixed": 3.5}


class _RK4(diffrax.AbstractERK):
    """The classic fourth-order Runge–Kutta method (diffrax ships none by that name)."""

    tableau = diffrax.ButcherTableau(
        c=np.array([0.5, 0.5, 1.0]),
        b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
        b_error=np.array([0.0, 0.0, 0.0, 0.0]),
        a_lower=(
            np.array([0.5]),
            np.array([0.0, 0.5]),
            np.array([0.0, 0.0, 1.0]),
        ),
    )
    interpolation_cls = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        return 4


@dataclass(frozen=True)
class SolverConfig:
    """How each seed is integrated.

    Attributes:
        method: ``"tsit5"``, ``"dopri5"``, ``"dopri8"``, ``"bosh3"``, ``"kvaerno5"``,
            ``"kvaerno3"`` (adaptive, PID step control) or ``"rk4"``, ``"heun"``,
            ``"midpoint"``, ``"ralston"``, ``"tsit5-fixed"`` (fixed step ``dt``).
        rtol, atol: tolerances of the adaptive methods, on the 14 physical states only.
        dt: the fixed step, or the first step of an adaptive method, s. ``None`` (default)
            lets a fixed-step method choose ``min(dt_max, safety * limit / ρ)`` per setup,
            with ``ρ`` the spectral radius of the linearised model at the dampers' steepest
            slopes and ``limit`` the method's real-axis stability bound.
        dt_max: the accuracy cap of the automatic step, s.
        safety: fraction of the stability bound used by the automatic step.
        dt_min: below this automatic step a setup counts as diverging and is flagged.
        max_steps_per_second: step budget per simulated second of an adaptive method; a
            seed that needs more is flagged as failed.
    """

    method: str = "rk4"
    rtol: float = 1e-6
    atol: float = 1e-8
    dt: float | None = None
    dt_max: float = 2e-3
    safety: float = 0.85
    dt_min: float = 2e-5
    max_steps_per_second: int = 10_000

    def __post_init__(self):
        if self.method not in ADAPTIVE and self.method not in FIXED:
            names = ", ".join([*ADAPTIVE, *FIXED])
            raise InputError(f"solver: unknown method {self.method!r} (choose from {names})")
        for key in ("rtol", "atol", "dt", "dt_max", "safety", "dt_min"):
            v = getattr(self, key)
            if v is None and key == "dt":
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"solver {key}: must be > 0, got {v!r}")

    @property
    def adaptive(self) -> bool:
        return self.method in ADAPTIVE

    def solver(self):
        if self.method == "rk4":
            return _RK4()
        cls = ADAPTIVE.get(self.method) or FIXED[self.method]
        if self.method.startswith("kvaerno"):
            return cls(root_finder=diffrax.VeryChord(rtol=self.rtol, atol=self.atol))
        return cls()

    def controller(self):
        if not self.adaptive:
            return diffrax.ConstantStepSize()
        # Error control on the 14 physical states only; the metric integrals ride along.
        return diffrax.PIDController(
            rtol=self.rtol, atol=self.atol, norm=lambda e: jnp.sqrt(jnp.mean(e[0] ** 2))
        )

    def max_steps(self, duration: float) -> int:
        if not self.adaptive:
            return math.ceil(duration / (self.dt or self.dt_min)) + 1
        return math.ceil(self.max_steps_per_second * duration) + 16

    @property
    def first_step(self) -> float:
        return 1e-3 if self.dt is None else self.dt
