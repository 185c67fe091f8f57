"""The pure core of the engine: one batch of road seeds, solved by diffrax, to metric arrays.

No devices, chunks, progress or Python-side checks: :func:`solve_batch` is a pure function of
its array arguments for a fixed :class:`~hics_jax.engine.BatchConfig`, so ``jax.jit``,
``jax.vmap``, ``jax.grad`` and ``shard_map`` apply to it as they do to any JAX function.
"""

from __future__ import annotations

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._errors import InputError
from .._precision import run_dtype
from .._setup import Setup
from ..inputs import (
    ConstantSpeed,
    Lap,
    LapTrace,
    Road,
    RoadBatch,
    trace_astype,
)
from ..models import acceleration, build_model, static_equilibrium
from ._accuracy import (
    WHOLE_STEP_SLACK,
    whole_step_traced,
)
from ._excitation import drive as _drive
from ._excitation import excitation as _excitation
from ._lawson import Lawson4
from ._linear_rk4 import LinearRK4, linear_system
from ._metrics import (
    OUTPUTS,
    contact_observation,
    finalize,
    finalize_tracking,
    outputs,
    track_start,
    track_step,
)
from ._roads import make_roads
from ._solver import SolverConfig
from ._spec import BatchConfig
from ._stability import stability_bound, stable_step

STATUS_OK = 0


STATUS_SOLVER_FAILED = 1


STATUS_NONFINITE = 2


STATUS_DIVERGED = 3


# A response no car survives: body or wheel motion of more than a metre (or a radian) RMS.
# A fixed step beyond a stiff stop's stability, say, can blow up yet stay finite; such a seed
# is flagged like a non-finite one instead of entering the aggregates.
DIVERGED_RMS = 1.0


# The vector field and the contact observation are each traced once per program and reused
# by every stage, the initial state and the saved outputs (4-13 calls a step function):
# XLA inlines a nested jit, so the compiled program is the same, and tracing a solve takes
# about half as long (a gradient's, a third).
@eqx.filter_jit
def vector_field(t, state, args):
    """The 14 states and the metric integrands; one seed, or a batch (batch-last axes).

    The third part of the state, the contact tracking (engine/_metrics.py), is no integral:
    its rate is zero and :class:`_Tracked` updates it at the end of every step.
    """
    model, vehicle, man, road, ref = args
    x, _, track = state
    q, qd = x[:7], x[7:]
    y, y_rate, loads = _excitation(vehicle, man, road, t)
    qdd = acceleration(model, q, qd, y, y_rate, loads)
    dev = outputs(model, q, qd, y, y_rate) - ref
    return jnp.concatenate([qd, qdd]), jnp.stack([dev, dev * dev]), jnp.zeros_like(track)


@eqx.filter_jit
def observe_contact(t, x, args):
    """The contact observation of :func:`~hics_jax.engine.contact_observation` at ``t``."""
    model, vehicle, man, road, _ = args
    y, y_rate, _ = _excitation(vehicle, man, road, t)
    return contact_observation(model, x[:7], x[7:], y, y_rate)


