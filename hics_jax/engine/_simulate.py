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
from jaxtyping import Array, Int

from .._concrete import concrete_float
from .._errors import InputError
from .._precision import run_dtype
from .._setup import Setup
from ..inputs import (
    LapTrace,
    Road,
    RoadBatch,
    iso8608_road,
    road_batch,
    road_batch_eval,
    road_eval,
    trace_eval,
)
from ..inputs._events import RoadEvent, check_road_inputs, compose_road
from ..inputs._profile import RoadProfile, load_profile
from ..inputs._road import ISO_BAND
from ..inputs._scenario import ConstantSpeed, Lap, trace_astype
from ..models import acceleration, build_model, generalized_loads, static_equilibrium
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
from ._solver import SolverConfig

STATUS_OK = 0
STATUS_SOLVER_FAILED = 1
STATUS_NONFINITE = 2


@dataclass(frozen=True)
class RoadSpec:
    """The random road every seed draws from.

    Attributes:
        iso_class: ISO 8608 class ``"A"`` … ``"H"`` (the paper: A).
        level: ``"upper"`` (Eq. 32) or ``"geometric_mean"`` of the class.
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


def _excitation(vehicle, man: LapTrace, road: Road | RoadBatch, t):
    """Road under the four wheels, its rate, and the loads: ``(4,)`` per road, batch last."""
    s, v, a_long, a_lat = trace_eval(man, t)
    at = road_batch_eval if isinstance(road, RoadBatch) else road_eval
    # Rear wheels at s, front wheels one wheelbase ahead (docs/conventions.md): the rear sees
    # the same road wheelbase/v later, and the right delay in a lap with varying v.
    hf, sf = at(road, s + vehicle.wheelbase)
    hr, sr = at(road, s)
    y = jnp.concatenate([hf, hr])
    y_rate = v * jnp.concatenate([sf, sr])
    return y, y_rate, generalized_loads(vehicle, v, a_lat, a_long)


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
    )
    return jax.tree_util.tree_map(lambda a: a.astype(dtype), road)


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


def _finish(acc, ref, track, st: BatchConfig, solved):
    metrics = finalize(acc, ref, st.duration) | finalize_tracking(track, st.duration)
    vals = jnp.stack([metrics[k] for k in sorted(metrics)])
    finite = jnp.all(jnp.isfinite(vals))
    status = jnp.where(
        solved, jnp.where(finite, STATUS_OK, STATUS_NONFINITE), STATUS_SOLVER_FAILED
    )
    return metrics, status.astype(jnp.int32)


def _steepest_slopes(model) -> Array:
    """Each element damper's largest dF/dv over its working range, over its rate ``C_D``."""
    from ..models import damper_force

    factors = []
    for d in model.dampers:
        if d.law == "linear":
            factors.append(jnp.ones((), d.rate.dtype))
            continue
        dt = d.rate.dtype
        span = jnp.maximum(4.0 * d.knee, 1.0)
        v = jnp.concatenate([
            span * jnp.linspace(-1.0, 1.0, 129, dtype=dt),
            d.smoothing * jnp.linspace(-3.0, 3.0, 25, dtype=dt),
            jnp.stack([-d.knee, d.knee]),
        ])
        slope = jax.vmap(jax.grad(lambda x, d=d: damper_force(d, x)))(v)
        factors.append(jnp.max(jnp.abs(slope)) / jnp.maximum(d.rate, 1e-30))
    return jnp.stack(factors)


