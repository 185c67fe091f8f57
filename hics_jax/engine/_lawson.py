"""A stiff-capable fixed-step method: Lawson's integrating-factor RK4 on the linearisation.

The HIS's hydraulic damping puts real eigenvalues near -3500 1/s into the linearised model,
so explicit RK4 is stable only below about 0.8 ms, where its metric error is 1e-7: the
step is held by stability, not accuracy. Lawson's method (Lawson 1967; Hochbruck and
Ostermann, Acta Numerica 2010, §2.3) writes the 14 physical states as

    x' = A x + g(t, x),    g = f - A x,

with ``A`` the setup's low-speed linearisation (:func:`~hics_jax.models.state_space`: the
same matrix the stability bound and the spectral prediction use), and applies classical RK4
to ``v = exp(-(t - t_n) A) x``. The stiff linear part is then propagated exactly, and only the
remainder ``g`` (the dampers' knees, the tyre contact, the road and the loads) is treated
explicitly; its stiffness is the dampers' departure from their low-speed rate, not the rate
itself. One step, with ``E = exp(A h)`` and ``E₂ = exp(A h/2)``:

    G1 = g(t, x)
    G2 = g(t + h/2, E₂ (x + h/2 G1))
    G3 = g(t + h/2, E₂ x + h/2 G2)
    G4 = g(t + h,   E x + h E₂ G3)
    x⁺ = E x + h/6 (E G1 + 2 E₂ (G2 + G3) + G4)

The metric integrals and the tracking state (no linear part) take the plain RK4 weights at
the same stages. ``E₂`` is one 14×14 matrix per setup (``E`` is applied as ``E₂ E₂``, below),
computed once per solve and shared by every seed of the batch, so each product is one
``(14, 14) @ (14, B)`` GEMM.
Two identities make a step cheaper than the formula reads. ``A = [[0, I], [A_q, A_v]]`` and
the field's first half is ``q' = q̇``, so ``g``'s first half vanishes: ``g`` is carried as its
last seven rows, and ``A x`` and ``E₂ G1`` are ``(7, 14)`` and ``(14, 7)`` products (the
solver relies on that structure: its state must be ``[q, q̇]``). And ``E``
is applied as ``E₂ E₂``, so that ``E₂ x`` and ``E₂ G1`` serve three stages each: four
propagator products a step instead of six, and about 55% of the multiply-adds.

The solver carries its linear part ``A`` (``Lawson4(linear_part=A)``; the engine builds it
from the setup's model inside the compiled solve, so ``A`` is data there, and never reads it
from the problem's ``args``), and with :meth:`Lawson4.with_step` its propagators for whole
steps of one length, computed before the loop; a step of another length then fails the
solve. Without them it computes them in ``init`` and recomputes them for a step of another
length (a clipped last step). The method is fourth order for smooth ``g``, exact for a
linear model without forcing, and differentiable (``expm`` has a JVP), so it plugs into
``diffeqsolve`` with its adjoints like any diffrax solver.
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import jax
import jax.numpy as jnp
from jaxtyping import Array

from ._methods import FixedStepMethod
from ._step_constants import same_step, step_constants


def _half_step_propagator(a, h):
    # E = exp(A h) is never formed: the step applies it as E₂ E₂ (module doc)
    return jax.scipy.linalg.expm(0.5 * a * h)


class Lawson4(diffrax.AbstractSolver, FixedStepMethod):
    """Lawson RK4 for the engine's state ``(x (14, …), integrals, tracking)`` (module doc).

    ``linear_part`` is the ``(14, 14)`` matrix ``A`` the method propagates exactly (the
    setup's :func:`~hics_jax.models.state_space`; a ``SolverConfig`` holds ``Lawson4()``
    without it, and the engine gives each solve its setup's). It never reads the problem's
    ``args``. The dense output is linear between step ends (``SaveAt(ts=...)`` is for
    plots).

    Example:
        >>> import hics_jax
        >>> res = hics_jax.simulate(hics_jax.load_setup("bs19-his"),
        ...                         hics_jax.ConstantSpeed(duration=0.5), seeds=2,
        ...                         solver=hics_jax.SolverConfig(method="lawson4", dt=4e-3))
        >>> bool(res.ok.all()), res.solver
        (True, 'lawson4')
    """

    name: ClassVar[str] = "lawson4"
    stability_limit: ClassVar[None] = None  # the stiff part is exact: the pilot finds the step

    linear_part: Array | None = None
    # ``(E₂, h)`` computed before the solve (:meth:`with_step`), so that they are constants
    # of the step loop rather than part of its state: a reverse pass then stores the state
    # alone at each checkpoint, not a 14×14 matrix beside it.
    propagators: tuple | None = None

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.LocalLinearInterpolation

    def with_step(self, h) -> Lawson4:
        """This solver with its propagators for steps of length ``h`` computed now."""
        a = self._a()
        return Lawson4(linear_part=a, propagators=(_half_step_propagator(a, h), h))

    def _a(self):
        if self.linear_part is None:
            raise ValueError("Lawson4: no linear_part; build it as Lawson4(linear_part=A)")
        return self.linear_part

    def order(self, terms):
        return 4

    def init(self, terms, t0, t1, y0, args):
        if self.propagators is not None:
            return None
        h = t1 - t0
        return _half_step_propagator(self._a(), h), h

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del made_jump
        a = self._a()
        e2_ref, h_ref = solver_state if self.propagators is None else self.propagators
        h = t1 - t0
        # Precomputed for the engine's whole steps: no second exponential in the loop (expm
        # is a large program to compile).
        e2, result = step_constants(
            e2_ref, same_step(h, h_ref, t1), lambda: _half_step_propagator(a, h),
            precomputed=self.propagators is not None)
        half = 0.5 * h
        x0, acc0, tr0 = y0

        def mm(m, v):  # (14, n) @ (n, …)
            return jnp.tensordot(m, v, axes=1)

        # The linear part of a second-order system is [[0, I], [A_q, A_v]] and the field's
        # first half is q' = q̇, so g's first half is q̇ - q̇ = 0: g is carried as its second
        # half alone, and the products with it are half as wide.
        m = x0.shape[0] // 2
        a_low, e2_low = a[m:], e2[:, m:]

        def g(t, x, acc, tr):
            dx, dacc, dtr = terms.vf(t, (x, acc, tr), args)
            return dx[m:] - mm(a_low, x), dacc, dtr

        def lift(x, w):  # x + [0; w]
            return jnp.concatenate([x[:m], x[m:] + w])

        # Every product with E is written as two with E₂ (E = E₂ E₂), so that E₂ x and E₂ G1
        # serve three stages each: four propagator products a step instead of six.
        g1, q1, r1 = g(t0, x0, acc0, tr0)
        e2x, e2g1 = mm(e2, x0), mm(e2_low, g1)
        g2, q2, r2 = g(t0 + half, e2x + half * e2g1, acc0 + half * q1, tr0 + half * r1)
        g3, q3, r3 = g(t0 + half, lift(e2x, half * g2), acc0 + half * q2, tr0 + half * r2)
        g4, q4, r4 = g(t1, mm(e2, lift(e2x, h * g3)), acc0 + h * q3, tr0 + h * r3)
        x1 = lift(mm(e2, lift(e2x + (h / 6.0) * e2g1, (h / 3.0) * (g2 + g3))), (h / 6.0) * g4)
        acc1 = acc0 + (h / 6.0) * (q1 + 2.0 * (q2 + q3) + q4)
        tr1 = tr0 + (h / 6.0) * (r1 + 2.0 * (r2 + r3) + r4)
        y1 = (x1, acc1, tr1)
        return y1, None, dict(y0=y0, y1=y1), solver_state, result

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)