class _Tracked(diffrax.AbstractWrappedSolver):
    """Any diffrax solver, plus the contact tracking folded in at the end of each step.

    Running minima and maxima, and times counted from a margin's two end values, are not
    integrals of the state, so they cannot ride in the vector field; they are updated from
    each step's end state instead (exact on the step grid, cheap: one road and load
    evaluation per step). A rejected adaptive step is discarded with its update.
    """

    solver: diffrax.AbstractSolver

    @property
    def term_structure(self):
        return self.solver.term_structure

    @property
    def interpolation_cls(self):  # pyright: ignore
        return self.solver.interpolation_cls

    @property
    def term_compatible_contr_kwargs(self):
        return self.solver.term_compatible_contr_kwargs

    @property
    def root_finder(self):
        # diffrax counts a wrapper of an implicit solver as implicit and reads its root
        # finder (to fill tolerances the engine has already set explicitly)
        return self.solver.root_finder

    def order(self, terms):
        return self.solver.order(terms)

    def strong_order(self, terms):
        return self.solver.strong_order(terms)

    def error_order(self, terms):
        return self.solver.error_order(terms)

    def init(self, terms, t0, t1, y0, args):
        return self.solver.init(terms, t0, t1, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        y1, err, dense, state, result = self.solver.step(
            terms, t0, t1, y0, args, solver_state, made_jump
        )
        track = track_step(y0[2], observe_contact(t1, y1[0], args), t1 - t0)
        return (y1[0], y1[1], track), err, dense, state, result

    def func(self, terms, t0, y0, args):
        return self.solver.func(terms, t0, y0, args)


def initial_batch(model, vehicle, man, table: RoadBatch):
    """:func:`initial_state` for every seed of a :class:`RoadBatch`, batch last."""
    dtype = man.v.dtype
    y0, y0_rate, loads0 = _excitation(vehicle, man, table, jnp.zeros((), dtype))
    q0 = jax.vmap(lambda y: static_equilibrium(model, y, loads0), in_axes=1, out_axes=1)(y0)
    qd0 = jnp.zeros_like(q0)
    return jnp.concatenate([q0, qd0]), outputs(model, q0, qd0, y0, y0_rate)


def initial_state(model, vehicle, man, road):
    """Static equilibrium under the t = 0 loads on the t = 0 road, at rest; and o_ref."""
    dtype = man.v.dtype
    y0, y0_rate, loads0 = _excitation(vehicle, man, road, jnp.zeros((), dtype))
    q0 = static_equilibrium(model, y0, loads0)
    qd0 = jnp.zeros(7, dtype)
    return jnp.concatenate([q0, qd0]), outputs(model, q0, qd0, y0, y0_rate)


def _record(t, x, model, vehicle, man, road):
    y, y_rate, _ = _excitation(vehicle, man, road, t)
    return jnp.concatenate([outputs(model, x[:7], x[7:], y, y_rate), y])


def _finish(acc, ref, track, duration, solved):
    metrics = finalize(acc, ref, duration) | finalize_tracking(track, duration)
    return metrics, seed_status(metrics, solved)


def seed_status(metrics: dict[str, Array], solved: Bool[ArrayLike, ""]) -> Int[Array, ""]:
    """One seed's status from its metrics: solved, finite, and inside any physical range.

    Example:
        >>> import jax.numpy as jnp
        >>> ok = {"bounce_rms": jnp.asarray(0.004), "tyre_load_FL_rms": jnp.asarray(900.0)}
        >>> int(seed_status(ok, True)), int(seed_status(ok, False))
        (0, 1)
        >>> int(seed_status(ok | {"roll_rms": jnp.asarray(jnp.nan)}, True))
        2
        >>> int(seed_status(ok | {"bounce_rms": jnp.asarray(6e10)}, True))  # finite, absurd
        3
    """
    vals = jnp.stack([metrics[k] for k in sorted(metrics)])
    finite = jnp.all(jnp.isfinite(vals))
    motion = jnp.stack([metrics[k] for k in sorted(metrics)
                        if k.endswith("_rms") and not k.startswith("tyre_load")])
    wild = jnp.any(jnp.abs(motion) > DIVERGED_RMS)
    status = jnp.where(
        solved,
        jnp.where(finite, jnp.where(wild, STATUS_DIVERGED, STATUS_OK), STATUS_NONFINITE),
        STATUS_SOLVER_FAILED,
    )
    return status.astype(jnp.int32)


CHECKPOINT_BYTES = 1 << 29  # 512 MiB: the most a reverse pass may keep of every step's state


def _adjoint(cfg: SolverConfig, y0, max_steps: int):
    """The reverse-mode adjoint: the user's, else a checkpoint at every step when all of
    them fit in :data:`CHECKPOINT_BYTES` (the reverse pass then recomputes nothing: about
    one forward plus one backward sweep), else diffrax's recursive default."""
    if cfg.adjoint is not None:
        return cfg.adjoint
    per_step = sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(y0))
    if max_steps * per_step <= CHECKPOINT_BYTES:
        return diffrax.RecursiveCheckpointAdjoint(checkpoints=max_steps)
    return diffrax.RecursiveCheckpointAdjoint()


def _road_inputs(t, args):
    """The road heights, their rates and the loads at ``t`` (for :class:`LinearRK4`)."""
    _, vehicle, man, road, _ = args
    return _excitation(vehicle, man, road, t)