def stability_bound(model, cfg: SolverConfig) -> Array:
    """The largest stable fixed step of ``cfg.method``: ``limit / ρ`` (not differentiated).

    ``ρ`` is the spectral radius of the linearised model with every damper at its steepest
    slope, and ``limit`` where the method's stability region meets the negative real axis.
    """
    from ..models import linear_matrices, state_space

    model = jax.lax.stop_gradient(model)
    if model.stops is not None:
        # a travel stop stiffens its station up to its asymptotic rate
        _, kb, _, kd = model.stops.per_wheel()
        k_stop = jnp.maximum(kb, kd).astype(model.K.dtype)
        model = eqx.tree_at(lambda m: m.K, model,
                            model.K + model.D.T @ (k_stop[:, None] * model.D))
    _, c, _ = linear_matrices(model)
    pd = model.P @ model.D
    c_steep = c + pd.T @ (((_steepest_slopes(model) - 1.0) * model.element_rates)[:, None] * pd)
    a, _, _ = state_space(model, damping=c_steep)
    rho = jnp.max(jnp.abs(jnp.linalg.eigvals(a)))
    return (cfg.stability_limit / rho).astype(a.dtype)


def stable_step(model, cfg: SolverConfig) -> Array:
    """The automatic fixed step: ``min(dt_max, safety * limit / ρ)``."""
    bound = stability_bound(model, cfg)
    return jnp.minimum(jnp.asarray(cfg.dt_max, bound.dtype), cfg.safety * bound)


def _solve(term, y0, args, st: BatchConfig, record=None, dt0=None):
    cfg = st.solver
    dtype = y0[0].dtype
    subs = [diffrax.SubSaveAt(t1=True)]
    if st.n_save:
        ts = jnp.linspace(0.0, st.duration, st.n_save, dtype=dtype)
        subs.append(diffrax.SubSaveAt(ts=ts, fn=record))
    return diffrax.diffeqsolve(
        term,
        _Tracked(cfg.solver()),
        t0=jnp.zeros((), dtype),
        t1=jnp.asarray(st.duration, dtype),
        dt0=jnp.asarray(cfg.first_step if dt0 is None else dt0, dtype),
        y0=y0,
        args=args,
        saveat=diffrax.SaveAt(subs=subs),
        stepsize_controller=cfg.step_controller(),
        adjoint=cfg.adjoint_method(),
        max_steps=cfg.max_steps(st.duration),
        throw=False,
    )


def _solve_one(setup: Setup, man: LapTrace, seed_index, master_seed, st: BatchConfig):
    """Adaptive methods: one solve per seed, so each seed has its own step sizes."""
    road = _make_road(seed_index, master_seed, st, man.v.dtype)
    model = build_model(setup)
    x0, ref = _initial(model, setup.vehicle, man, road)
    args = (model, setup.vehicle, man, road, ref)
    track0 = track_start(_observe(jnp.zeros((), x0.dtype), x0, args))
    state0 = (x0, jnp.zeros((2, len(OUTPUTS)), x0.dtype), track0)

    def record(t, state, args):
        model, vehicle, man, road, _ = args
        return _record(t, state[0], model, vehicle, man, road)

    sol = _solve(diffrax.ODETerm(_vector_field), state0, args, st, record)
    metrics, status = _finish(sol.ys[0][1][-1], ref, sol.ys[0][2][-1], st,
                              sol.result == diffrax.RESULTS.successful)
    hist = sol.ys[1] if st.n_save else None
    return metrics, status, sol.stats["num_steps"], hist


