"""The lap-time objective: the mean lap time of the ride-coupled lap over fixed road seeds.

``J(θ) = mean_seeds T(θ) / mean_seeds T(θ0)`` on the same seeds, so the baseline scores 1.0
as it does for the grip-and-pitch objective, and ``1 - J`` is the share of the lap gained.
``T`` is :func:`hics_jax.lap_time`: the ride Monte Carlo on the lap trace and the
quasi-steady lap at their fixed point (docs/laptime.md).

With a :class:`~hics_jax.laptime.LapTimeConfig` (the point-mass lap), the gradient is taken
with the converged trace held (``lap_time(..., hold=...)``): at each step the fixed point is
found at the current parameters (forward only), then ``jax.grad`` differentiates the lap
that the ride on that trace gives. What it leaves out is how the trace itself would move
with the parameters, which can be the larger part (docs/laptime.md); a step that the held
gradient gets wrong is caught by the held-out validation like any other.

With an :class:`~hics_jax.laptime.AxleLapConfig` (the axle-limited lap), ``T`` is
:func:`~hics_jax.laptime.axle_lap_time` and the gradient is the total derivative through the
converged fixed point (implicit function theorem, one adjoint solve per step). Every
discrete size the lap picks per setup (the ride's step, the lap's jerk grid, the ride
window and road length) is held from the baseline (``with_held_grids``), so that ``T`` is a
smooth function of the parameters for the whole run.

A parameter set whose fixed point does not converge, whose ride fails, or whose lap leaves
the ride window scores NaN: never the best, and counted as failed.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from .. import _stats
from .._errors import InputError
from .._setup import Setup
from ..laptime import AxleLapConfig, LapTimeConfig, LapTimeNotConverged, axle_lap_time, lap_time
from ._constraints import Limits, penalty
from ._objective import cost_timing
from ._params import Params, apply_params, check_startable, get_values

OBJECTIVES = ("grip-pitch", "laptime")


def _summary(res, norm: float) -> dict:
    laps = np.asarray(jax.lax.stop_gradient(res.lap_time_s), float)
    s = _stats.summarize(laps)
    return {"objective": float(s["mean"] / norm), "scenarios": {"lap": {
        "lap_time_s": float(s["mean"]), "lap_time_ci95": s["ci95"],
        "base_lap_time_s": float(res.base_lap_time_s), "iterations": int(res.iterations)}}}


def _failed_summary() -> dict:
    nan = float("nan")
    return {"objective": nan, "scenarios": {"lap": {
        "lap_time_s": nan, "lap_time_ci95": [nan, nan], "base_lap_time_s": nan,
        "iterations": 0}}}


class LapTimeEvaluator:
    """The lap-time objective of one run: the evaluator :func:`~hics_jax.optimize.optimize`
    and :func:`~hics_jax.optimize.random_search` drive (``value_and_grad``, ``evaluate``).

    Args:
        setup: the baseline (start point and normaliser).
        free: the free parameter names.
        config: the lap-time settings (track, road, fixed point): a
            :class:`~hics_jax.laptime.LapTimeConfig` (point-mass lap, held-trace gradient)
            or an :class:`~hics_jax.laptime.AxleLapConfig` (axle-limited lap, total
            derivative).
        limits: the constraints, as a penalty added to the loss.
        train_seeds, val_seeds: road seed indices.

    Example:
        >>> import hics_jax, numpy as np  # doctest: +SKIP
        >>> ev = LapTimeEvaluator(hics_jax.load_setup("bs19-passive"), ("k_f",),  # doctest: +SKIP
        ...                       LapTimeConfig(), Limits(), np.arange(2), np.arange(9, 11))
        >>> round(ev.evaluate(zero_params(ev.base), "train")[0]["objective"], 12)  # doctest: +SKIP
        1.0
    """

    def __init__(self, setup: Setup, free, config: LapTimeConfig | AxleLapConfig,
                 limits: Limits, train_seeds: np.ndarray, val_seeds: np.ndarray):
        # what is chosen discretely per setup is chosen once, from the baseline, for the run
        self.axle = isinstance(config, AxleLapConfig)
        held = (config.with_held_grids(setup) if self.axle else config.with_fixed_step(setup))
        self.setup, self.config, self.limits = setup, held, limits
        self.base = get_values(setup, free)
        check_startable(self.base)
        self.train_seeds, self.val_seeds = np.asarray(train_seeds), np.asarray(val_seeds)
        self.t_fwd: list[float] = []
        self.t_vg: list[float] = []
        self.norm_train = self._baseline(self.train_seeds, "training")
        self.norm_val = self._baseline(self.val_seeds, "held-out")

    def _baseline(self, seeds, which: str) -> float:
        try:
            res = self._lap(self.setup, seeds)
        except LapTimeNotConverged as err:
            raise InputError(f"baseline lap time on the {which} seeds: {err}") from None
        t = float(np.mean(np.asarray(res.lap_time_s)))
        if not (np.isfinite(t) and t > 0):
            raise InputError(f"baseline lap time on the {which} seeds is {t!r}: it cannot "
                             "normalise the objective")
        return t

    def _lap(self, setup: Setup, seeds, hold=None):
        run = axle_lap_time if self.axle else lap_time
        return run(setup, self.config.track, seeds, config=self.config, hold=hold)

    def setup_at(self, theta: Params) -> Setup:
        return apply_params(self.setup, theta, self.base)

    def value_and_grad(self, theta: Params):
        """Loss, objective, penalty, terms, failed seeds and the gradient at ``theta``."""
        t0 = time.perf_counter()
        seeds = self.train_seeds

        def failed():
            nan = float("nan")
            g = {n: jnp.full_like(jnp.asarray(v, float), jnp.nan) for n, v in theta.items()}
            self.t_vg.append(time.perf_counter() - t0)
            return nan, nan, nan, {}, int(seeds.size), g

        held = None
        if not self.axle:  # the point-mass lap: its fixed point at θ, held under the gradient
            try:
                held = self._lap(self.setup_at(theta), seeds)
            except (LapTimeNotConverged, InputError):
                return failed()

        def loss(th):
            s = self.setup_at(th)
            res = self._lap(s, seeds, hold=held)
            j = jnp.mean(res.lap_time_s) / self.norm_train
            pen = penalty(s, self.limits)
            return j + pen, (j, pen)

        try:
            (loss_v, (j, pen)), g = jax.value_and_grad(loss, has_aux=True)(theta)
        except (LapTimeNotConverged, InputError):  # the fixed point or its adjoint solve
            return failed()
        jax.block_until_ready(g)
        self.t_vg.append(time.perf_counter() - t0)
        return float(loss_v), float(j), float(pen), {}, 0, g

    def evaluate(self, theta: Params, which: str) -> tuple[dict, float, int]:
        """Forward only: the summary on ``"train"`` or ``"val"`` seeds and the penalty."""
        s = self.setup_at(theta)
        seeds, norm = ((self.train_seeds, self.norm_train) if which == "train"
                       else (self.val_seeds, self.norm_val))
        t0 = time.perf_counter()
        try:
            summ, nf = _summary(self._lap(s, seeds), norm), 0
        except (LapTimeNotConverged, InputError):
            summ, nf = _failed_summary(), int(seeds.size)
        self.t_fwd.append((time.perf_counter() - t0) / len(seeds))
        return summ, float(penalty(s, self.limits)), nf

    def timing(self) -> dict:
        return {"gradient": "reverse",
                **cost_timing(self.t_vg, self.t_fwd, len(self.train_seeds))}
