"""A run's plan: the setups cast, the method resolved and the step chosen, before any chunk."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import equinox as eqx
import jax
import numpy as np

from .._constants import ROAD_NODE_BYTES, SIDE_BY_SIDE_ROAD_BYTES
from .._errors import InputError
from .._host import usable_cores
from .._setup import Setup
from ..inputs import (
    LapTrace,
)
from ..models import build_model
from ._accuracy import (
    PILOT_SEEDS,
    StepChoice,
    choose_step,
    pilot_start,
    seed_exposure,
)
from ._batching import in_lockstep
from ._executor import Job, compiled_chunk, compiled_roads, road_key, setup_lanes, solve_jobs
from ._lawson import Lawson4
from ._linear_rk4 import LinearRK4, is_exactly_linear
from ._methods import RK4
from ._solver import SolverConfig, choose_solver
from ._spec import BatchConfig
from ._stability import setup_stability_bound


def is_traced(tree) -> bool:
    """Whether a transformation (grad, jit, vmap) is tracing through ``tree``.

    The driver's only use of it: reverse mode through diffrax's checkpointed loop inside
    ``shard_map`` is not supported by equinox, so a traced setup runs on one device, and
    per-seed warnings wait for concrete values.
    """
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def anonymous(setup: Setup, trace: LapTrace) -> tuple[Setup, LapTrace]:
    """The setup and trace without their names, which are static and would key the jit.

    Two setups equal but for their name then share one compiled function (a sweep over TOML
    variants of one model compiles once).
    """
    return setup.nameless(), trace.nameless()


def seed_indices(seeds) -> np.ndarray:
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


def model_structure(setup: Setup):
    """The setup's model with shapes for arrays: enough for its static structure (contact
    law, damper laws, stops) without computing it."""
    return eqx.filter_eval_shape(build_model, setup)


def resolve_method(setup: Setup, cfg: SolverConfig) -> SolverConfig:
    """``cfg`` with ``method="auto"`` resolved for a setup: :func:`choose_solver` of its model
    structure and RK4's stable step on it (``safety`` times the bound).

    Example:
        >>> import hics_jax
        >>> from hics_jax.engine._plan import resolve_method
        >>> [resolve_method(hics_jax.load_setup(n), hics_jax.SolverConfig()).solver
        ...  for n in ("bs19-passive", "bs19-passive-linear", "bs19-his")]
        [RK4(), LinearRK4(), Lawson4()]
    """
    if not cfg.auto:
        return cfg
    stable = cfg.safety * float(setup_stability_bound(setup, cfg.using(RK4())))
    return cfg.using(choose_solver(model_structure(setup), stable))


def check_linear(setup: Setup, cfg: SolverConfig) -> None:
    """Refuse :class:`LinearRK4` for a setup that is not exactly linear (a static property,
    so this holds for a traced setup too)."""
    if isinstance(cfg.solver, LinearRK4) and not is_exactly_linear(model_structure(setup)):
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


def kinks(setup: Setup) -> tuple[bool, bool]:
    """Whether the setup's equations have a kink where a tyre lifts (a unilateral contact
    law) and where a wheel meets its bump stop (travel stops)."""
    model = model_structure(setup)
    return model.tyre.contact != "linear", model.stops is not None


def job_step(cfg: BatchConfig, choice: StepChoice) -> tuple[BatchConfig, float | None]:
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
    if (choice.rule == "fixed" and choice.step is not None and solver.chooses_step
            and not solver.adaptive and choice.step >= solver.dt_min):
        return dataclasses.replace(cfg, solver=dataclasses.replace(solver, dt=None)), choice.step
    return cfg, None


def _confirmed_choice(setup_c, anon, cfg: BatchConfig, requested: SolverConfig, master_seed,
                      chunk: int | None, progress: bool | None = None,
                      label: str = "", solve_fn=None, roads_fn=None,
                      cache=None) -> tuple[BatchConfig, StepChoice]:
    """The pilot's step for the resolved method, with ``"auto"``'s stiff choice checked.

    Lawson RK4 propagates the linearisation exactly and every departure from it explicitly.
    Where tyres lift often or dampers work past their knees (a very rough road, a stiff
    roll damping on a lap), that rest is stiff too and Lawson RK4 needs steps below RK4's
    stability bound, or holds no step at all (``bs19-his`` on class E: no rung down to
    0.06 ms within 0.1%). RK4 at its own bound then holds the tolerance: ``"auto"`` tries
    it and keeps the larger step that holds. Where Lawson RK4 diverged even on its finest
    rungs, RK4 is not tried.
    """
    lifts, stops = kinks(setup_c)

    def exposure(metrics):
        return seed_exposure(metrics, lifts, stops)

    solve_fn = compiled_chunk if solve_fn is None else solve_fn
    roads_fn = compiled_roads if roads_fn is None else roads_fn

    solves: dict = {}  # per method, its pilot's solves by step (a ladder run again reuses)

    def pilot(c, against=None, stop_below=None):
        return choose_step(*anon, c, master_seed, 1, solve_fn, roads_fn, road_key(c), chunk,
                           progress, label, against=against, exposure=exposure, cache=cache,
                           stop_below=stop_below,
                           solved=solves.setdefault(type(c.solver.solver), {}))

    lawson_vs_rk4 = requested.auto and isinstance(cfg.solver.solver, Lawson4)
    rk4 = dataclasses.replace(cfg, solver=cfg.solver.using(RK4())) if lawson_vs_rk4 else None
    if lawson_vs_rk4 and cfg.solver.metric_tol is not None:
        # RK4's largest step: its first rung. Lawson RK4's ladder stops once its step can no
        # longer pass it (on a lap its finest rungs are most of the pilot's cost), and RK4's
        # own ladder runs; only if RK4 then needs a smaller step does Lawson RK4's go on.
        h_rk4 = pilot_start(rk4.solver.safety * float(setup_stability_bound(setup_c,
                                                                            rk4.solver)),
                            float(cfg.duration))
        # (Where RK4 does not hold there, the choice is made as if the ladder had not
        # stopped: Lawson RK4's whole ladder, RK4 checked against it.)
        choice = pilot(cfg, stop_below=h_rk4)
        if choice.rule == "pilot stopped":
            alt = pilot(rk4)
            if alt.rule == "pilot" and alt.step >= h_rk4 * (1 - 1e-9):
                return rk4, alt
            choice = pilot(cfg)
    else:
        choice = pilot(cfg)
    if not lawson_vs_rk4:
        return cfg, choice
    if choice.rule == "pilot failed" and not math.isfinite(choice.error):
        # its finest rungs diverged, not just missed the tolerance: the car does, and RK4's
        # ladder (from a step far smaller) would only spend minutes showing it again
        return cfg, choice
    if choice.rule == "pilot" and choice.step > cfg.solver.safety * setup_stability_bound(
            setup_c, rk4.solver):
        return cfg, choice  # beyond RK4's stable step: Lawson RK4's case (the paper's HIS)
    # Where Lawson RK4 held a step, RK4 must hold a larger one to win: its rungs down to
    # Lawson RK4's step are each checked against Lawson RK4's finest pilot solve, with no
    # finer rung of their own (one solve instead of four).
    # Where Lawson RK4 held none, RK4's own ladder.
    alt = pilot(rk4, against=cfg if choice.rule == "pilot" else None)
    if alt.rule == "pilot" and (choice.rule != "pilot" or alt.step >= choice.step):
        return rk4, alt
    return cfg, choice


def batches_setups(batch_setups: bool | None) -> bool:
    """Whether several setups run as one batch (``None``: on an accelerator, not on a CPU).

    On a CPU a lane costs about the same batched or not (XLA's CPU loops are per element),
    while each batch size compiles a program of its own: batching measured from slower to
    somewhat faster there (docs/solver.md). A GPU's per-step cost is its launches, which
    batching pays once.
    """
    if batch_setups is None:
        return jax.default_backend() != "cpu"
    return bool(batch_setups)


def pilot_together(runs, master_seed, pilot_chunk, progress, scenario_name,
                    together: bool, step_cache, threads: int = 1) -> dict:
    """Every run's resolved configuration and step choice: one after another, or (with
    ``together``) the pilots of all setups in lockstep (engine/_batching.py), each round of
    their ladders one batched solve."""
    def task(i):
        setup, setup_c, man, cfg = runs[i]

        def choose(solve):
            requested = cfg.solver
            resolved = dataclasses.replace(cfg, solver=resolve_method(setup_c, requested))
            _check_forced_step(setup_c, resolved.solver)
            compiled = compiled_chunk
            if solve is not None:
                def compiled(c, n_dev):
                    return lambda su, tr, roads, step: solve((Job(su, tr, c, step), roads, n_dev))
            # The pilot on one device: split over two, its 4 seeds only wait on each other
            # (two CPU devices ran the HIS lap's pilot no faster than one), and its step
            # cannot depend on the device count. A one-device run shares the pilot's
            # compiled function, as its chunk is the pilot's shape.
            return _confirmed_choice(setup_c, anonymous(setup_c, man), resolved, requested,
                                     master_seed, pilot_chunk,
                                     progress if solve is None else False,
                                     f"{setup.name} {scenario_name}", solve_fn=compiled,
                                     roads_fn=roads_of, cache=step_cache)
        return choose

    memo: dict = {}

    def roads_of(key, n_dev, dtype):
        gen = compiled_roads(key, n_dev, dtype)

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
        for n_dev in {r[2] for r in reqs}:
            mine = [i for i, r in enumerate(reqs) if r[2] == n_dev]
            solved = solve_jobs([reqs[i][0] for i in mine], [reqs[i][1] for i in mine],
                                n_dev, setup_lanes(len(runs)), threads)
            for i, out in zip(mine, solved, strict=True):
                outs[i] = out
        return outs

    return dict(enumerate(in_lockstep([task(i) for i in range(len(runs))], solve_all)))


# Setups solved side by side on a CPU: at most this many threads (a run's loop is one
# core's work, XLA's CPU loops being per element, so a second setup fills a second core;
# past a handful of cores a study's own shape, not the pool, limits it)
MAX_SIDE_BY_SIDE = 8
# ... and only while every thread's roads (a chunk's, in float64) stay under
# SIDE_BY_SIDE_ROAD_BYTES (hics_jax/_constants.py)


def side_by_side(workers: int | None, n_setups: int, traced: bool, together: bool,
                 chunk: int, cfgs) -> int:
    """How many setups of one call are solved at once, each in a thread of its own.

    ``workers=None``: on a CPU, as many as it has cores (at most :data:`MAX_SIDE_BY_SIDE`,
    and one where a thread's roads, ``chunk`` seeds of the longest road in ``cfgs``, would
    pass :data:`SIDE_BY_SIDE_ROAD_BYTES`); on an accelerator one (its setups batch instead,
    :func:`batches_setups`). Always one for a single setup, a setup being differentiated,
    or setups batched together. Each setup's numbers are those of its run alone, bitwise:
    the threads run the same programs on the same data.

    Example:
        >>> from types import SimpleNamespace as NS
        >>> short = [NS(road_length=610.0, road=NS(dx=0.05))]
        >>> side_by_side(2, 5, False, False, 12, short), side_by_side(2, 1, False, False, 12, short)
        (2, 1)
        >>> side_by_side(None, 5, False, False, 12, short) >= 1
        True
    """
    if n_setups < 2 or traced or together:
        return 1
    if workers is not None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise InputError(f"workers: must be a positive integer, got {workers!r}")
        return min(workers, n_setups)
    if jax.default_backend() != "cpu":
        return 1
    roads = max(c.road_length / c.road.dx for c in cfgs) * ROAD_NODE_BYTES * chunk
    if roads > SIDE_BY_SIDE_ROAD_BYTES:
        return 1
    return max(1, min(usable_cores(), MAX_SIDE_BY_SIDE, n_setups))


def device_count(devices: int | None, traced: bool, n_seeds: int) -> int:
    n_local = len(jax.local_devices())
    n_dev = n_local if devices is None else int(devices)
    # Reverse mode through a checkpointed diffrax loop inside shard_map is not supported
    # by equinox (yet): a traced setup stays on one device. A run of no more seeds than the
    # pilot's stays on one too: per-step overheads rule there, so two CPU devices are no
    # faster, and it reuses the pilot's compiled function.
    if traced or n_seeds <= PILOT_SEEDS:
        return 1
    return max(1, min(n_dev, n_local))


@dataclass(frozen=True)
class RunLayout:
    """How a run's seeds are laid out: the same for every setup of the run.

    Attributes:
        seeds: the seed indices.
        master_seed: the study's master seed.
        devices: local devices a chunk is split over.
        chunk: seeds a chunk.
        pilot_chunk: the shape of the pilot's batch (None: the pilot's own, on one device).
        progress: the run's ``progress`` (tqdm bars on stderr).
        together: several setups run as one batch (:func:`batches_setups`).
        threads: how many of a batched run's calls run side by side, one a thread (on a
            CPU its cores, by the rule of :func:`side_by_side`; otherwise one).
    """

    seeds: np.ndarray
    master_seed: int
    devices: int
    chunk: int
    pilot_chunk: int | None
    progress: bool | None
    together: bool
    threads: int = 1


@dataclass(frozen=True)
class RunPlan:
    """One setup's run, fixed once before any chunk: what its solves take, and why.

    Attributes:
        name: the run's label (``"<setup> <scenario>"``), for bars and warnings.
        setup: the setup, cast to the run's dtype (with its name, for the results).
        job: what a chunk solves (the setup and trace nameless, the resolved
            configuration, the run-time step).
        choice: the step choice and its rule (:class:`StepChoice`).
        lifts, stops: whether the setup's equations have a kink where a tyre lifts and
            where a wheel meets its bump stop (the per-seed check's business).
        stable_step: the method's stable step times its safety (s; inf where it has no
            explicit bound), computed once.
    """

    name: str
    setup: Setup
    job: Job
    choice: StepChoice
    lifts: bool
    stops: bool
    stable_step: float

    @property
    def config(self) -> BatchConfig:
        return self.job.config


def plan_runs(runs, layout: RunLayout, scenario_name: str, traced: bool,
              step_cache) -> list[RunPlan]:
    """Every run's :class:`RunPlan`: the method resolved and the step chosen (the pilots of
    several setups in lockstep where ``layout.together``), or, for a setup being
    differentiated (``traced``: no values for a pilot), the a-priori rule."""
    for _, setup_c, _, cfg in runs:  # before any solve: a structural refusal costs nothing
        check_linear(setup_c, cfg.solver)
    piloted = {} if traced else pilot_together(
        runs, layout.master_seed, layout.pilot_chunk, layout.progress, scenario_name,
        layout.together, step_cache, layout.threads)
    plans = []
    for i, (setup, setup_c, man, cfg) in enumerate(runs):
        if traced:
            if cfg.solver.auto:
                # linearity is structural, so it is known under a trace too (stiffness is
                # not; the a-priori rule keeps either method stable, with RK4's region)
                cfg = dataclasses.replace(cfg, solver=cfg.solver.using(
                    choose_solver(model_structure(setup_c), None)))
            choice = StepChoice(None, None, "fixed" if cfg.solver.dt else (
                "adaptive" if cfg.solver.adaptive else "a-priori"), cfg.solver.metric_tol)
            lifts = stops = False
            h_stable = math.inf
        else:
            cfg, choice = piloted[i]
            lifts, stops = kinks(setup_c)
            solver = cfg.solver
            h_stable = math.inf
            if choice.rule == "pilot" and (lifts or stops) and solver.stability_limit:
                h_stable = solver.safety * float(setup_stability_bound(setup_c, solver))
        run_cfg, step = job_step(cfg, choice)
        plans.append(RunPlan(f"{setup.name} {scenario_name}", setup_c,
                             Job(*anonymous(setup_c, man), run_cfg, step), choice, lifts, stops,
                             h_stable))
    return plans