def _solve_fixed_batch(setup: Setup, man: LapTrace, seed_idx, master_seed, st: BatchConfig):
    """Fixed-step methods: one solve whose state holds the whole batch, batch last.

    With a fixed step nothing couples the seeds (there is no error norm), so each seed's
    numbers are those of a solve on its own, and the loop overhead is paid once per batch.
    The batch is the last axis of every state (``x`` is ``(14, B)``, the integrals
    ``(2, 15, B)``), so the dynamics run as ``(7, 7) @ (7, B)`` products and elementwise ops
    over rows of B seeds; all seeds share ``s(t)``, so the road is read from one
    :class:`RoadBatch` slice per wheel axle.
    """
    dtype = man.v.dtype
    roads = jax.vmap(lambda i: _make_road(i, master_seed, st, dtype))(seed_idx)
    model = build_model(setup)
    vehicle = setup.vehicle
    x0, ref = jax.vmap(lambda road: _initial(model, vehicle, man, road))(roads)
    args = (model, vehicle, man, road_batch(roads), ref.T)
    track0 = track_start(_observe(jnp.zeros((), dtype), x0.T, args))
    state0 = (x0.T, jnp.zeros((2, len(OUTPUTS), x0.shape[0]), dtype), track0)

    def record(t, state, args):
        model, vehicle, man, table, _ = args
        return _record(t, state[0], model, vehicle, man, table)

    cfg = st.solver
    if cfg.dt is None:
        dt = stable_step(model, cfg)
        too_stiff = dt < cfg.dt_min  # the step budget is sized for dt_min: flag, don't crawl
        dt = jnp.maximum(dt, jnp.asarray(cfg.dt_min, dt.dtype))
    else:
        # A step the user fixed beyond the stability bound would give finite but wrong
        # numbers: flag the seeds instead of returning them.
        dt = jnp.asarray(cfg.dt, dtype)
        if cfg.stability_limit is None:  # a diffrax solver object: its region is not known
            too_stiff = jnp.zeros((), bool)
        else:
            too_stiff = dt > stability_bound(model, cfg)
    sol = _solve(diffrax.ODETerm(_vector_field), state0, args, st, record, dt0=dt)
    ok = (sol.result == diffrax.RESULTS.successful) & ~too_stiff
    solved = jnp.broadcast_to(ok, seed_idx.shape)
    acc = jnp.transpose(sol.ys[0][1][-1], (2, 0, 1))  # (B, 2, 15)
    track = sol.ys[0][2][-1].T  # (B, 24)
    metrics, status = jax.vmap(lambda a, r, tr, ok: _finish(a, r, tr, st, ok))(
        acc, ref, track, solved)
    steps = jnp.broadcast_to(sol.stats["num_steps"], seed_idx.shape)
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
    seed_indices: Int[Array, " B"],
    master_seed: Int[Array, ""],
    config: BatchConfig,
) -> BatchSolution:
    """The pure core of the engine: one batch of road seeds, solved, to metric arrays.

    No devices, chunks, progress or Python-side checks: a pure function of its array
    arguments for a fixed ``config``, so it can be wrapped in ``jax.jit``, ``jax.vmap``,
    ``jax.grad`` or ``shard_map`` as a caller needs. :func:`simulate` is the driver over it.

    Args:
        setup: the car, already in the run's dtype.
        trace: the manoeuvre (from ``scenario.trace(vehicle)``), in the run's dtype.
        seed_indices: the seeds' indices; ``(master_seed, index)`` fixes each road.
        master_seed: the study's master seed.
        config: the static configuration (:meth:`BatchConfig.for_trace`).

    Example:
        >>> import jax, jax.numpy as jnp, hics_jax
        >>> from hics_jax.engine import BatchConfig, solve_batch
        >>> setup = hics_jax.load_setup("bs19-passive")
        >>> trace = hics_jax.ConstantSpeed(duration=0.5).trace()
        >>> cfg = BatchConfig.for_trace(trace)
        >>> run = jax.jit(lambda s, i: solve_batch(s, trace, i, jnp.asarray(0), cfg))
        >>> out = run(setup, jnp.arange(3))
        >>> out.metrics["bounce_rms"].shape, out.status.tolist()
        ((3,), [0, 0, 0])
    """
    if config.solver.adaptive:
        one = jax.vmap(lambda i: _solve_one(setup, trace, i, master_seed, config))
        return BatchSolution(*one(seed_indices))
    return BatchSolution(*_solve_fixed_batch(setup, trace, seed_indices, master_seed, config))


