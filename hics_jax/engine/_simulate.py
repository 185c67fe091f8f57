"""The engine: diffrax solves of either model, vmapped over road seeds, chunked and sharded.

``simulate(setup, scenario, seeds)`` is the one entry point. Per seed it builds the ISO 8608
road from ``(master_seed, seed_index)``, starts from static equilibrium under the loads and
the road at ``t = 0``, integrates the 14 states plus the metric integrals, and returns the
metrics and the solver status. Everything is pure, so ``jax.grad`` of a scalar of the
metrics with respect to the setup works.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from functools import lru_cache

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._concrete import concrete_float
from .._errors import InputError
from .._precision import run_dtype
from .._setup import Setup
from .._xla import filter_jit
from ..inputs import (
    LapTrace,
    Road,
    RoadBatch,
    iso8608_road,
    pad_road,
    pad_trace,
    road_batch,
)
from ..inputs._events import RoadEvent, check_road_inputs, compose_road
from ..inputs._profile import RoadProfile, load_profile
from ..inputs._road import AMPLITUDES, ISO_BAND
from ..inputs._scenario import ConstantSpeed, Lap, trace_astype
from ..models import acceleration, build_model, static_equilibrium
from ._accuracy import (
    INTEGRALS,
    PILOT_SEEDS,
    WHOLE_STEP_SLACK,
    StepChoice,
    _pilot_bar,
    check_seeds,
    choose_step,
    coarser_check,
    pilot_seeds,
    pilot_start,
    seed_exposure,
    seed_ladder,
    seeds_to_check,
    whole_step_traced,
)
from ._batching import in_lockstep
from ._excitation import drive as _drive
from ._excitation import excitation as _excitation
from ._lawson import Lawson4
from ._linear_rk4 import LinearRK4, is_exactly_linear
from ._mappings import release_if_crowded
from ._metrics import (
    OUTPUTS,
    contact_observation,
    finalize,
    finalize_tracking,
    outputs,
    track_start,
    track_step,
)
from ._results import Results
from ._shapes import bucket, duration_bucket
from ._solver import SolverConfig
from ._stability import setup_stability_bound, stability_bound, stable_step

STATUS_OK = 0
STATUS_SOLVER_FAILED = 1
STATUS_NONFINITE = 2
STATUS_DIVERGED = 3
# A response no car survives: body or wheel motion of more than a metre (or a radian) RMS.
# A fixed step beyond a stiff stop's stability, say, can blow up yet stay finite; such a seed
# is flagged like a non-finite one instead of entering the aggregates.
DIVERGED_RMS = 1.0


@dataclass(frozen=True)
class RoadSpec:
    """The random road every seed draws from.

    Attributes:
        iso_class: ISO 8608 class ``"A"`` … ``"H"`` (the paper: A).
        level: ``"upper"`` (Eq. 32) or ``"geometric_mean"`` of the class.
        amplitudes: ``"fixed"`` (Eq. 32's amplitudes, random phases) or ``"rayleigh"``
            (circular Gaussian coefficients: the same mean PSD, a realistic spread between
            seeds; docs/inputs.md).
        band: spatial-frequency band, cycles/m.
        dx: road grid step, m.
        track_width: None for independent tracks (the paper), or a width for coherent ones.
        margin: road length beyond the distance driven, m. It must exceed the wheelbase (the
            front wheels run that far ahead); it is a fixed number, not the wheelbase plus a
            margin, so that the road of a seed is the same whether or not the setup is being
            differentiated (a traced wheelbase has no value to size an array with).
        file: a measured profile CSV (columns ``s, left, right``, m) to drive over instead of
            the random road; loaded into ``profile`` on construction (docs/inputs.md).
        detrend: remove the profile's linear trend as well as its mean.
        profile: a :class:`~hics_jax.inputs.RoadProfile` (hashable by content); every seed
            drives the same profile.
        events: discrete :class:`~hics_jax.inputs.RoadEvent` s added to the road. With
            ``iso_class=None`` and no profile they are alone on a flat road.

    Example:
        >>> import hics_jax
        >>> rough = hics_jax.RoadSpec(iso_class="C")
        >>> res = hics_jax.simulate(hics_jax.load_setup("bs19-passive"),
        ...                         hics_jax.ConstantSpeed(duration=1.0), seeds=2, road=rough)
        >>> smooth = hics_jax.simulate(hics_jax.load_setup("bs19-passive"),
        ...                            hics_jax.ConstantSpeed(duration=1.0), seeds=2)
        >>> # class C is 4x the height of class A
        >>> bool((res.metrics["bounce_std"] > 3 * smooth.metrics["bounce_std"]).all())
        True
    """

    iso_class: str | None = "A"
    level: str = "upper"
    amplitudes: str = "fixed"
    band: tuple[float, float] = ISO_BAND
    dx: float = 0.05
    track_width: float | None = None
    margin: float = 10.0
    # The path is not part of the key: the profile's content digest is.
    file: str | None = field(default=None, compare=False)
    detrend: bool = False
    profile: RoadProfile | None = None
    events: tuple[RoadEvent, ...] = ()

    def __post_init__(self):
        # Load outside jit, once: the spec keeps the hashable profile, never raw arrays.
        object.__setattr__(self, "events", tuple(self.events))
        if self.amplitudes not in AMPLITUDES:
            raise InputError(
                f"road amplitudes: expected 'fixed' or 'rayleigh', got {self.amplitudes!r}")
        if self.file is not None and self.profile is None:
            object.__setattr__(self, "profile", load_profile(self.file, detrend=self.detrend))


@dataclass(frozen=True)
class BatchConfig:
    """The static part of a batch solve: everything that fixes the compiled shapes.

    Separate from the dynamic inputs (setup, trace, seeds) so that one compiled function
    serves every setup of the same model and every seed chunk; build it from a concrete trace
    with :meth:`for_trace`.

    Attributes:
        road: the road spec every seed draws from.
        solver: the integration method.
        road_length: length of each seed's road, m (distance driven plus ``road.margin``).
        duration: the run's length, s.
        n_save: number of uniform time samples of the outputs to keep (0: none).

    Example:
        >>> import hics_jax
        >>> from hics_jax.engine import BatchConfig
        >>> cfg = BatchConfig.for_trace(hics_jax.ConstantSpeed(duration=2.0).trace())
        >>> cfg.duration, cfg.road_length  # 50 m driven plus the 10 m margin
        (2.0, 60.0)
    """

    road: RoadSpec
    solver: SolverConfig
    road_length: float
    duration: float
    n_save: int = 0

    @classmethod
    def for_trace(
        cls,
        trace: LapTrace,
        road: RoadSpec | None = None,
        solver: SolverConfig | None = None,
        n_save: int = 0,
    ) -> BatchConfig:
        """The configuration for a run of ``trace`` (its arrays must be concrete)."""
        road = RoadSpec() if road is None else road
        return cls(
            road=road,
            solver=SolverConfig() if solver is None else solver,
            road_length=float(trace.distance) + road.margin,
            duration=float(trace.lap_time),
            n_save=int(n_save),
        )


_Static = BatchConfig  # the benchmarks' name for it


# The vector field and the contact observation are each traced once per program and reused
# by every stage, the initial state and the saved outputs (4-13 calls a step function):
# XLA inlines a nested jit, so the compiled program is the same, and tracing a solve takes
# about half as long (a gradient's, a third).
@eqx.filter_jit
def _vector_field(t, state, args):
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
def _observe(t, x, args):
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
        track = track_step(y0[2], _observe(t1, y1[0], args), t1 - t0)
        return (y1[0], y1[1], track), err, dense, state, result

    def func(self, terms, t0, y0, args):
        return self.solver.func(terms, t0, y0, args)


def _make_road(seed_index, master_seed, st: BatchConfig, dtype):
    if st.road.profile is not None or st.road.events or st.road.iso_class is None:
        return compose_road(st.road, seed_index, master_seed, st.road_length, dtype)
    # Draw the phases at the default precision whatever the run's dtype, so a float32 run
    # drives over the same road as a float64 one (random bits depend on the dtype drawn).
    road = iso8608_road(
        seed_index,
        length=st.road_length,
        iso_class=st.road.iso_class,
        dx=st.road.dx,
        master_seed=master_seed,
        band=st.road.band,
        level=st.road.level,
        track_width=st.road.track_width,
        amplitudes=st.road.amplitudes,
    )
    return jax.tree_util.tree_map(lambda a: a.astype(dtype), road)


def make_roads(
    seed_indices: Int[Array, " B"], master_seed: Int[Array, ""], config: BatchConfig, dtype=None
) -> Road | RoadBatch:
    """The roads of a batch of seeds, in the layout :func:`solve_batch` takes as ``roads``.

    A pure function of the seeds and the road part of ``config`` (the spec and the road
    length), not of the setup: generate once, then solve every setup that drives the same
    seeds over the same batch. A fixed-step method gets the node-major :class:`RoadBatch`
    (every seed read at one ``s``), an adaptive one the vmapped :class:`Road` (seed first).

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.engine import BatchConfig, make_roads
        >>> cfg = BatchConfig.for_trace(hics_jax.ConstantSpeed(duration=1.0).trace())
        >>> # 35 m: 720 nodes, padded to the next power of two (engine/_shapes.py)
        >>> make_roads(jnp.arange(3), jnp.asarray(0), cfg).nodes.shape
        (1025, 4, 3)
    """
    dtype = run_dtype(dtype)
    n = seed_indices.shape[0]

    def at_once(idx):
        roads = jax.vmap(lambda i: _make_road(i, master_seed, config, dtype))(idx)
        # padded to the ladder's size, so that roads of nearby lengths (another speed or
        # duration) share one compiled solve: it never reads past a road's own end
        n_nodes = bucket(roads.n_points)
        return pad_road(roads, n_nodes) if config.solver.adaptive else road_batch(roads, n_nodes)

    if config.solver.adaptive:
        return at_once(seed_indices)
    one = jax.eval_shape(lambda: at_once(seed_indices[:1]))
    if _road_group(n, one.nodes.size * dtype.itemsize) == n:
        return at_once(seed_indices)
    # Many seeds: generated a group at a time into one table (see make_roads_into), so that
    # the temporaries are a group's, not the whole batch's.
    table = RoadBatch(jnp.zeros((*one.nodes.shape[:-1], n), one.nodes.dtype), one.dx, one.s0)
    return make_roads_into(table, seed_indices, master_seed, config, dtype)


# The road table of one group of seeds, generated at a time: the generator's temporaries
# are about three times the table at the generator's precision (the paper's 610 m road in
# float64: 0.4 MB of nodes and 1 MB of temporaries a seed, so groups of 16), and so stay
# below glibc's 32 MB mmap threshold and are reused from the heap, instead of arriving as
# fresh pages, each faulted in and zeroed by the kernel, at every chunk.
ROAD_GROUP_BYTES = 8 * 2**20


def _road_group(n: int, bytes_per_seed: int) -> int:
    """Seeds per group for ``n`` roads of ``bytes_per_seed`` of table each: all ``n`` where
    they fit in :data:`ROAD_GROUP_BYTES`, else the largest divisor of ``n`` that does."""
    cap = max(1, ROAD_GROUP_BYTES // max(int(bytes_per_seed), 1))
    if n <= cap:
        return n
    return next(d for d in range(cap, 0, -1) if n % d == 0)


def make_roads_into(
    table: RoadBatch, seed_indices: Int[Array, " B"], master_seed: Int[Array, ""],
    config: BatchConfig, dtype=None,
) -> RoadBatch:
    """:func:`make_roads`'s :class:`RoadBatch` for a fixed-step method, written into ``table``.

    The same numbers, generated a group of seeds at a time (:data:`ROAD_GROUP_BYTES` of
    table a group) into ``table``'s nodes, whatever values they held before (only the shape
    counts). Under ``jax.jit(..., donate_argnums=0)`` the new roads
    take the old table's memory: the driver hands each chunk the last chunk's table, so a
    run of many chunks neither allocates a table nor faults in fresh pages per chunk
    (the paper's road, 128 seeds on one CPU device: 1.05 → 0.57 ms a seed, bitwise equal).

    Example:
        >>> import jax, jax.numpy as jnp, hics_jax
        >>> from hics_jax.engine import BatchConfig, make_roads, make_roads_into
        >>> cfg = BatchConfig.for_trace(hics_jax.ConstantSpeed(duration=1.0).trace())
        >>> ms = jnp.asarray(0)
        >>> write = jax.jit(make_roads_into, donate_argnums=0, static_argnums=3)
        >>> table = make_roads(jnp.arange(8), ms, cfg)
        >>> table = write(table, jnp.arange(8, 16), ms, cfg)  # seeds 8-15, in seeds 0-7's memory
        >>> bool(jnp.all(table.nodes == make_roads(jnp.arange(8, 16), ms, cfg).nodes))
        True
    """
    n = seed_indices.shape[0]
    dtype = run_dtype(dtype)  # the generator's precision; the table stores float32
    g = _road_group(n, table.nodes.size // n * dtype.itemsize)

    def group(k, nodes):
        part = make_roads(jax.lax.dynamic_slice_in_dim(seed_indices, k * g, g), master_seed,
                          config, dtype)
        return jax.lax.dynamic_update_slice_in_dim(nodes, part.nodes, k * g, axis=2)

    nodes = jax.lax.fori_loop(0, n // g, group, table.nodes)
    return RoadBatch(nodes, table.dx, table.s0)


def _initial_batch(model, vehicle, man, table: RoadBatch):
    """:func:`_initial` for every seed of a :class:`RoadBatch`, batch last."""
    dtype = man.v.dtype
    y0, y0_rate, loads0 = _excitation(vehicle, man, table, jnp.zeros((), dtype))
    q0 = jax.vmap(lambda y: static_equilibrium(model, y, loads0), in_axes=1, out_axes=1)(y0)
    qd0 = jnp.zeros_like(q0)
    return jnp.concatenate([q0, qd0]), outputs(model, q0, qd0, y0, y0_rate)


def _initial(model, vehicle, man, road):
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


def _solve(term, y0, args, st: BatchConfig, duration, record=None, dt0=None):
    """One diffrax solve to ``duration`` (data); ``st.duration`` is its static horizon, at
    or above it, which sizes the step budget."""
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
    solver = cfg.solver()
    if isinstance(solver, Lawson4) and dt0 is not None and not cfg.adaptive:
        solver = solver.with_propagators(args, jnp.asarray(dt0, dtype))
    if isinstance(solver, LinearRK4):  # it tracks the contact itself
        if dt0 is not None and not cfg.adaptive:
            solver = solver.with_maps(args, jnp.asarray(dt0, dtype))
    else:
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
        stepsize_controller=cfg.step_controller(),
        adjoint=_adjoint(cfg, y0, max_steps),
        max_steps=max_steps,
        throw=False,
    )


def _solve_one(setup: Setup, man: LapTrace, road: Road, st: BatchConfig, duration):
    """Adaptive methods: one solve per seed, so each seed has its own step sizes."""
    model = build_model(setup)
    vehicle = _drive(setup.vehicle)
    x0, ref = _initial(model, vehicle, man, road)
    args = (model, vehicle, man, road, ref)
    track0 = track_start(_observe(jnp.zeros((), x0.dtype), x0, args))
    state0 = (x0, jnp.zeros((2, len(OUTPUTS)), x0.dtype), track0)

    def record(t, state, args):
        model, vehicle, man, road, _ = args
        return _record(t, state[0], model, vehicle, man, road)

    sol = _solve(diffrax.ODETerm(_vector_field), state0, args, st, duration, record)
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
    x0, ref = _initial_batch(model, vehicle, man, table)  # (14, B), (15, B)
    args = (model, vehicle, man, table, ref)
    track0 = track_start(_observe(jnp.zeros((), dtype), x0, args))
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
    sol = _solve(diffrax.ODETerm(_vector_field), state0, args, st, duration, record, dt0=dt)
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


def _road_specs(st: BatchConfig):
    """How a chunk's roads are split over devices: along their seed axis."""
    from jax.sharding import PartitionSpec

    if st.solver.adaptive:  # Road, seed first
        return PartitionSpec("seeds")
    return PartitionSpec(None, None, "seeds")  # RoadBatch nodes (N1, 4, B)


def _sharded(core, n_devices, in_specs, out_specs):
    from jax.sharding import Mesh

    mesh = Mesh(np.asarray(jax.local_devices()[:n_devices]), ("seeds",))
    # Each device runs its own while-loop over its seeds: no per-step synchronisation.
    return jax.shard_map(core, mesh=mesh, in_specs=in_specs, out_specs=out_specs,
                         check_vma=False)


def _compiled(st: BatchConfig, n_devices: int):
    """The chunk function for ``st``: ``(setup, trace, roads, step) -> BatchSolution``.

    It takes the chunk's roads from :func:`_compiled_roads`, so setups on the same seeds
    share one generation. Every number is data to the program it runs: the setup, the step,
    the roads, the trace and the duration. Its key (:func:`solve_key`) keeps only what fixes
    the program: the solver, ``n_save``, and the duration rounded up to a power of two
    (engine/_shapes.py), which bounds the step budget. The trace is padded to a power of two
    as the roads are (:func:`make_roads`), so another speed, duration, road class or profile
    within a factor of two of the length compiles no solve.
    """
    fn = _compiled_solve(solve_key(st), n_devices)
    duration = float(st.duration)

    def run(setup, man, roads, step):
        man = pad_trace(man, bucket(man.n_points))
        return fn(setup, man, roads, step, jnp.asarray(duration, man.v.dtype))

    return run


_ANY_ROAD = RoadSpec()  # stands in for every road spec in the solve's key


def solve_key(st: BatchConfig) -> BatchConfig:
    """The part of a configuration that fixes a compiled solve's program: the road spec and
    length are the roads' (an argument), the duration is data below its rung.

    Example:
        >>> import hics_jax
        >>> from hics_jax.engine import BatchConfig
        >>> a = BatchConfig.for_trace(hics_jax.ConstantSpeed(speed=25.0, duration=24.0).trace())
        >>> b = BatchConfig.for_trace(hics_jax.ConstantSpeed(speed=20.0, duration=23.0).trace())
        >>> solve_key(a) == solve_key(b), solve_key(a).duration
        (True, 32.0)
    """
    return dataclasses.replace(st, road=_ANY_ROAD, road_length=0.0,
                               duration=duration_bucket(st.duration))


@lru_cache(maxsize=32)
def _compiled_solve(st: BatchConfig, n_devices: int):

    def solve_chunk(setup, man, roads, step, duration):
        return solve_batch(setup, man, None, None, st, roads=roads, step=step,
                           duration=duration)

    if n_devices <= 1:
        return filter_jit(solve_chunk)
    from jax.sharding import PartitionSpec

    rep, shard = PartitionSpec(), PartitionSpec("seeds")
    return filter_jit(
        _sharded(solve_chunk, n_devices, (rep, rep, _road_specs(st), rep, rep), shard))


@lru_cache(maxsize=32)
def _compiled_setups(st: BatchConfig, n_devices: int):
    """:func:`_compiled_solve` over a leading axis of setups: ``S`` setups of one model
    structure, their traces, steps and durations stacked, on one chunk of roads: ``S x B``
    lanes in one program. Each lane's numbers are those of its setup's own run (the same
    operations, batched); lanes whose run ends earlier (a shorter lap, a larger step) idle
    in the batched loop until the last one ends."""

    def solve_chunk(setup, man, roads, step, duration):
        return solve_batch(setup, man, None, None, st, roads=roads, step=step,
                           duration=duration)

    many = eqx.filter_vmap(solve_chunk, in_axes=(0, 0, None, 0, 0))
    if n_devices <= 1:
        return filter_jit(many)
    from jax.sharding import PartitionSpec

    rep = PartitionSpec()
    return filter_jit(_sharded(many, n_devices, (rep, rep, _road_specs(st), rep, rep),
                               PartitionSpec(None, "seeds")))


MAX_SETUP_LANES = 32  # setups in one batched call: beyond, the per-step overhead is paid


def setup_lanes(n_setups: int) -> int:
    """Setups a batched call takes, for a run of ``n_setups``: a power of two (so that runs
    of a few more or fewer setups share the compiled program), at most
    :data:`MAX_SETUP_LANES`.

    Example:
        >>> [setup_lanes(n) for n in (2, 3, 20, 100)]
        [2, 4, 32, 32]
    """
    return min(1 << (max(n_setups, 1) - 1).bit_length(), MAX_SETUP_LANES)


def _stack(trees):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def _setups_key(job):
    """Jobs with equal keys run as one batch of setups (:func:`_compiled_setups`): one model
    structure and solve program, the same roads, traces of one padded shape; a fixed-step
    method (an adaptive one solves each seed on its own steps already)."""
    setup, man, cfg, step = job
    if cfg.solver.adaptive:
        return None
    man = pad_trace(man, bucket(man.n_points))
    leaves, tree = jax.tree_util.tree_flatten((setup, man))
    shapes = tuple((jnp.shape(x), jnp.result_type(x)) for x in leaves)
    return (solve_key(cfg), _road_key(cfg), step is None, tree, shapes)


def _solve_jobs(jobs, roads, n_dev: int, lanes: int) -> list:
    """Every job on one chunk's roads: jobs of one :func:`_setups_key` in batched calls of
    ``lanes`` setups each, the last padded with repeats (one compiled shape however many
    setups a round or a group has), a job alone in its own run's program."""
    groups: dict = {}
    for j, job in enumerate(jobs):
        key = _setups_key(job)
        key = ("alone", j) if key is None else (*key, id(roads[j]))
        groups.setdefault(key, []).append(j)
    outs = [None] * len(jobs)
    for key, members in groups.items():
        if key[0] == "alone" or len(members) == 1 or lanes == 1:
            for j in members:
                setup, man, cfg, step = jobs[j]
                outs[j] = _compiled(cfg, n_dev)(
                    setup, man, roads[j], None if step is None else jnp.asarray(step, man.v.dtype))
            continue
        for start in range(0, len(members), lanes):
            part = members[start:start + lanes]
            batch = [jobs[j] for j in part]
            batch += [batch[-1]] * (lanes - len(batch))
            cfg = batch[0][2]
            dtype = batch[0][1].v.dtype
            setups = _stack([b[0] for b in batch])
            traces = _stack([pad_trace(b[1], bucket(b[1].n_points)) for b in batch])
            steps = None if batch[0][3] is None else jnp.asarray([b[3] for b in batch], dtype)
            durations = jnp.asarray([b[2].duration for b in batch], dtype)
            out = _compiled_setups(solve_key(cfg), n_dev)(setups, traces, roads[part[0]], steps,
                                                          durations)
            if n_dev > 1:  # split on the host: slicing sharded arrays is a collective program
                out = jax.device_get(out)
            for i, j in enumerate(part):
                outs[j] = jax.tree_util.tree_map(lambda a, i=i: a[i], out)
    return outs


def _jit_roads(generate, st: BatchConfig, n_devices: int, in_specs, **jit_kwargs):
    """``jax.jit`` of a road generator, its seeds split over ``n_devices`` (shard_map).

    Plain jax.jit, XLA's default emitters: unlike the solves, the road generator (FFTs and
    a memory-bound layout change) runs 15% faster with them than with the classic ones
    (2048 paper-case roads over 2 devices: 1.01 against 1.17 s).
    """
    if n_devices <= 1:
        return jax.jit(generate, **jit_kwargs)
    return jax.jit(_sharded(generate, n_devices, in_specs, _road_specs(st)), **jit_kwargs)


@lru_cache(maxsize=32)
def _compiled_roads(st: BatchConfig, n_devices: int, dtype):
    """One jitted road generator per road spec, road length and layout; keyed on nothing
    else, so that every setup and solver of one layout share it."""
    from jax.sharding import PartitionSpec

    def generate_roads(idx, ms):
        return make_roads(idx, ms, st, dtype)

    return _jit_roads(generate_roads, st, n_devices, (PartitionSpec("seeds"), PartitionSpec()))


@lru_cache(maxsize=32)
def _compiled_roads_into(st: BatchConfig, n_devices: int, dtype):
    """:func:`_compiled_roads` for the next chunk of a fixed-step run, written into the
    last chunk's table, which it takes over (donated): see :func:`make_roads_into`."""
    from jax.sharding import PartitionSpec

    def generate_into(table, idx, ms):
        return make_roads_into(table, idx, ms, st, dtype)

    specs = (_road_specs(st), PartitionSpec("seeds"), PartitionSpec())
    return _jit_roads(generate_into, st, n_devices, specs, donate_argnums=0)


def _road_key(st: BatchConfig) -> BatchConfig:
    """The part of a configuration the roads depend on (the rest set to fixed values)."""
    layout = SolverConfig(method="tsit5" if st.solver.adaptive else "rk4")
    return BatchConfig(road=st.road, solver=layout, road_length=st.road_length, duration=0.0)


def _is_traced(tree) -> bool:
    """Whether a transformation (grad, jit, vmap) is tracing through ``tree``.

    The driver's only use of it: reverse mode through diffrax's checkpointed loop inside
    ``shard_map`` is not supported by equinox, so a traced setup runs on one device, and
    per-seed warnings wait for concrete values.
    """
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def _anonymous(setup: Setup, trace: LapTrace) -> tuple[Setup, LapTrace]:
    """The setup and trace without their names, which are static and would key the jit.

    Two setups equal but for their name then share one compiled function (a sweep over TOML
    variants of one model compiles once).
    """
    return setup.nameless(), trace.nameless()


def _seed_array(seeds) -> np.ndarray:
    if isinstance(seeds, bool):
        raise InputError(f"seeds: expected a count or an array of indices, got {seeds!r}")
    if isinstance(seeds, int | np.integer):
        if seeds < 1:
            raise InputError(f"seeds: must be >= 1, got {seeds}")
        return np.arange(int(seeds), dtype=np.int64)
    arr = np.asarray(seeds)
    if arr.ndim != 1 or arr.size == 0 or not np.issubdtype(arr.dtype, np.integer):
        raise InputError("seeds: expected a count or a 1-D array of integer seed indices")
    if np.any(arr < 0):
        raise InputError("seeds: seed indices must be >= 0")
    return arr.astype(np.int64)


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


def simulate(
    setup: Setup,
    scenario: ConstantSpeed | Lap | None = None,
    seeds: int | Int[Array, " S"] | np.ndarray = 20,
    *,
    master_seed: int = 0,
    road: RoadSpec | None = None,
    solver: SolverConfig | None = None,
    chunk_size: int = 256,
    dtype=None,
    n_save: int = 0,
    devices: int | None = None,
    progress: bool | None = None,
) -> Results:
    """Monte Carlo over road seeds: one diffrax solve per seed, vmapped and chunked.

    Args:
        setup: the car (from :func:`hics_jax.load_setup`).
        scenario: :class:`ConstantSpeed` (default, 25 m/s for 24 s) or :class:`Lap`.
        seeds: a count N (indices 0 … N-1) or an array of seed indices.
        master_seed: the study's master seed; ``(master_seed, seed_index)`` fixes a road.
        road: the road spec (ISO class A by default).
        solver: the integration method and tolerances (see docs/solver.md).
        chunk_size: seeds per compiled batch; bounds memory. Per-seed results do not depend
            on it.
        dtype: ``jnp.float64`` (default) or ``jnp.float32``.
        n_save: if > 0, also return each seed's outputs and road heights at ``n_save``
            uniform times (for plots); otherwise no time history is kept.
        devices: how many local devices to shard seeds over (default: all). A run of at
            most 4 seeds, and the step pilot, use one (more only add waiting there).
        progress: show a tqdm bar on stderr (default: when there are more than 3 chunks).

    Returns:
        :class:`Results` with ``.metrics[name]`` of shape ``(n_seeds,)`` and ``.status``.

    Example:
        >>> import hics_jax
        >>> res = hics_jax.simulate(hics_jax.load_setup("bs19-passive"),
        ...                         hics_jax.ConstantSpeed(duration=1.0), seeds=2)
        >>> res.metrics["bounce_rms"].shape, bool(res.ok.all())
        ((2,), True)
    """
    return _simulate_many([setup], scenario, seeds, master_seed=master_seed, road=road,
                          solver=solver, chunk_size=chunk_size, dtype=dtype, n_save=n_save,
                          devices=devices, progress=progress)[0]


def simulate_setups(
    setups,
    scenario: ConstantSpeed | Lap | None = None,
    seeds: int | Int[Array, " S"] | np.ndarray = 20,
    *,
    batch_setups: bool | None = None,
    **kwargs,
) -> list[Results]:
    """:func:`simulate` for several setups on the same seeds, generating each road once.

    The roads depend on the seeds, the road spec and the distance driven, never on the
    setup: every chunk's roads are generated once and solved by every setup that drives them
    (the setups of one distance share them; a :class:`Lap` that drives another distance for
    another vehicle gets its own).

    With ``batch_setups``, setups of one model structure also run as one batch: their step
    pilots in lockstep, each round of their ladders one solve over setups x 4 seeds, and
    each chunk one solve over setups x seeds (up to 32 setups a call). Each setup's numbers
    are then those of its own run to rounding (1e-15 relative on the RMS metrics; a kink
    can carry a rounding further, 1e-11 seen in a lap's ``tyre_load_*_min``); without it,
    bitwise. The default batches on an accelerator, where a step's cost is its launches,
    and not on a CPU, where a lane costs about as much batched as not (docs/solver.md).

    Args:
        setups: the setups (any mix of models).
        scenario, seeds: as for :func:`simulate`.
        batch_setups: run setups of one structure as one batch (``None``: on a GPU or TPU).
        **kwargs: the keyword arguments of :func:`simulate`.

    Returns:
        One :class:`Results` per setup, in order.

    Example:
        >>> import numpy as np, hics_jax
        >>> from hics_jax.engine import simulate_setups
        >>> p, his = hics_jax.load_setup("bs19-passive"), hics_jax.load_setup("bs19-his")
        >>> sc = hics_jax.ConstantSpeed(duration=0.5)
        >>> rp, rh = simulate_setups([p, his], sc, seeds=2)
        >>> alone = hics_jax.simulate(his, sc, 2)
        >>> bool(np.all(rh.metrics["roll_rms"] == alone.metrics["roll_rms"]))
        True
    """
    return _simulate_many(list(setups), scenario, seeds, batch_setups=batch_setups, **kwargs)


def _simulate_many(setups, scenario, seeds, *, master_seed=0, road=None, solver=None,
                   chunk_size=256, dtype=None, n_save=0, devices=None, progress=None,
                   batch_setups=False):
    scenario = ConstantSpeed() if scenario is None else scenario
    road = RoadSpec() if road is None else road
    solver = SolverConfig() if solver is None else solver
    idx = _seed_array(seeds)
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise InputError(f"chunk_size: must be a positive integer, got {chunk_size!r}")
    if not setups:
        raise InputError("setups: expected at least one setup")
    runs = []
    for setup in setups:
        setup_c, man = prepare(setup, scenario, dtype)
        wheelbase = concrete_float(setup_c.vehicle.wheelbase, "road margin (vehicle wheelbase)")
        if not wheelbase < road.margin:
            raise InputError(
                f"road margin: {road.margin} m must exceed the wheelbase {wheelbase} m")
        check_road_inputs(road, float(man.distance), wheelbase)
        cfg = BatchConfig.for_trace(man, road, solver, n_save)
        runs.append((setup, setup_c, man, cfg))
    traced = any(_is_traced(r[1]) for r in runs)
    if not traced:  # a long study's compiled programs must stay under the mapping limit
        release_if_crowded()
    n_dev = _device_count(devices, traced, len(idx))
    chunk = max(n_dev, (min(chunk_size, len(idx)) + n_dev - 1) // n_dev * n_dev)
    pilot_chunk = chunk if n_dev == 1 else None  # the shape of the pilot's batch
    together = _batches_setups(batch_setups) and len(runs) > 1
    piloted = {} if traced else _pilot_together(runs, master_seed, pilot_chunk, progress,
                                                scenario.name, together)
    jobs, choices = [], []
    for i, (setup, setup_c, man, cfg) in enumerate(runs):
        anon = _anonymous(setup_c, man)
        _check_linear(setup_c, cfg.solver)
        if traced:  # no values to run a pilot on: the a-priori rule, inside the trace
            if cfg.solver.method == "auto" and is_exactly_linear(_structure(setup_c)):
                # linearity is structural, so it is known under a trace too (stiffness is
                # not; the a-priori rule keeps either method stable, with RK4's region)
                cfg = dataclasses.replace(
                    cfg, solver=dataclasses.replace(cfg.solver, method="linear-rk4"))
            choice = StepChoice(None, None, "fixed" if cfg.solver.dt else (
                "adaptive" if cfg.solver.adaptive else "a-priori"), cfg.solver.metric_tol)
        else:
            cfg, choice = piloted[i]
        jobs.append((*anon, *_job_step(cfg, choice)))
        choices.append(choice)
        runs[i] = (setup, setup_c, man, cfg)
    if any(job[-1] is not None for job in jobs):
        # A run of fewer seeds than the pilot's batch (so on one device, as the pilot), at a
        # run-time step (the pilot's or a fixed one), is padded up to it, so that it reuses
        # the pilot's compiled function instead of compiling its own shape: seconds saved,
        # for a few padded seeds' milliseconds.
        chunk = max(chunk, PILOT_SEEDS)
    label = setups[0].name if len(setups) == 1 else f"{len(setups)} setups"
    outs = _run_chunks(jobs, idx, master_seed, n_dev, chunk, progress, together,
                       f"{label} {scenario.name}")
    results = []
    for j, ((setup, setup_c, man, cfg), choice) in enumerate(zip(runs, choices, strict=True)):
        step_info = choice.as_json()
        if choice.rule == "pilot":
            outs[j], found = _checked_seeds(
                jobs[j], outs[j], choice, setup_c, idx, master_seed, n_dev, chunk,
                pilot_chunk, progress, f"{setup.name} {scenario.name}")
            step_info.update(found)
        out = outs[j]
        res = Results(
            setup_name=setup.name,
            model=setup.model,
            scenario=scenario.describe(),
            seeds=idx,
            master_seed=int(master_seed),
            metrics=out.metrics,
            status=out.status,
            num_steps=out.num_steps,
            histories=out.histories,
            history_times=np.linspace(0.0, cfg.duration, n_save) if n_save else None,
            dtype=str(jnp.dtype(man.v.dtype)),
            solver=cfg.solver.name,
            step=step_info,
        )
        if not traced:
            _warn_failures(res)
            _warn_unmet_tolerance(res)
            _warn_unconverged_seeds(res)
        results.append(res)
    return results


def _batches_setups(batch_setups: bool | None) -> bool:
    """Whether several setups run as one batch (``None``: on an accelerator, not on a CPU).

    On a CPU a lane costs about the same batched or not: 20 HIS setups of 4 seeds on the
    lap's pilot ladder, batched, ran 1.2x as fast as one after another, and the passive
    car's RK4 batched ran 0.6x as fast, while each batch size compiles a program of its own
    (docs/solver.md). A GPU's per-step cost is its launches, which batching pays once.
    """
    if batch_setups is None:
        return jax.default_backend() != "cpu"
    return bool(batch_setups)


def _pilot_together(runs, master_seed, pilot_chunk, progress, scenario_name,
                    together: bool) -> dict:
    """Every run's resolved configuration and step choice: one after another, or (with
    ``together``) the pilots of all setups in lockstep (engine/_batching.py), each round of
    their ladders one batched solve."""
    def task(i):
        setup, setup_c, man, cfg = runs[i]

        def choose(solve):
            requested = cfg.solver
            resolved = dataclasses.replace(cfg, solver=resolve_method(setup_c, requested))
            _check_forced_step(setup_c, resolved.solver)
            compiled = _compiled
            if solve is not None:
                def compiled(c, n_dev):
                    return lambda su, tr, roads, step: solve((su, tr, c, step, roads, n_dev))
            # The pilot on one device: split over two, its 4 seeds only wait on each other
            # (the HIS lap's pilot, median of 3: 17 s on one CPU device, 19 s on two, which
            # take both cores), and its step cannot depend on the device count. A one-device
            # run shares the pilot's compiled function, as its chunk is the pilot's shape.
            return _confirmed_choice(setup_c, _anonymous(setup_c, man), resolved, requested,
                                     master_seed, pilot_chunk,
                                     progress if solve is None else False,
                                     f"{setup.name} {scenario_name}", compiled=compiled,
                                     compiled_roads=roads_of)
        return choose

    memo: dict = {}

    def roads_of(key, n_dev, dtype):
        gen = _compiled_roads(key, n_dev, dtype)

        def make(seeds, ms):  # one array per distinct input, so pilots share a batch
            k = (key, n_dev, dtype, np.asarray(seeds).tobytes(), int(ms))
            if k not in memo:
                memo[k] = gen(seeds, ms)
            return memo[k]
        return make

    if not together:
        return {i: task(i)(None) for i in range(len(runs))}

    def solve_all(reqs):
        outs = [None] * len(reqs)
        for n_dev in {r[5] for r in reqs}:
            mine = [i for i, r in enumerate(reqs) if r[5] == n_dev]
            solved = _solve_jobs([reqs[i][:4] for i in mine], [reqs[i][4] for i in mine],
                                 n_dev, setup_lanes(len(runs)))
            for i, out in zip(mine, solved, strict=True):
                outs[i] = out
        return outs

    return dict(enumerate(in_lockstep([task(i) for i in range(len(runs))], solve_all)))


def _kinks(setup: Setup) -> tuple[bool, bool]:
    """Whether the setup's equations have a kink where a tyre lifts (a unilateral contact
    law) and where a wheel meets its bump stop (travel stops)."""
    model = _structure(setup)
    return model.tyre.contact != "linear", model.stops is not None


def _checked_seeds(job, out: BatchSolution, choice: StepChoice, setup_c: Setup, idx, master_seed,
                   n_dev: int, chunk: int, pilot_chunk: int | None, progress, label):
    """The run's solution with every seed the pilot does not speak for checked by itself
    (``engine/_accuracy.py``: seeds more exposed to the kinks than the pilot's, or every seed
    on a kink where the check is coarse, solved again at another step and refined where
    their own estimate misses), and the counts for the
    run's ``step`` record: ``seeds_checked``, ``seeds_refined`` (solved again at a finer
    step, which they keep) and ``seeds_unconverged`` (no step of :func:`seed_ladder` held).
    """
    cfg = job[2]
    found = dict(seeds_checked=0, seeds_refined=0, seeds_unconverged=0)
    lifts, stops = _kinks(setup_c)
    if not (lifts or stops):
        return out, found
    metrics = {k: np.asarray(v) for k, v in out.metrics.items()}
    h, duration = float(choice.step), float(cfg.duration)
    solver = cfg.solver
    h_stable = np.inf if solver.stability_limit is None else (
        solver.safety * float(setup_stability_bound(setup_c, solver)))
    h_check = coarser_check(h, pilot_start(h_stable, duration), duration)
    rows = np.flatnonzero((np.asarray(out.status) == 0) & seeds_to_check(
        seed_exposure(metrics, lifts, stops), np.asarray(idx), choice.exposure,
        h_check is not None))
    if len(rows) == 0:
        return out, found
    solved = {}
    bar = _pilot_bar(progress, label, f"checking {len(rows)} seeds")

    def solve(sub, step):
        sol = _solve_seeds(job, idx[rows[sub]], step, master_seed, n_dev, chunk, pilot_chunk,
                           single=len(idx) <= chunk)
        solved[step] = (sub, sol)
        if bar is not None:
            bar.set_postfix_str(f"{len(sub)} at {step * 1e3:.4g} ms", refresh=False)
            bar.update(1)
        ok = np.asarray(sol.status) == 0
        return {k: np.where(ok, np.asarray(sol.metrics[k]), np.nan) for k in INTEGRALS}

    try:
        check = check_seeds(solve, {k: metrics[k][rows] for k in INTEGRALS}, h, h_check,
                            float(solver.metric_tol),
                            seed_ladder(h, h_check is not None, duration),
                            h_min=float(solver.dt_min))
    finally:
        if bar is not None:
            bar.close()
    full = jax.tree_util.tree_map(np.array, out)  # writable copies
    for step, (sub, sol) in solved.items():
        keep = check.step[sub] == step
        if step >= h or not keep.any():
            continue
        at = rows[sub[keep]]
        sol = jax.tree_util.tree_map(np.asarray, sol)
        for k in full.metrics:
            full.metrics[k][at] = sol.metrics[k][keep]
        full.status[at] = sol.status[keep]
        full.num_steps[at] = sol.num_steps[keep]
        if full.histories is not None:
            full.histories[at] = sol.histories[keep]
    found.update(seeds_checked=len(rows), seeds_refined=int(np.sum(check.step < h)),
                 seeds_unconverged=int(np.sum(~check.converged)))
    return jax.tree_util.tree_map(jnp.asarray, full), found


# Seed-steps of padding that a run of one chunk solves rather than compile a shape of its own
# for a per-seed check: about what a compile costs on a CPU (5-13 s for a new batch shape on
# two cores, at about a microsecond a seed-step and core for the paper's cars).
PAD_SEED_STEPS = 10_000_000


def _pads_whole_chunk(n_seeds: int, chunk: int, steps: int) -> bool:
    """Whether a run of one chunk solves ``n_seeds`` seeds to check as that whole chunk, the
    rest padded (the run's compiled program), rather than in a shape of their own: while the
    padded seeds' ``steps`` cost less than a compile would (:data:`PAD_SEED_STEPS`). A small
    run pads (the 20-seed study would compile a shape for each of its cars and scenarios:
    70 s more); one chunk of 4,096 seeds does not (the passive car's 344 checked seeds solved
    as 4,096 at 1.5 times the run's steps: 244 seeds/s in all instead of 418).

    Example:
        >>> _pads_whole_chunk(72, 256, 7362), _pads_whole_chunk(344, 4096, 9000)
        (True, False)
    """
    padded = (chunk - n_seeds % chunk) % chunk
    return padded * steps <= PAD_SEED_STEPS


def _solve_seeds(job, seeds: np.ndarray, step: float, master_seed, n_dev: int, chunk: int,
                 pilot_chunk: int | None, single: bool = False) -> BatchSolution:
    """``job`` on some of the run's seeds at ``step``: a few in groups of the pilot's batch
    on one device (the pilot's compiled programs, no new compile), many in the run's chunks
    (a batch of a few seeds runs about 25 times slower per seed than a chunk of hundreds);
    ``single``: the run was one chunk."""
    setup, man, cfg, _ = job
    if len(seeds) > max(PILOT_SEEDS, chunk // 16):
        # The run's chunks, and the rest in one of a multiple of an eighth of a chunk: at
        # most eight more shapes to compile, and at most an eighth of a chunk padded; a run
        # of one chunk may pad the rest to its own chunk instead (_pads_whole_chunk).
        pad_whole = single and _pads_whole_chunk(len(seeds), chunk,
                                                 math.ceil(cfg.duration / step))
        whole = len(seeds) // chunk * chunk
        step_c = chunk if pad_whole else max(n_dev, chunk // 8 // n_dev * n_dev)
        parts = []
        if whole:
            parts.append(_run_chunks([(setup, man, cfg, step)], seeds[:whole], master_seed,
                                     n_dev, chunk, False, False, "")[0])
        if whole < len(seeds):
            rest = -(-(len(seeds) - whole) // step_c) * step_c
            parts.append(_run_chunks([(setup, man, cfg, step)], seeds[whole:], master_seed,
                                     n_dev, rest, False, False, "")[0])
        return jax.tree_util.tree_map(lambda *a: np.concatenate([np.asarray(x) for x in a]),
                                      *parts)
    # groups of the pilot's batch on one device: the pilot's solve and road generator
    return _run_chunks([(setup, man, cfg, step)], seeds, master_seed, 1,
                       len(pilot_seeds(1, pilot_chunk)), False, False, "", into=False)[0]


def _warn_unconverged_seeds(res: Results) -> None:
    n = (res.step or {}).get("seeds_unconverged", 0)
    if n:
        warnings.warn(
            f"{res.setup_name}: {n} of {len(res.seeds)} seeds did not hold the metric "
            f"tolerance {res.step['tolerance']:g} by themselves, down to a twelfth of the "
            f"run's step ({res.step['step']:.3g} s) or less; they keep their finest solve, "
            "and their metrics may be off by more than the tolerance",
            RuntimeWarning,
            stacklevel=4,
        )


def _job_step(cfg: BatchConfig, choice: StepChoice) -> tuple[BatchConfig, float | None]:
    """The configuration a run compiles with, and the step it passes at run time.

    The pilot's step and a step the user fixed are both run-time arguments, so that runs at
    several steps (a convergence check, a sweep over ``dt``) share one compiled program. A
    fixed step below ``dt_min`` stays in the program (the run-time path sizes its loop for
    steps of at least ``dt_min``), as does a diffrax solver object's (it has no step-free
    form) and the step under a trace (no value to pass).
    """
    solver = cfg.solver
    if choice.rule == "pilot":
        return cfg, choice.step
    if (choice.rule == "fixed" and choice.step is not None and isinstance(solver.method, str)
            and not solver.adaptive and choice.step >= solver.dt_min):
        return dataclasses.replace(cfg, solver=dataclasses.replace(solver, dt=None)), choice.step
    return cfg, None


def _confirmed_choice(setup_c, anon, cfg: BatchConfig, requested: SolverConfig, master_seed,
                      chunk: int | None, progress: bool | None = None,
                      label: str = "", compiled=None,
                      compiled_roads=None) -> tuple[BatchConfig, StepChoice]:
    """The pilot's step for the resolved method, with ``"auto"``'s stiff choice checked.

    Lawson RK4 propagates the linearisation exactly and every departure from it explicitly.
    Where tyres lift often or dampers work past their knees (a very rough road, a stiff
    roll damping on a lap), that rest is stiff too and Lawson RK4 needs steps below RK4's
    stability bound, or holds no step at all (``bs19-his`` on class E: no rung down to
    0.06 ms within 0.1%). RK4 at its own bound then holds the tolerance: ``"auto"`` tries
    it and keeps the larger step that holds. Where Lawson RK4 diverged even on its finest
    rungs, RK4 is not tried.
    """
    lifts, stops = _kinks(setup_c)

    def exposure(metrics):
        return seed_exposure(metrics, lifts, stops)

    compiled = _compiled if compiled is None else compiled
    compiled_roads = _compiled_roads if compiled_roads is None else compiled_roads
    choice = choose_step(*anon, cfg, master_seed, 1, compiled, compiled_roads,
                         _road_key(cfg), chunk, progress, label, exposure=exposure)
    if requested.method != "auto" or cfg.solver.method != "lawson4":
        return cfg, choice
    if choice.rule == "pilot failed" and not math.isfinite(choice.error):
        # its finest rungs diverged, not just missed the tolerance: the car does, and RK4's
        # ladder (from a step far smaller) would only spend minutes showing it again
        return cfg, choice
    rk4 = dataclasses.replace(cfg, solver=dataclasses.replace(cfg.solver, method="rk4"))
    if choice.rule == "pilot" and choice.step > cfg.solver.safety * setup_stability_bound(
            setup_c, rk4.solver):
        return cfg, choice  # beyond RK4's stable step: Lawson RK4's case (the paper's HIS)
    # Where Lawson RK4 held a step, RK4 must hold a larger one to win: its rungs down to
    # Lawson RK4's step are each checked against Lawson RK4's finest pilot solve, with no
    # finer rung of their own (the HIS's lap: one solve instead of four, 5.8 s to 3.8 s).
    # Where Lawson RK4 held none, RK4's own ladder.
    alt = choose_step(*anon, rk4, master_seed, 1, compiled, compiled_roads,
                      _road_key(rk4), chunk, progress, label,
                      against=cfg if choice.rule == "pilot" else None, exposure=exposure)
    if alt.rule == "pilot" and (choice.rule != "pilot" or alt.step >= choice.step):
        return rk4, alt
    return cfg, choice


def _warn_unmet_tolerance(res: Results) -> None:
    # where every seed failed, the failure warning has said it all
    if res.step.get("rule") == "pilot failed" and res.n_failed < len(res.seeds):
        err = res.step["error"]
        finest = f"the finest rung's bound: {err:.2g}" if math.isfinite(err) else (
            "its finest rungs diverged")
        warnings.warn(
            f"{res.setup_name}: no step of {res.solver} on the pilot's halving ladder held the "
            f"metric tolerance {res.step['tolerance']:g} ({finest}); the run took the "
            "a-priori step, and its metrics may be off by more than the tolerance (an "
            "adaptive method at a tight tolerance, such as dopri8 at rtol 1e-10, is safer "
            "here: docs/solver.md)",
            RuntimeWarning,
            stacklevel=4,
        )


def _structure(setup: Setup):
    """The setup's model with shapes for arrays: enough for its static structure (contact
    law, damper laws, stops) without computing it."""
    return eqx.filter_eval_shape(build_model, setup)


def resolve_method(setup: Setup, cfg: SolverConfig) -> SolverConfig:
    """``method="auto"`` made concrete for a setup: RK4; Lawson RK4 where RK4's stable step
    (``safety`` times the bound) falls below ``STIFF_STEP`` (the HIS); and RK4 in propagator
    form (``"linear-rk4"``) for an exactly linear setup that is not stiff.

    Example:
        >>> import hics_jax
        >>> from hics_jax.engine._simulate import resolve_method
        >>> [resolve_method(hics_jax.load_setup(n), hics_jax.SolverConfig()).method
        ...  for n in ("bs19-passive", "bs19-passive-linear", "bs19-his")]
        ['rk4', 'linear-rk4', 'lawson4']
    """
    if cfg.method != "auto":
        return cfg
    from ._solver import STIFF_STEP

    rk4 = dataclasses.replace(cfg, method="rk4")
    if cfg.safety * float(setup_stability_bound(setup, rk4)) < STIFF_STEP:
        return dataclasses.replace(cfg, method="lawson4")
    linear = is_exactly_linear(_structure(setup))
    return dataclasses.replace(cfg, method="linear-rk4") if linear else rk4


def _check_linear(setup: Setup, cfg: SolverConfig) -> None:
    """Refuse ``linear-rk4`` for a setup that is not exactly linear (a static property, so
    this holds for a traced setup too)."""
    if cfg.method == "linear-rk4" and not is_exactly_linear(_structure(setup)):
        raise InputError(
            f"solver: linear-rk4 takes exactly linear setups only (linear dampers, linear "
            f"tyres, no travel stops); {setup.name} is not (use rk4 or auto)")


def _check_forced_step(setup: Setup, cfg: SolverConfig) -> None:
    """Refuse a fixed ``dt`` beyond the named method's stability bound for this setup."""
    if cfg.dt is None or cfg.adaptive or cfg.stability_limit is None:
        return
    bound = float(setup_stability_bound(setup, cfg))
    if cfg.dt > bound:
        raise InputError(
            f"solver dt: {cfg.dt:g} s is beyond {cfg.name}'s stability bound {bound:.3g} s "
            f"for {setup.name} (its fastest mode); take a smaller step or let the engine "
            "choose it (dt=None)"
        )


def _device_count(devices: int | None, traced: bool, n_seeds: int) -> int:
    n_local = len(jax.local_devices())
    n_dev = n_local if devices is None else int(devices)
    # Reverse mode through a checkpointed diffrax loop inside shard_map is not supported
    # by equinox (yet): a traced setup stays on one device. A run of no more seeds than the
    # pilot's stays on one too: per-step overheads rule there, so two CPU devices are no
    # faster (the HIS, 24 s, 4 seeds: 0.25 s on one, 0.28 s on two; 8 seeds: 0.29 against
    # 0.25), and it reuses the pilot's compiled function.
    if traced or n_seeds <= PILOT_SEEDS:
        return 1
    return max(1, min(n_dev, n_local))


def _run_chunks(jobs, idx, master_seed, n_dev, chunk, progress, together, label, into=True):
    """Solve the seeds in equal chunks of ``chunk`` seeds (the last one padded) and join
    them, with a bar.

    ``jobs`` are ``(setup, trace, config, step)``; each chunk's roads are generated once per road
    configuration and solved by every job that drives them. ``into=False`` generates every
    chunk's roads in new memory, with the generator the pilot compiled, not the one that
    writes into the last chunk's table.
    """
    n_chunks = math.ceil(len(idx) / chunk)
    show = n_chunks > 3 if progress is None else progress
    bar = None
    if show:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(idx), unit="seed", desc=label, leave=False)
    parts = [[] for _ in jobs]
    ms = jnp.asarray(master_seed, jnp.int64 if jax.config.jax_enable_x64 else jnp.int32)
    spare = {}
    for c in range(n_chunks):
        part = idx[c * chunk : (c + 1) * chunk]
        pad = chunk - len(part)
        # Pad the last chunk with repeats of its first seed so the compiled shape is reused.
        padded = jnp.asarray(np.concatenate([part, np.full(pad, part[0])]) if pad else part)
        roads, job_roads = {}, []
        for _, man, cfg, _ in jobs:
            key = (_road_key(cfg), jnp.dtype(man.v.dtype))
            if key not in roads:
                old = spare.pop(key, None)
                if old is None or key[0].solver.adaptive or not into:
                    roads[key] = _compiled_roads(key[0], n_dev, key[1])(padded, ms)
                else:  # into the last chunk's table: no new memory to fault in
                    roads[key] = _compiled_roads_into(key[0], n_dev, key[1])(old, padded, ms)
            job_roads.append(roads[key])
        lanes = setup_lanes(len(jobs)) if together else 1
        for j, out in enumerate(_solve_jobs(jobs, job_roads, n_dev, lanes)):
            if n_dev > 1:
                # To the host, chunk by chunk. Trimming or joining arrays sharded over devices
                # is an SPMD program with an all-gather, whose rendezvous, on a 2-core CPU,
                # can wait 40 s for a device thread held up behind other work and then abort
                # the process (seen once, in a loaded test run); NumPy needs no collective.
                # And no chunk's work is still pending when the next one takes its table.
                out = jax.device_get(out)
            if pad:
                n_real = len(part)
                out = jax.tree_util.tree_map(lambda a, n=n_real: a[:n], out)
            parts[j].append(out)
        spare = roads  # the next chunk's roads are written into these tables
        if bar is not None:
            bar.update(len(part))
    if bar is not None:
        bar.close()
    if n_dev > 1:
        return [jax.tree_util.tree_map(lambda *a: jnp.asarray(np.concatenate(a)), *p)
                for p in parts]
    return [jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *p) for p in parts]


def _warn_failures(res: Results) -> None:
    n_bad = int(np.sum(np.asarray(res.status) != STATUS_OK))
    if n_bad:
        warnings.warn(
            f"{res.setup_name}: {n_bad} of {len(res.seeds)} seeds failed (solver status "
            "flagged); they are left out of the aggregates",
            RuntimeWarning,
            stacklevel=4,
        )
