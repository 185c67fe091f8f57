"""The compiled programs of one solve configuration and device count, and the chunk loop.

An :class:`Executor` holds what a run compiles: a road generator and a chunk solve. Every
number is data to them (the setup, the step, the roads, the trace, the duration), so one
executor serves every setup of a model structure, every speed and duration within a factor
of two (engine/_shapes.py), and every seed.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._setup import Setup
from .._xla import filter_jit
from ..inputs import (
    LapTrace,
    pad_trace,
)
from ._core import BatchSolution, solve_batch
from ._roads import make_roads, make_roads_into
from ._shapes import bucket, duration_bucket
from ._solver import SolverConfig
from ._spec import BatchConfig, RoadSpec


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


def compiled_chunk(st: BatchConfig, n_devices: int):
    """The chunk function for ``st``: ``(setup, trace, roads, step) -> BatchSolution``.

    It takes the chunk's roads from :func:`compiled_roads`, so setups on the same seeds
    share one generation. Every number is data to the program it runs: the setup, the step,
    the roads, the trace and the duration. Its key (:func:`solve_key`) keeps only what fixes
    the program: the solver, ``n_save``, and the duration rounded up to a power of two
    (engine/_shapes.py), which bounds the step budget. The trace is padded to a power of two
    as the roads are (:func:`make_roads`), so another speed, duration, road class or profile
    within a factor of two of the length compiles no solve.
    """
    key = solve_key(st)
    duration = float(st.duration)

    def run(setup, man, roads, step):
        man = pad_trace(man, bucket(man.n_points))
        return solve_chunk(key, n_devices, setup, man, roads, step,
                           jnp.asarray(duration, man.v.dtype))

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


def _chunk_core(st: BatchConfig):
    def core(setup, man, roads, step, duration):
        return solve_batch(setup, man, None, None, st, roads=roads, step=step,
                           duration=duration)
    return core


# The compiled programs are JAX's to keep: each is a jit of a module-level function whose
# configuration and device count are static arguments, so JAX's own cache holds one program
# per key for the process (and the persistent compilation cache, where the caller turned it
# on, across processes). The engine keeps no cache of its own.


@filter_jit
def solve_chunk(st: BatchConfig, n_devices: int, setup, man, roads, step, duration):
    """The compiled chunk solve of :func:`compiled_chunk` for the program key ``st``
    (:func:`solve_key`) on ``n_devices`` devices, seeds split over them (shard_map)."""
    core = _chunk_core(st)
    if n_devices > 1:
        from jax.sharding import PartitionSpec

        rep, shard = PartitionSpec(), PartitionSpec("seeds")
        core = _sharded(core, n_devices, (rep, rep, _road_specs(st), rep, rep), shard)
    return core(setup, man, roads, step, duration)


@filter_jit
def solve_setups(st: BatchConfig, n_devices: int, setup, man, roads, step, duration):
    """:func:`solve_chunk` over a leading axis of setups: ``S`` setups of one model
    structure, their traces, steps and durations stacked, on one chunk of roads: ``S x B``
    lanes in one program. Each lane's numbers are those of its setup's own run (the same
    operations, batched); lanes whose run ends earlier (a shorter lap, a larger step) idle
    in the batched loop until the last one ends."""
    many = eqx.filter_vmap(_chunk_core(st), in_axes=(0, 0, None, 0, 0))
    if n_devices > 1:
        from jax.sharding import PartitionSpec

        rep = PartitionSpec()
        many = _sharded(many, n_devices, (rep, rep, _road_specs(st), rep, rep),
                        PartitionSpec(None, "seeds"))
    return many(setup, man, roads, step, duration)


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


class Job(NamedTuple):
    """One setup's solve, as a chunk takes it: the setup and trace (cast, nameless), the
    configuration, and the run-time step (s; None: the configuration's own rule)."""

    setup: Setup
    trace: LapTrace
    config: BatchConfig
    step: float | None


def _setups_key(job: Job):
    """Jobs with equal keys run as one batch of setups (:func:`solve_setups`): one model
    structure and solve program, the same roads, traces of one padded shape; a fixed-step
    method (an adaptive one solves each seed on its own steps already)."""
    setup, man, cfg, step = job.setup, job.trace, job.config, job.step
    if cfg.solver.adaptive:
        return None
    man = pad_trace(man, bucket(man.n_points))
    leaves, tree = jax.tree_util.tree_flatten((setup, man))
    shapes = tuple((jnp.shape(x), jnp.result_type(x)) for x in leaves)
    return (solve_key(cfg), road_key(cfg), step is None, tree, shapes)


# A batched call's cost per step, in lanes: its own, plus about this many of work that does not
# grow with them (the loop's control and the step's launches). Measured on the HIS's lap with
# RK4: 1.6 us a lane-step at 4 lanes, 0.8 at 128, so about 4 lanes' worth.
CALL_OVERHEAD_LANES = 4


def call_widths(lanes: int) -> tuple[int, ...]:
    """The setup lanes a batched call may have, in a group that may take up to ``lanes``:
    powers of four and ``lanes`` itself, so that a study compiles a few programs per seed
    shape, not one per power of two.

    Example:
        >>> call_widths(32), call_widths(8), call_widths(2)
        ((1, 4, 16, 32), (1, 4, 8), (1, 2))
    """
    widths, w = set(), 1
    while w < lanes:
        widths.add(w)
        w *= 4
    return tuple(sorted(widths | {lanes}))


def _width(size: int, widths) -> int:
    return next(w for w in widths if w >= size)


def batched_calls(n_steps, seeds: int, lanes: int, threads: int = 1) -> list[list[int]]:
    """The members of one batched group, by their step counts ``n_steps``, split into calls.

    A batched call runs to its longest member's step count, over :func:`call_widths` setup
    lanes (its last ones repeats), each of ``seeds`` seeds, at a cost per step of its lanes
    plus :data:`CALL_OVERHEAD_LANES`. Sorted by step count and cut where that costs least, a
    group whose steps differ does not pay its finest member's steps on every lane, nor a
    round of a few setups the lanes of many. With ``threads`` > 1, a call is split further
    while that shortens the longest thread's share (the calls run side by side, the longest
    first). Each call is a list of member positions.

    Example:
        >>> [len(c) for c in batched_calls([100] * 20, 4, 32)]  # one step: 4 + 16, not 32
        [4, 16]
        >>> batched_calls([300, 100, 100, 300], 12, 2)  # the finest apart
        [[0, 3], [1, 2]]
        >>> [len(c) for c in batched_calls([100] * 16, 12, 32, threads=2)]
        [4, 4, 4, 4]
    """
    widths = call_widths(lanes)
    order = sorted(range(len(n_steps)), key=lambda j: (-n_steps[j], j))
    rank = {j: r for r, j in enumerate(order)}

    def cost(call):  # its longest member first
        return n_steps[call[0]] * (CALL_OVERHEAD_LANES + _width(len(call), widths) * seeds)

    n = len(order)
    best, cut = [0.0] + [math.inf] * n, [0] * (n + 1)
    for end in range(1, n + 1):
        for start in range(max(0, end - lanes), end):
            c = best[start] + cost(order[start:end])
            if c < best[end]:
                best[end], cut[end] = c, start
    calls, end = [], n
    while end > 0:
        calls.append(order[cut[end]:end])
        end = cut[end]
    calls.reverse()

    def longest_share(calls):  # the calls dealt out longest first, each to the idlest thread
        load = [0.0] * threads
        for c in sorted(map(cost, calls), reverse=True):
            load[load.index(min(load))] += c
        return max(load)

    while threads > 1:
        big = max(calls, key=lambda c: (len(c) > 1, cost(c)))
        if len(big) < 2:
            break
        w = max(x for x in widths if x < _width(len(big), widths))
        split = [c for c in calls if c is not big] + [big[i:i + w] for i in range(0, len(big), w)]
        if longest_share(split) >= longest_share(calls):
            break
        calls = sorted(split, key=lambda c: rank[c[0]])
    return calls


def step_count(job: Job) -> float:
    """The steps a job's run takes, for cutting a batched group (its duration over its step;
    the configuration's own fixed step where the job has none; 1 where neither says, as for
    a rule inside the program: every such job alike, so a group of them is cut by lanes).

    Example:
        >>> import hics_jax
        >>> cfg = BatchConfig.for_trace(hics_jax.ConstantSpeed(duration=1.0).trace())
        >>> step_count(Job(None, None, cfg, 0.01)), step_count(Job(None, None, cfg, None))
        (100.0, 1.0)
    """
    step = job.step if job.step is not None else job.config.solver.dt
    return 1.0 if step is None else float(job.config.duration) / float(step)


def solve_jobs(jobs, roads, n_dev: int, lanes: int, threads: int = 1) -> list:
    """Every job on one chunk's roads: jobs of one :func:`_setups_key` in batched calls of
    up to ``lanes`` setups each (:func:`batched_calls`; a call's lanes padded to one of
    :func:`call_widths` with repeats, so that a few more or fewer setups share its compiled
    program), a job alone in its own run's program. With ``threads`` > 1 (one device), the
    calls run side by side, one a thread: a CPU loop keeps one core busy. Each job's numbers
    are its own run's (to rounding where batched), however its calls are cut or scheduled."""
    groups: dict = {}
    for j, job in enumerate(jobs):
        key = _setups_key(job)
        key = ("alone", j) if key is None else (*key, id(roads[j]))
        groups.setdefault(key, []).append(j)
    calls = []
    for key, members in groups.items():
        if key[0] == "alone" or len(members) == 1 or lanes == 1:
            calls += [[j] for j in members]
            continue
        seeds = jax.tree_util.tree_leaves(roads[members[0]])[0].shape[-1]
        cut = batched_calls([step_count(jobs[j]) for j in members], seeds, lanes,
                            threads if n_dev == 1 else 1)
        calls += [[members[m] for m in call] for call in cut]
    outs = [None] * len(jobs)

    def run(part):
        if len(part) == 1:
            setup, man, cfg, step = jobs[part[0]]
            step = None if step is None else jnp.asarray(step, man.v.dtype)
            out = compiled_chunk(cfg, n_dev)(setup, man, roads[part[0]], step)
            outs[part[0]] = jax.block_until_ready(out) if threads > 1 else out
            return
        batch = [jobs[j] for j in part]
        batch += [batch[-1]] * (_width(len(batch), call_widths(lanes)) - len(batch))
        cfg = batch[0].config
        dtype = batch[0].trace.v.dtype
        setups = _stack([b.setup for b in batch])
        traces = _stack([pad_trace(b.trace, bucket(b.trace.n_points)) for b in batch])
        steps = (None if batch[0].step is None
                 else jnp.asarray([b.step for b in batch], dtype))
        durations = jnp.asarray([b.config.duration for b in batch], dtype)
        out = solve_setups(solve_key(cfg), n_dev, setups, traces, roads[part[0]], steps,
                           durations)
        if n_dev > 1:  # split on the host: slicing sharded arrays is a collective program
            out = jax.device_get(out)
        elif threads > 1:
            out = jax.block_until_ready(out)
        for i, j in enumerate(part):
            outs[j] = jax.tree_util.tree_map(lambda a, i=i: a[i], out)

    if threads > 1 and n_dev == 1 and len(calls) > 1:
        from concurrent.futures import ThreadPoolExecutor

        # the longest calls first, so that the threads finish together
        calls.sort(key=lambda c: -step_count(jobs[c[0]]) * len(c))
        with ThreadPoolExecutor(min(threads, len(calls)), thread_name_prefix="hics-call") as pool:
            list(pool.map(run, calls))
    else:
        for part in calls:
            run(part)
    return outs


def _generate_roads(st: BatchConfig, n_devices: int, dtype, idx, ms):
    from jax.sharding import PartitionSpec

    def generate(idx, ms):
        return make_roads(idx, ms, st, dtype)

    if n_devices > 1:
        generate = _sharded(generate, n_devices, (PartitionSpec("seeds"), PartitionSpec()),
                            _road_specs(st))
    return generate(idx, ms)


def _generate_roads_into(st: BatchConfig, n_devices: int, dtype, table, idx, ms):
    from jax.sharding import PartitionSpec

    def generate(table, idx, ms):
        return make_roads_into(table, idx, ms, st, dtype)

    if n_devices > 1:
        specs = (_road_specs(st), PartitionSpec("seeds"), PartitionSpec())
        generate = _sharded(generate, n_devices, specs, _road_specs(st))
    return generate(table, idx, ms)


# Plain jax.jit, XLA's default emitters: unlike the solves, the road generator (FFTs and a
# memory-bound layout change) runs faster with them than with the classic ones.
_roads_program = jax.jit(_generate_roads, static_argnums=(0, 1, 2))
_roads_into_program = jax.jit(_generate_roads_into, static_argnums=(0, 1, 2), donate_argnums=3)


def compiled_roads(st: BatchConfig, n_devices: int, dtype):
    """The road generator ``(seeds, master_seed) -> roads`` of one road spec, road length
    and layout; keyed on nothing else, so that every setup and solver of one layout share
    its program."""
    return functools.partial(_roads_program, st, n_devices, jnp.dtype(dtype))


def compiled_roads_into(st: BatchConfig, n_devices: int, dtype):
    """:func:`compiled_roads` for the next chunk of a fixed-step run, written into the
    last chunk's table, which it takes over (donated): see :func:`make_roads_into`."""
    return functools.partial(_roads_into_program, st, n_devices, jnp.dtype(dtype))


def road_key(st: BatchConfig) -> BatchConfig:
    """The part of a configuration the roads depend on (the rest set to fixed values)."""
    layout = SolverConfig(method="tsit5" if st.solver.adaptive else "rk4")
    return BatchConfig(road=st.road, solver=layout, road_length=st.road_length, duration=0.0)


def run_chunks(jobs, idx, master_seed, n_dev, chunk, progress, together, label, into=True,
               threads=1):
    """Solve the seeds in equal chunks of ``chunk`` seeds (the last one padded) and join
    them, with a bar.

    ``jobs`` are :class:`Job` s; each chunk's roads are generated once per road
    configuration and solved by every job that drives them. ``into=False`` generates every
    chunk's roads in new memory, with the generator the pilot compiled, not the one that
    writes into the last chunk's table. ``threads``: as for :func:`solve_jobs`.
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
        for job in jobs:
            key = (road_key(job.config), jnp.dtype(job.trace.v.dtype))
            if key not in roads:
                old = spare.pop(key, None)
                if old is None or key[0].solver.adaptive or not into:
                    roads[key] = compiled_roads(key[0], n_dev, key[1])(padded, ms)
                else:  # into the last chunk's table: no new memory to fault in
                    roads[key] = compiled_roads_into(key[0], n_dev, key[1])(old, padded, ms)
            job_roads.append(roads[key])
        lanes = setup_lanes(len(jobs)) if together else 1
        for j, out in enumerate(solve_jobs(jobs, job_roads, n_dev, lanes, threads)):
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


class Executor:
    """The compiled programs of one solve configuration on ``devices`` devices: a road
    generator and a chunk solve, both shared by every executor of the same key.

    The public door to the engine's compiled solve, for a caller that runs its own loop (the
    lap-time fixed point, an optimiser, a benchmark): :func:`simulate` adds chunks, the step
    pilot, the per-seed check and :class:`Results` on top of the same programs.

    Args:
        config: the run's :class:`BatchConfig` (:meth:`BatchConfig.for_trace`). Its duration
            and road length are data to the programs: any run whose duration and road are
            within a factor of two below them shares the compiled solve.
        devices: local devices the seeds are split over (a chunk's seeds must divide evenly).
        dtype: the run's precision (default: the engine's, float64 where enabled).

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.engine import BatchConfig, Executor, prepare
        >>> setup, trace = prepare(hics_jax.load_setup("bs19-passive"),
        ...                        hics_jax.ConstantSpeed(duration=0.5))
        >>> ex = Executor(BatchConfig.for_trace(trace))
        >>> roads = ex.roads(jnp.arange(3))
        >>> out = ex(setup, trace, roads, step=4e-3)
        >>> out.metrics["bounce_rms"].shape, out.status.tolist()
        ((3,), [0, 0, 0])
    """

    def __init__(self, config: BatchConfig, devices: int = 1, dtype=None):
        from .._precision import run_dtype

        self.config = config
        self.devices = int(devices)
        self.dtype = jnp.dtype(run_dtype(dtype))

    def __repr__(self) -> str:
        return (f"Executor(solver={self.config.solver.name!r}, duration={self.config.duration}, "
                f"devices={self.devices}, dtype={self.dtype.name})")

    def roads(self, seeds, master_seed: int = 0):
        """The roads of ``seeds`` (indices) under ``master_seed``, in the solve's layout."""
        ms = jnp.asarray(master_seed, jnp.int64 if jax.config.jax_enable_x64 else jnp.int32)
        gen = compiled_roads(road_key(self.config), self.devices, self.dtype)
        return gen(jnp.asarray(seeds), ms)

    def __call__(self, setup, trace, roads, step=None) -> BatchSolution:
        """One chunk: ``setup`` (in the run's dtype) over ``roads`` along ``trace``, at the
        fixed ``step`` (s; ``None``: the configuration's own rule)."""
        step = None if step is None else jnp.asarray(step, self.dtype)
        return compiled_chunk(self.config, self.devices)(setup.nameless(), trace.nameless(),
                                                         roads, step)
