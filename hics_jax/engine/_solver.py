"""How each seed is integrated: diffrax solver and step-size controller objects.

A method given by name (``SolverConfig(method="tsit5")``, the CLI's ``--solver``, a TOML
config) becomes its objects once, when the configuration is made; the engine then works with
the objects and their types, and the name is only what a run reports (``Results.solver``).
``"auto"`` leaves the choice to the run's plan: :func:`choose_solver` maps a setup's model
structure (and its stiffness) to a method object. Measured in docs/solver.md.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import diffrax
import jax.numpy as jnp

from .._errors import InputError
from ._lawson import Lawson4
from ._linear_rk4 import LinearRK4, is_exactly_linear
from ._methods import RK4, FixedStepMethod, FixedTsit5, Heun, Midpoint, Ralston


def _kvaerno(cls):
    def make(cfg):
        return cls(root_finder=diffrax.VeryChord(rtol=cfg.rtol, atol=cfg.atol))
    return make


# The names a user may give, and the objects they stand for (made once per configuration).
ADAPTIVE_METHODS = {
    "tsit5": lambda cfg: diffrax.Tsit5(),
    "dopri5": lambda cfg: diffrax.Dopri5(),
    "dopri8": lambda cfg: diffrax.Dopri8(),
    "bosh3": lambda cfg: diffrax.Bosh3(),
    "kvaerno5": _kvaerno(diffrax.Kvaerno5),
    "kvaerno3": _kvaerno(diffrax.Kvaerno3),
}
FIXED_METHODS = {cls.name: cls for cls in (RK4, Lawson4, LinearRK4, Heun, Midpoint, Ralston,
                                            FixedTsit5)}
# An RK4 step held by stability below this (the step at which accuracy binds on the paper's
# passive cars is 3-6 ms): the setup is stiff, and Lawson RK4 takes over under "auto".
STIFF_STEP = 2e-3


def choose_solver(structure, rk4_stable_step: float | None) -> FixedStepMethod:
    """``"auto"``'s method for a model: Lawson RK4 where RK4's stable step (``safety``
    times its bound, s) falls below :data:`STIFF_STEP` (the HIS); RK4 in propagator form for
    an exactly linear model (a static property of ``structure``, the model or its shapes);
    else RK4. ``rk4_stable_step=None`` (a traced setup: no values) skips the stiffness test.

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import build_model
        >>> linear = build_model(hics_jax.load_setup("bs19-passive-linear"))
        >>> choose_solver(linear, 5e-3), choose_solver(linear, 8e-4)
        (LinearRK4(), Lawson4())
    """
    if rk4_stable_step is not None and rk4_stable_step < STIFF_STEP:
        return Lawson4()
    return LinearRK4() if is_exactly_linear(structure) else RK4()


def _physical_rms(err):
    # the error norm of the adaptive methods: the 14 physical states only; the metric
    # integrals ride along (a module-level function, so that equal configurations compare
    # equal and share their compiled programs)
    return jnp.sqrt(jnp.mean(err[0] ** 2))


@dataclass(frozen=True, repr=False)
class SolverConfig:
    """How each seed is integrated: a diffrax solver and step-size controller.

    Attributes:
        method: the method, by name or as an object. ``"auto"`` (default): the run's plan
            chooses per setup (:func:`choose_solver`: :class:`RK4`; :class:`Lawson4` for a
            setup whose RK4 step would be held by stability below :data:`STIFF_STEP`, like
            the HIS; :class:`LinearRK4` for an exactly linear one, like
            ``bs19-passive-linear``); unresolved, it runs RK4. A name — ``"tsit5"``,
            ``"dopri5"``, ``"dopri8"``, ``"bosh3"``, ``"kvaerno5"``, ``"kvaerno3"``
            (adaptive, PID step control) or ``"rk4"``, ``"heun"``, ``"midpoint"``,
            ``"ralston"``, ``"tsit5-fixed"``, ``"lawson4"``, ``"linear-rk4"`` (fixed step;
            the last for exactly linear setups only) — stands for its object, made once
            here. Or any ``diffrax.AbstractSolver`` instance.
        controller: a ``diffrax.AbstractStepSizeController`` to use instead of the method's
            default (PID for the adaptive names, constant steps otherwise). A solver object
            without a controller, or with ``diffrax.ConstantStepSize()``, takes fixed steps
            and then needs ``dt``, unless it is a :class:`FixedStepMethod` (the engine's
            own, which know their stability limit).
        adjoint: a ``diffrax.AbstractAdjoint`` for reverse-mode gradients (default diffrax's
            ``RecursiveCheckpointAdjoint``).
        metric_tol: the relative accuracy asked of every RMS/std metric (default 1e-3, i.e.
            0.1%). With ``dt=None`` a fixed-step method then takes the largest step a pilot
            batch shows to hold it (engine/_accuracy.py, docs/solver.md), never beyond
            ``safety`` times the stability bound. ``None``: the a-priori rule below.
        rtol, atol: tolerances of the adaptive named methods, on the 14 physical states only.
        dt: the fixed step, or the first step of an adaptive method, s. ``None`` (default)
            lets a fixed-step method choose its step per setup: from ``metric_tol`` by a
            pilot, or (``metric_tol=None``, or a setup being differentiated, whose values
            are not at hand) ``min(dt_max, safety * limit / ρ)``, with ``ρ`` the spectral
            radius of the linearised model at the dampers' steepest slopes and ``limit`` the
            method's real-axis stability limit (:attr:`FixedStepMethod.stability_limit`).
            A ``dt`` beyond the bound is refused.
        dt_max: the cap of the a-priori step, s.
        safety: fraction of the stability bound used by the automatic step.
        dt_min: below this automatic step a setup counts as diverging and is flagged.
        max_steps_per_second: step budget per simulated second of an adaptive method; a
            seed that needs more is flagged as failed.

    Made from these, once:

    - ``solver``: the diffrax solver object (``RK4()`` under ``"auto"`` until a plan
      resolves it);
    - ``stepsize_controller``: the diffrax step-size controller object;
    - ``name``: the method's name, as runs report it (a given name; a
      :class:`FixedStepMethod`'s own; another object's class name).

    Two configurations are equal, and share their compiled programs, when these and the
    numbers are: ``method="rk4"`` and ``method=RK4()`` are one configuration.

    Example:
        >>> import diffrax, hics_jax
        >>> cfg = hics_jax.SolverConfig()  # fixed steps, method and step chosen per setup
        >>> cfg.name, cfg.adaptive, hics_jax.SolverConfig(method="tsit5", rtol=1e-8).adaptive
        ('auto', False, True)
        >>> hics_jax.SolverConfig(method="lawson4").solver
        Lawson4()
        >>> from hics_jax.engine import RK4
        >>> hics_jax.SolverConfig(method="rk4") == hics_jax.SolverConfig(method=RK4())
        True
        >>> repr(hics_jax.SolverConfig(method=RK4())) == repr(hics_jax.SolverConfig(method="rk4"))
        True
        >>> own = hics_jax.SolverConfig(method=diffrax.Tsit5(),
        ...                             controller=diffrax.PIDController(rtol=1e-7, atol=1e-9))
        >>> own.adaptive, own.name
        (True, 'Tsit5')
        >>> hics_jax.SolverConfig(method="euler")
        Traceback (most recent call last):
        ...
        hics_jax._errors.InputError: solver: unknown method 'euler' (choose from auto, tsit5, ...)
    """

    # compare=False: the objects made from it, below, are what a configuration is
    method: str | diffrax.AbstractSolver = field(default="auto", compare=False)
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
    solver: diffrax.AbstractSolver = field(init=False, repr=False)
    name: str = field(init=False, repr=False)
    stepsize_controller: diffrax.AbstractStepSizeController = field(
        init=False, repr=False, compare=False)
    auto: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self):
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
        method, named_adaptive = self.method, False
        if isinstance(method, diffrax.AbstractSolver):
            solver = method
            name = method.name if isinstance(method, FixedStepMethod) else type(method).__name__
        elif method == "auto":
            solver, name = RK4(), "auto"
        elif method in ADAPTIVE_METHODS:
            solver, name, named_adaptive = ADAPTIVE_METHODS[method](self), method, True
        elif method in FIXED_METHODS:
            solver, name = FIXED_METHODS[method](), method
        else:
            names = ", ".join(["auto", *ADAPTIVE_METHODS, *FIXED_METHODS])
            raise InputError(f"solver: unknown method {method!r} (choose from {names})")
        if self.controller is not None:
            controller = self.controller
        elif named_adaptive:
            controller = diffrax.PIDController(rtol=self.rtol, atol=self.atol,
                                               norm=_physical_rms)
        else:
            controller = diffrax.ConstantStepSize()
        for key, value in (("solver", solver), ("name", name),
                           ("stepsize_controller", controller),
                           ("auto", isinstance(method, str) and name == "auto")):
            object.__setattr__(self, key, value)
        if (not isinstance(method, str) and not self.adaptive and self.dt is None
                and not isinstance(solver, FixedStepMethod)):
            raise InputError(
                "solver dt: a fixed-step diffrax solver object needs an explicit step dt")

    def __repr__(self) -> str:
        # a method by its name where it has one of the engine's, so that the name and its
        # object read alike (and key the step cache's file alike)
        shown = dict((f.name, getattr(self, f.name)) for f in dataclasses.fields(self)
                     if f.init)
        if isinstance(self.method, str) or isinstance(self.solver, FixedStepMethod):
            shown["method"] = self.name
        return f"SolverConfig({', '.join(f'{k}={v!r}' for k, v in shown.items())})"

    def using(self, solver: diffrax.AbstractSolver) -> SolverConfig:
        """This configuration with ``solver`` as its method (how a plan resolves
        ``"auto"``)."""
        return dataclasses.replace(self, method=solver)

    @property
    def adaptive(self) -> bool:
        return not isinstance(self.stepsize_controller, diffrax.ConstantStepSize)

    @property
    def chooses_step(self) -> bool:
        """Whether the engine may choose this method's fixed step (a named method, or a
        :class:`FixedStepMethod` object): with a step given, it may also pass it at run
        time rather than build it into the program."""
        return isinstance(self.method, str) or isinstance(self.solver, FixedStepMethod)

    @property
    def stability_limit(self) -> float | None:
        """Where the method's stability region meets the negative real axis
        (:attr:`FixedStepMethod.stability_limit`; None for any other diffrax object, and for
        Lawson RK4, so no a-priori bound)."""
        if isinstance(self.solver, FixedStepMethod):
            return self.solver.stability_limit
        return None

    def adjoint_method(self):
        return diffrax.RecursiveCheckpointAdjoint() if self.adjoint is None else self.adjoint

    def max_steps(self, duration: float) -> int:
        if not self.adaptive:
            return math.ceil(duration / (self.dt or self.dt_min)) + 1
        return math.ceil(self.max_steps_per_second * duration) + 16

    @property
    def first_step(self) -> float:
        return 1e-3 if self.dt is None else self.dt
