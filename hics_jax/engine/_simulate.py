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

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Int

from .._concrete import concrete_float
from .._errors import InputError
from .._setup import Setup
from ..inputs import ConstantSpeed, Lap, check_road_inputs
from ._accuracy import (
    PILOT_SEEDS,
)
from ._core import STATUS_OK, prepare
from ._executor import run_chunks
from ._plan import (
    RunLayout,
    batches_setups,
    device_count,
    is_traced,
    plan_runs,
    seed_indices,
    side_by_side,
)
from ._results import Results
from ._seed_check import check_runs
from ._solver import SolverConfig
from ._spec import BatchConfig, RoadSpec
from ._step_cache import StepCache, enclosing_step_cache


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
    step_cache: StepCache | None = None,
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
        step_cache: where the step pilot's choice is remembered, so that another run of
            the same case takes the same step without one (a :class:`StepCache`; default:
            the enclosing ``with StepCache(...):`` block's, else a fresh one in memory).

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
                          devices=devices, progress=progress, step_cache=step_cache)[0]


def simulate_setups(
    setups,
    scenario: ConstantSpeed | Lap | None = None,
    seeds: int | Int[Array, " S"] | np.ndarray = 20,
    *,
    batch_setups: bool | None = None,
    workers: int | None = None,
    **kwargs,
) -> list[Results]:
    """:func:`simulate` for several setups on the same seeds.

    The roads depend on the seeds, the road spec and the distance driven, never on the
    setup. Setups solved one after another or batched share each chunk's roads (generated
    once for the setups of one distance; a :class:`Lap` that drives another distance for
    another vehicle gets its own); setups solved side by side (below) each generate their
    own, a few milliseconds against a solve's seconds, so that no thread waits on another.

    With ``batch_setups``, setups of one model structure also run as one batch: their step
    pilots in lockstep, each round of their ladders and each chunk solved in calls over
    setups x seeds, the setups cut into calls by step count (up to 32 a call), and on a CPU
    the calls, and the per-seed checks, side by side. Each setup's numbers are then those of
    its own run to rounding (within 1e-12 relative on the RMS metrics; a kink can carry a
    rounding further, 1e-11 seen in a lap's ``tyre_load_*_min``); without it, bitwise. The
    default batches on an accelerator, where a step's cost is its launches, and not on a
    CPU, where a lane costs about as much batched as not (docs/solver.md).

    Not batched, setups are solved side by side, ``workers`` at a time, each in a thread of
    its own: a run's loop keeps one core busy, so on a CPU a second setup fills a second
    core. Each setup's numbers are those of its own run, bitwise, and the seed checks and
    pilots are its own.

    Args:
        setups: the setups (any mix of models).
        scenario, seeds: as for :func:`simulate`.
        batch_setups: run setups of one structure as one batch (``None``: on a GPU or TPU).
        workers: setups solved at once, not batched, or a batch's calls and checks run at
            once (``None``: on a CPU one per core, up to 8, unless a chunk's roads are
            large; on an accelerator one).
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
    return _simulate_many(list(setups), scenario, seeds, batch_setups=batch_setups,
                          workers=workers, **kwargs)


def _simulate_many(setups, scenario, seeds, *, master_seed=0, road=None, solver=None,
                   chunk_size=256, dtype=None, n_save=0, devices=None, progress=None,
                   batch_setups=False, step_cache=None, workers=1):
    scenario = ConstantSpeed() if scenario is None else scenario
    road = RoadSpec() if road is None else road
    solver = SolverConfig() if solver is None else solver
    idx = seed_indices(seeds)
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise InputError(f"chunk_size: must be a positive integer, got {chunk_size!r}")
    if not setups:
        raise InputError("setups: expected at least one setup")
    runs = [_prepared(setup, scenario, road, solver, dtype, n_save) for setup in setups]
    # one cache for the run's pilots (a stiff setup's RK4 pilot reads Lawson RK4's reference)
    step_cache = enclosing_step_cache() if step_cache is None else step_cache
    return _solved(runs, scenario, idx, int(master_seed), chunk_size, n_save, devices,
                   progress, batch_setups, step_cache, workers)


def _prepared(setup, scenario, road, solver, dtype, n_save):
    """One setup's run before any solve: ``(setup, cast setup, trace, configuration)``, its
    inputs checked (every setup of a call is, before the first solve)."""
    setup_c, man = prepare(setup, scenario, dtype)
    wheelbase = concrete_float(setup_c.vehicle.wheelbase, "road margin (vehicle wheelbase)")
    if not wheelbase < road.margin:
        raise InputError(f"road margin: {road.margin} m must exceed the wheelbase {wheelbase} m")
    check_road_inputs(road, float(man.distance), wheelbase)
    return setup, setup_c, man, BatchConfig.for_trace(man, road, solver, n_save)


def _solved(runs, scenario, idx, master_seed, chunk_size, n_save, devices, progress,
            batch_setups, step_cache, workers):
    """The prepared ``runs`` (:func:`_prepared`) solved: planned, run in chunks and checked,
    side by side in threads where :func:`side_by_side` says so."""
    setups = [r[0] for r in runs]
    traced = any(is_traced(r[1]) for r in runs)
    n_dev = device_count(devices, traced, len(idx))
    chunk = max(n_dev, (min(chunk_size, len(idx)) + n_dev - 1) // n_dev * n_dev)
    layout = RunLayout(idx, master_seed, n_dev, chunk,
                       chunk if n_dev == 1 else None,  # the shape of the pilot's batch
                       progress, batches_setups(batch_setups) and len(runs) > 1)
    n_threads = side_by_side(workers, len(runs), traced, layout.together, chunk,
                             [r[3] for r in runs])
    if layout.together and n_dev == 1:  # a batched run's calls side by side instead
        layout = dataclasses.replace(layout, threads=side_by_side(
            workers, len(runs), traced, False, chunk, [r[3] for r in runs]))
    if n_threads > 1:
        # each setup its own run, in a thread of its own, prepared once (the cache passed
        # down: a thread does not inherit the enclosing block's)
        by_setup = {id(r[0]): r for r in runs}

        def alone(setup):
            return _solved([by_setup[id(setup)]], scenario, idx, master_seed, chunk_size,
                           n_save, devices, progress, False, step_cache, 1)[0]
        return solved_side_by_side(setups, alone, n_threads)
    plans = plan_runs(runs, layout, scenario.name, traced, step_cache)
    if any(p.job.step is not None for p in plans):
        # A run of fewer seeds than the pilot's batch (so on one device, as the pilot), at a
        # run-time step (the pilot's or a fixed one), is padded up to it, so that it reuses
        # the pilot's compiled function instead of compiling its own shape: seconds saved,
        # for a few padded seeds' milliseconds.
        layout = dataclasses.replace(layout, chunk=max(chunk, PILOT_SEEDS))
    label = setups[0].name if len(setups) == 1 else f"{len(setups)} setups"
    outs = run_chunks([p.job for p in plans], idx, master_seed, n_dev, layout.chunk, progress,
                      layout.together, f"{label} {scenario.name}", threads=layout.threads)
    results = []
    checked = check_runs(plans, outs, layout)
    for setup, plan, (out, found) in zip(setups, plans, checked, strict=True):
        cfg, man = plan.config, plan.job.trace
        step_info = plan.choice.as_json()
        if found is not None:
            step_info.update(found)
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


def solved_side_by_side(setups, solve_one, n_threads: int) -> list:
    """``[solve_one(s) for s in setups]`` on ``n_threads`` threads, in order.

    The first setup of each structure (its model and its static fields) runs before the
    others of that structure, so that its programs are compiled once, not by two threads
    at once; setups of different structures start together.

    Example:
        >>> import hics_jax
        >>> p, h = hics_jax.load_setup("bs19-passive"), hics_jax.load_setup("bs19-his")
        >>> solved_side_by_side([p, h, p], lambda s: s.model, 2)
        ['passive', 'his', 'passive']
    """
    from concurrent.futures import ThreadPoolExecutor

    first, rest, seen = [], [], set()
    for i, s in enumerate(setups):
        key = (s.model, jax.tree_util.tree_structure(s))
        (rest if key in seen else first).append(i)
        seen.add(key)
    out = [None] * len(setups)
    with ThreadPoolExecutor(n_threads, thread_name_prefix="hics-setup") as pool:
        for part in (first, rest):
            for i, res in zip(part, pool.map(lambda i: solve_one(setups[i]), part),
                              strict=True):
                out[i] = res
    return out


def _warn_failures(res: Results) -> None:
    n_bad = int(np.sum(np.asarray(res.status) != STATUS_OK))
    if n_bad:
        warnings.warn(
            f"{res.setup_name}: {n_bad} of {len(res.seeds)} seeds failed (solver status "
            "flagged); they are left out of the aggregates",
            RuntimeWarning,
            stacklevel=4,
        )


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