def _step_outputs(x, y, y_rate, args):
    """The metric outputs less their reference (for :class:`LinearRK4`)."""
    model, *_, ref = args
    return outputs(model, x[:7], x[7:], y, y_rate) - ref


def _step_contact(x, y, y_rate, args):
    """The contact observation (for :class:`LinearRK4`)."""
    return contact_observation(args[0], x[:7], x[7:], y, y_rate)


def solver_for(cfg: SolverConfig, model, h=None):
    """The configuration's solver made for this solve: Lawson RK4 with the setup's linear
    part, RK4 in propagator form with its linear system and the problem's input and output
    functions; with their per-step constants for fixed steps of ``h`` (None: not fixed).
    The engine builds it inside the compiled solve, from the setup's model, so every matrix
    is data to the program; any other solver as it is. ``args`` of its functions are the
    engine's ``(model, drive(vehicle), trace, roads, o_ref)``.

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import build_model
        >>> model = build_model(hics_jax.load_setup("bs19-his"))
        >>> lawson = solver_for(hics_jax.SolverConfig(method="lawson4"), model, 4e-3)
        >>> lawson.linear_part.shape, lawson.propagators[0].shape
        ((14, 14), (14, 14))
    """
    from ..models import state_space

    solver = cfg.solver
    if isinstance(solver, Lawson4):
        solver = Lawson4(linear_part=state_space(model)[0])
        return solver if h is None else solver.with_step(h)
    if isinstance(solver, LinearRK4):
        solver = LinearRK4(system=linear_system(model), inputs=_road_inputs,
                           outputs=_step_outputs, contact=_step_contact)
        return solver if h is None else solver.with_step(h)
    return solver


def _solve(term, y0, args, st: BatchConfig, duration, model, record=None, dt0=None):
    """One diffrax solve of ``model`` to ``duration`` (data); ``st.duration`` is its static
    horizon, at or above it, which sizes the step budget."""
    cfg = st.solver
    dtype = y0[0].dtype
    if dt0 is not None and not cfg.adaptive and cfg.dt is None:
        # A driver-chosen fixed step: size the loop for it (``max_steps`` also sizes the
        # reverse pass's checkpoints), with the step's concrete value if it has one.
        try:
            max_steps = math.ceil(st.duration / float(dt0) - WHOLE_STEP_SLACK) + 1
        except (TypeError, jax.errors.ConcretizationTypeError):
            max_steps = cfg.max_steps(st.duration)
    else:
        max_steps = cfg.max_steps(st.duration)
    subs = [diffrax.SubSaveAt(t1=True)]
    if st.n_save:
        ts = jnp.linspace(0.0, duration, st.n_save, dtype=dtype)
        subs.append(diffrax.SubSaveAt(ts=ts, fn=record))
    solver = solver_for(cfg, model, None if dt0 is None or cfg.adaptive
                        else jnp.asarray(dt0, dtype))
    if not isinstance(solver, LinearRK4):  # it tracks the contact itself
        solver = _Tracked(solver)
    return diffrax.diffeqsolve(
        term,
        solver,
        t0=jnp.zeros((), dtype),
        t1=jnp.asarray(duration, dtype),
        dt0=jnp.asarray(cfg.first_step if dt0 is None else dt0, dtype),
        y0=y0,
        args=args,
        saveat=diffrax.SaveAt(subs=subs),
        stepsize_controller=cfg.stepsize_controller,
        adjoint=_adjoint(cfg, y0, max_steps),
        max_steps=max_steps,
        throw=False,
    )


def _solve_one(setup: Setup, man: LapTrace, road: Road, st: BatchConfig, duration):
    """Adaptive methods: one solve per seed, so each seed has its own step sizes."""
    model = build_model(setup)
    vehicle = _drive(setup.vehicle)
    x0, ref = initial_state(model, vehicle, man, road)
    args = (model, vehicle, man, road, ref)
    track0 = track_start(observe_contact(jnp.zeros((), x0.dtype), x0, args))
    state0 = (x0, jnp.zeros((2, len(OUTPUTS)), x0.dtype), track0)

    def record(t, state, args):
        model, vehicle, man, road, _ = args
        return _record(t, state[0], model, vehicle, man, road)

    sol = _solve(diffrax.ODETerm(vector_field), state0, args, st, duration, model, record)
    metrics, status = _finish(sol.ys[0][1][-1], ref, sol.ys[0][2][-1], duration,
                              sol.result == diffrax.RESULTS.successful)
    hist = sol.ys[1] if st.n_save else None
    return metrics, status, sol.stats["num_steps"], hist


