"""Classic RK4 in propagator form, for a setup whose equations of motion are exactly linear.

With linear dampers, bilateral linear tyres and no travel stops the 14 states obey

    x' = A x + B u(t) + L(t),    u = [y, y'] (road heights and rates), L = M⁻¹ Q (the loads),

with ``A`` and ``B`` from :func:`~hics_jax.models.state_space`. One classic RK4 step reads the
inputs at ``t``, ``t + h/2`` and ``t + h`` only, and is linear in all of them, so it collapses
to one product per step,

    x⁺ = Pₓ x + P_u [u(t), u(t+h/2), u(t+h)] + P_L [L(t), L(t+h/2), L(t+h)],

with ``Pₓ = I + hA + (hA)²/2 + (hA)³/6 + (hA)⁴/24`` and ``P_u``, ``P_L`` the same stage sums
applied to the inputs (:func:`rk4_maps`). The states are RK4's to rounding, and so are its
stability region (the engine's stability bound holds unchanged) and its order. The matrices
depend on the setup and the step only, so a batch shares them: each step is one
``(14, 38) @ (38, B)`` GEMM instead of four evaluations of the vector field.

The metric integrals are taken by the trapezoid rule on the step-end outputs, not at RK4's
four stages: 15 outputs a step instead of 60. For a stationary response the trapezoid rule
on a uniform grid is exact but for its end corrections, and on the paper's passive-linear
car it is as accurate as RK4's own quadrature at the steps that matter (docs/solver.md),
so the engine's step pilot picks the same or a larger step. The contact tracking is folded
into the step from its end state, as the engine does for every method.

The solver is a diffrax ``AbstractSolver`` that carries what it needs and never opens the
problem's ``args``: the linear system ``(A, B)`` (:func:`linear_system`), the maps for whole
steps of one length (:meth:`LinearRK4.with_step`, what the engine takes; without them it
computes them in ``init``), and the problem's own functions for the inputs, the outputs and
the contact observation, which it calls with ``args`` as a diffrax solver calls its vector
field. A ``SolverConfig`` holds a bare ``LinearRK4()``; the engine builds each solve's from
its setup's model inside the compiled program, so the matrices are data there. Everything
is differentiable in the setup.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from ..models import CarModel, state_space
from ._methods import FixedStepMethod
from ._metrics import track_step
from ._step_constants import same_step, step_constants

N_INPUTS = 8  # u = [y (4), y' (4)]
N_LOADS = 7


def is_exactly_linear(model: CarModel) -> bool:
    """Whether ``model``'s equations of motion are affine in the state and the inputs:
    linear dampers, bilateral linear tyres, no travel stops (a static property of the setup).

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import build_model
        >>> [is_exactly_linear(build_model(hics_jax.load_setup(n)))
        ...  for n in ("bs19-passive-linear", "bs19-passive")]
        [True, False]
    """
    return (model.tyre.contact == "linear" and model.stops is None
            and all(d.law == "linear" for d in model.dampers))


def rk4_maps(a, b, h):
    """``(Pₓ, P_v)`` of one RK4 step of ``x' = A x + B v(t)``, with ``v`` read at ``t``,
    ``t + h/2`` and ``t + h``: ``x⁺ = Pₓ x + P_v [v(t), v(t+h/2), v(t+h)]``.

    Example:
        >>> import jax.numpy as jnp
        >>> a, b = jnp.array([[-2.0]]), jnp.array([[1.0]])
        >>> px, pv = rk4_maps(a, b, 0.1)
        >>> round(float(px[0, 0]), 8)  # 1 - 0.2 + 0.02 - 0.004/3 + 0.0002/3
        0.81873333
        >>> float(px[0, 0] * 0.5 + pv.sum())  # x = 1/2 is the steady state under v = 1
        0.5
    """
    n, m = b.shape
    eye = jnp.eye(n, dtype=a.dtype)
    zero = jnp.zeros_like(b)
    # which input each stage reads: t, t + h/2, t + h/2, t + h
    reads = [jnp.concatenate([b if j == k else zero for j in range(3)], axis=1)
             for k in (0, 1, 1, 2)]
    stage_x, stage_v = eye, jnp.zeros((n, 3 * m), a.dtype)
    sum_x, sum_v = jnp.zeros_like(eye), jnp.zeros_like(stage_v)
    for read, frac, weight in zip(reads, (0.5, 0.5, 1.0, None), (1.0, 2.0, 2.0, 1.0),
                                  strict=True):
        kx, kv = a @ stage_x, a @ stage_v + read
        sum_x, sum_v = sum_x + weight * kx, sum_v + weight * kv
        if frac is not None:
            stage_x, stage_v = eye + (frac * h) * kx, (frac * h) * kv
    return eye + (h / 6.0) * sum_x, (h / 6.0) * sum_v


def linear_system(model: CarModel):
    """``(A, B)`` of ``x' = A x + B [u, L]`` for an exactly linear ``model`` (14 × 14 and
    14 × 15: the road heights and rates, then the loads)."""
    a, b_y, b_v = state_space(model)
    to_rate = jnp.concatenate([jnp.zeros((7, N_LOADS), a.dtype), jnp.diag(1.0 / model.mass)])
    return a, jnp.concatenate([b_y, b_v, to_rate], axis=1)


def system_maps(a, b, h):
    """The ``(W_x, W_L)`` of :func:`linear_system`'s ``(A, B)`` for steps of length ``h``:
    ``x⁺ = W_x [x, u0, uh, u1] + W_L [L0, Lh, L1]`` (14 × 38 and 14 × 21)."""
    px, pv = rk4_maps(a, b, h)
    per = N_INPUTS + N_LOADS
    road = [j for k in range(3) for j in range(k * per, k * per + N_INPUTS)]
    loads = [j for k in range(3) for j in range(k * per + N_INPUTS, (k + 1) * per)]
    return jnp.concatenate([px, pv[:, jnp.array(road)]], axis=1), pv[:, jnp.array(loads)]


def step_maps(model: CarModel, h):
    """The setup's ``(W_x, W_L)`` for steps of length ``h`` (:func:`system_maps`)."""
    return system_maps(*linear_system(model), h)