@lru_cache(maxsize=32)
def _compiled(st: BatchConfig, n_devices: int):
    """One jitted chunk function per static configuration (shared across calls and tests)."""

    def core(setup, man, idx, ms):
        return solve_batch(setup, man, idx, ms, st)

    if n_devices <= 1:
        return eqx.filter_jit(core)
    from jax.sharding import Mesh, PartitionSpec

    mesh = Mesh(np.asarray(jax.local_devices()[:n_devices]), ("seeds",))
    rep, shard = PartitionSpec(), PartitionSpec("seeds")
    # Each device runs its own while-loop over its seeds: no per-step synchronisation.
    fn = jax.shard_map(
        core, mesh=mesh, in_specs=(rep, rep, shard, rep), out_specs=shard, check_vma=False,
    )
    return eqx.filter_jit(fn)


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
    vehicle = dataclasses.replace(setup.vehicle, name="vehicle")
    return (dataclasses.replace(setup, vehicle=vehicle, name="setup"),
            dataclasses.replace(trace, name="trace"))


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
        devices: how many local devices to shard seeds over (default: all).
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
    scenario = ConstantSpeed() if scenario is None else scenario
    road = RoadSpec() if road is None else road
    solver = SolverConfig() if solver is None else solver
    idx = _seed_array(seeds)
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise InputError(f"chunk_size: must be a positive integer, got {chunk_size!r}")
    setup_c, man = prepare(setup, scenario, dtype)
    wheelbase = concrete_float(setup_c.vehicle.wheelbase, "road margin (vehicle wheelbase)")
    if not wheelbase < road.margin:
        raise InputError(f"road margin: {road.margin} m must exceed the wheelbase {wheelbase} m")
    check_road_inputs(road, float(man.distance), wheelbase)
    traced = _is_traced(setup_c)
    n_dev = _device_count(devices, traced)
    cfg = BatchConfig.for_trace(man, road, solver, n_save)
    out = _run_chunks(*_anonymous(setup_c, man), idx, master_seed, cfg, n_dev, chunk_size,
                      progress, f"{setup.name} {scenario.name}")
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
        solver=solver.name,
    )
    if not traced:
        _warn_failures(res)
    return res


def _device_count(devices: int | None, traced: bool) -> int:
    n_local = len(jax.local_devices())
    n_dev = n_local if devices is None else int(devices)
    # Reverse mode through a checkpointed diffrax loop inside shard_map is not supported
    # by equinox (yet): a traced setup stays on one device.
    return 1 if traced else max(1, min(n_dev, n_local))


def _run_chunks(setup, man, idx, master_seed, cfg, n_dev, chunk_size, progress, label):
    """Solve the seeds in equal chunks (the last one padded) and join them, with a bar."""
    fn = _compiled(cfg, n_dev)
    chunk = max(n_dev, (min(chunk_size, len(idx)) + n_dev - 1) // n_dev * n_dev)
    n_chunks = math.ceil(len(idx) / chunk)
    show = n_chunks > 3 if progress is None else progress
    bar = None
    if show:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(idx), unit="seed", desc=label, leave=False)
    parts = []
    ms = jnp.asarray(master_seed, jnp.int64 if jax.config.jax_enable_x64 else jnp.int32)
    for c in range(n_chunks):
        part = idx[c * chunk : (c + 1) * chunk]
        pad = chunk - len(part)
        # Pad the last chunk with repeats of its first seed so the compiled shape is reused.
        padded = np.concatenate([part, np.full(pad, part[0])]) if pad else part
        out = fn(setup, man, jnp.asarray(padded), ms)
        if pad:
            n_real = len(part)
            out = jax.tree_util.tree_map(lambda a, n=n_real: a[:n], out)
        parts.append(out)
        if bar is not None:
            bar.update(len(part))
    if bar is not None:
        bar.close()
    return jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *parts)


def _warn_failures(res: Results) -> None:
    n_bad = int(np.sum(np.asarray(res.status) != STATUS_OK))
    if n_bad:
        warnings.warn(
            f"{res.setup_name}: {n_bad} of {len(res.seeds)} seeds failed (solver status "
            "flagged); they are left out of the aggregates",
            RuntimeWarning,
            stacklevel=3,
        )