def _solve_fixed_batch(setup: Setup, man: LapTrace, table: RoadBatch, st: BatchConfig,
                       duration, step=None):
    """Fixed-step methods: one solve whose state holds the whole batch, batch last.

    With a fixed step nothing couples the seeds (there is no error norm), so each seed's
    numbers are those of a solve on its own, and the loop overhead is paid once per batch.
    The batch is the last axis of every state (``x`` is ``(14, B)``, the integrals
    ``(2, 15, B)``), so the dynamics run as ``(7, 7) @ (7, B)`` products and elementwise ops
    over rows of B seeds; all seeds share ``s(t)``, so the road is read from one
    :class:`RoadBatch` slice per wheel axle.
    """
    dtype = man.v.dtype
    model = build_model(setup)
    vehicle = _drive(setup.vehicle)
    x0, ref = initial_batch(model, vehicle, man, table)  # (14, B), (15, B)
    args = (model, vehicle, man, table, ref)
    track0 = track_start(observe_contact(jnp.zeros((), dtype), x0, args))
    state0 = (x0, jnp.zeros((2, len(OUTPUTS), x0.shape[1]), dtype), track0)
    n_seeds = x0.shape[1]

    def record(t, state, args):
        model, vehicle, man, table, _ = args
        return _record(t, state[0], model, vehicle, man, table)

    cfg = st.solver
    if step is not None:
        # The driver's accuracy-chosen step (engine/_accuracy.py), a dynamic argument so
        # every setup and step share one compiled function; still checked for stability.
        dt = jnp.asarray(step, dtype)
        dt = whole_step_traced(dt, duration)
        too_stiff = dt < cfg.dt_min
        if cfg.stability_limit is not None:
            too_stiff |= dt > stability_bound(model, cfg)
    elif cfg.dt is None and cfg.stability_limit is None:
        dt = jnp.asarray(cfg.dt_max, dtype)  # no explicit bound to hold (lawson4)
        too_stiff = jnp.zeros((), bool)
    elif cfg.dt is None:
        dt = stable_step(model, cfg)
        too_stiff = dt < cfg.dt_min  # the step budget is sized for dt_min: flag, don't crawl
        dt = jnp.maximum(dt, jnp.asarray(cfg.dt_min, dt.dtype))
        dt = whole_step_traced(dt, duration)
    else:
        # A step the user fixed beyond the stability bound would give finite but wrong
        # numbers: flag the seeds instead of returning them. Rounded down to whole steps,
        # so that every step has the same length (see whole_step).
        dt = whole_step_traced(jnp.asarray(cfg.dt, dtype), jnp.asarray(duration, dtype))
        if cfg.stability_limit is None:  # a diffrax solver object: its region is not known
            too_stiff = jnp.zeros((), bool)
        else:
            too_stiff = dt > stability_bound(model, cfg)
    sol = _solve(diffrax.ODETerm(vector_field), state0, args, st, duration, model, record,
                 dt0=dt)
    ok = (sol.result == diffrax.RESULTS.successful) & ~too_stiff
    solved = jnp.broadcast_to(ok, (n_seeds,))
    acc = jnp.transpose(sol.ys[0][1][-1], (2, 0, 1))  # (B, 2, 15)
    track = sol.ys[0][2][-1].T  # (B, 24)
    metrics, status = jax.vmap(lambda a, r, tr, ok: _finish(a, r, tr, duration, ok))(
        acc, ref.T, track, solved)
    steps = jnp.broadcast_to(sol.stats["num_steps"], (n_seeds,))
    hist = jnp.transpose(sol.ys[1], (2, 0, 1)) if st.n_save else None  # (B, n_save, 19)
    return metrics, status, steps, hist