def _times(w, z):
    return jnp.tensordot(w, z, axes=1)


class LinearRK4(diffrax.AbstractSolver, FixedStepMethod):
    """RK4 in propagator form for an exactly linear setup, on the engine's state
    ``(x, integrals, tracking)`` (module doc).

    Attributes:
        system: ``(A, B)`` of :func:`linear_system`.
        maps: ``(W_x, W_L, h)`` for whole steps of ``h`` (:meth:`with_step`), or None.
        inputs: ``(t, args) -> (road, rate, loads)``, the excitation at ``t``.
        outputs: ``(x, road, rate, args) -> (15, …)``, the metric outputs less their
            reference.
        contact: ``(x, road, rate, args) -> …``, the contact observation the tracking takes.

    Example:
        >>> import hics_jax
        >>> res = hics_jax.simulate(hics_jax.load_setup("bs19-passive-linear"),
        ...                         hics_jax.ConstantSpeed(duration=0.5), seeds=2,
        ...                         solver=hics_jax.SolverConfig(method="linear-rk4", dt=4e-3))
        >>> bool(res.ok.all()), res.solver
        (True, 'linear-rk4')
    """

    name: ClassVar[str] = "linear-rk4"
    stability_limit: ClassVar[float] = 2.785  # RK4's, to rounding

    system: tuple | None = None
    # computed before the solve, so that the step loop holds them as constants and a
    # reverse pass checkpoints the state alone
    maps: tuple | None = None
    inputs: Callable | None = eqx.field(default=None, static=True)
    outputs: Callable | None = eqx.field(default=None, static=True)
    contact: Callable | None = eqx.field(default=None, static=True)

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.LocalLinearInterpolation

    def with_step(self, h) -> LinearRK4:
        """This solver with its maps for steps of length ``h`` computed now."""
        return dataclasses.replace(self, maps=(*system_maps(*self.system, h), h))

    def _start(self, t, x, args):
        """What a step reads at its start ``t``: the road, its rate, the loads and the
        outputs.

        A step ends where the next begins, so each step hands its end values on in the
        solver state (as a first-same-as-last method does) instead of the next step
        computing them again: one of the three road and load evaluations a step, and one of
        its two output evaluations, fewer, for the same metrics, bitwise (CHANGELOG.md has
        the measurement).
        """
        r, v, loads = self.inputs(t, args)
        return r, v, loads, self.outputs(x, r, v, args)

    def order(self, terms):
        return 4

    def init(self, terms, t0, t1, y0, args):
        h = t1 - t0
        maps = None if self.maps is not None else (*system_maps(*self.system, h), h)
        return maps, self._start(t0, y0[0], args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        maps, start = solver_state
        w_x, w_l, h_ref = maps if self.maps is None else self.maps
        h = t1 - t0
        (w_x, w_l), result = step_constants(
            (w_x, w_l), same_step(h, h_ref, t1), lambda: system_maps(*self.system, h),
            precomputed=self.maps is not None)
        x0, acc0, tr0 = y0
        if made_jump is not False:  # after a jump in the state, read its start afresh
            start = jax.lax.cond(made_jump, lambda: self._start(t0, x0, args), lambda: start)
        # the road under the wheels, its rate and the loads at t0 (the last step's end),
        # the midpoint and t1
        road0, rate0, load0, o0 = start
        road_h, rate_h, load_h = self.inputs(t0 + 0.5 * h, args)
        road1, rate1, load1 = self.inputs(t1, args)
        z = jnp.concatenate([x0, road0, rate0, road_h, rate_h, road1, rate1])
        forced = _times(w_l, jnp.concatenate([load0, load_h, load1]))  # shared by the batch
        x1 = _times(w_x, z) + forced.reshape(forced.shape + (1,) * (z.ndim - 1))
        o1 = self.outputs(x1, road1, rate1, args)
        acc1 = acc0 + (0.5 * h) * jnp.stack([o0 + o1, o0 * o0 + o1 * o1])
        tr1 = track_step(tr0, self.contact(x1, road1, rate1, args), h)
        y1 = (x1, acc1, tr1)
        return y1, None, dict(y0=y0, y1=y1), (maps, (road1, rate1, load1, o1)), result

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)