class BatchSolution(eqx.Module):
    """What :func:`solve_batch` returns for ``B`` seeds (all arrays, seed axis first).

    Attributes:
        metrics: metric name → ``(B,)``.
        status: ``(B,)`` int32: 0 ok, 1 solver failed (step budget, or a step beyond the
            stability bound), 2 non-finite metrics.
        num_steps: ``(B,)`` solver steps taken.
        histories: ``(B, n_save, 19)`` outputs then road heights, or None.
    """

    metrics: dict[str, Array]
    status: Int[Array, " B"]
    num_steps: Int[Array, " B"]
    histories: Array | None


def solve_batch(
    setup: Setup,
    trace: LapTrace,
    seed_indices: Int[Array, " B"] | None,
    master_seed: Int[Array, ""] | None,
    config: BatchConfig,
    roads: Road | RoadBatch | None = None,
    step: Float[Array, ""] | None = None,
    duration: Float[ArrayLike, ""] | None = None,
) -> BatchSolution:
    """The pure core of the engine: one batch of road seeds, solved, to metric arrays.

    No devices, chunks, progress or Python-side checks: a pure function of its array
    arguments for a fixed ``config``, so it can be wrapped in ``jax.jit``, ``jax.vmap``,
    ``jax.grad`` or ``shard_map`` as a caller needs. :func:`simulate` is the driver over it.
    To build it as the engine builds its own solves (faster to compile and to run on a CPU),
    pass ``compiler_options=compiler_options()`` to ``jax.jit``.

    Args:
        setup: the car, already in the run's dtype.
        trace: the manoeuvre (from ``scenario.trace(vehicle)``), in the run's dtype.
        seed_indices: the seeds' indices; ``(master_seed, index)`` fixes each road.
        master_seed: the study's master seed.
        config: the static configuration (:meth:`BatchConfig.for_trace`).
        roads: the seeds' roads from :func:`make_roads` (same seeds, same config), to share
            one generation between setups; None generates them here.
        step: a fixed step (a traced scalar) for a fixed-step method whose ``dt`` is None,
            instead of the a-priori stable step; seeds are flagged if it is unstable.
        duration: the run's length, s, as data (a traced scalar may serve many runs); at
            most ``config.duration``, which then only bounds the step budget. Default:
            ``config.duration``.

    Example:
        >>> import jax, jax.numpy as jnp, hics_jax
        >>> from hics_jax.engine import BatchConfig, solve_batch
        >>> setup = hics_jax.load_setup("bs19-passive")
        >>> trace = hics_jax.ConstantSpeed(duration=0.5).trace()
        >>> cfg = BatchConfig.for_trace(trace)
        >>> from hics_jax.engine import compiler_options
        >>> run = jax.jit(lambda s, i: solve_batch(s, trace, i, jnp.asarray(0), cfg),
        ...               compiler_options=compiler_options())
        >>> out = run(setup, jnp.arange(3))
        >>> out.metrics["bounce_rms"].shape, out.status.tolist()
        ((3,), [0, 0, 0])
    """
    if roads is None:
        roads = make_roads(seed_indices, master_seed, config, trace.v.dtype)
    if duration is None:
        duration = config.duration
    if config.solver.adaptive:
        one = jax.vmap(lambda road: _solve_one(setup, trace, road, config, duration))
        return BatchSolution(*one(roads))
    return BatchSolution(*_solve_fixed_batch(setup, trace, roads, config, duration, step))


def prepare(setup: Setup, scenario, dtype=None) -> tuple[Setup, LapTrace]:
    """Cast the setup and build the scenario's manoeuvre table in the run's dtype.

    Example:
        >>> import hics_jax, jax.numpy as jnp
        >>> from hics_jax.engine import prepare
        >>> setup, trace = prepare(hics_jax.load_setup("bs19-his"),
        ...                        hics_jax.ConstantSpeed(duration=2.0), jnp.float32)
        >>> setup.suspension.k_b.dtype, trace.v.dtype, trace.lap_time, trace.distance
        (dtype('float32'), dtype('float32'), 2.0, 50.0)
    """
    dtype = run_dtype(dtype)
    setup = setup.astype(dtype)
    if not isinstance(scenario, ConstantSpeed | Lap):
        raise InputError(f"scenario: expected ConstantSpeed or Lap, got {type(scenario).__name__}")
    return setup, trace_astype(scenario.trace(setup.vehicle), dtype)
