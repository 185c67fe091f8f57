"""The per-seed accuracy check after a run: seeds the pilot does not speak for, solved again."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ._accuracy import (
    INTEGRALS,
    PILOT_SEEDS,
    _pilot_bar,
    check_seeds,
    coarser_check,
    pilot_seeds,
    pilot_start,
    seed_exposure,
    seed_ladder,
    seeds_to_check,
)
from ._batching import in_lockstep
from ._core import BatchSolution
from ._executor import Job, _setups_key, run_chunks
from ._plan import RunLayout, RunPlan


def checked_seeds(plan: RunPlan, out: BatchSolution, layout: RunLayout, solve_seeds=None):
    """The run's solution with every seed the pilot does not speak for checked by itself
    (``engine/_accuracy.py``: seeds more exposed to the kinks than the pilot's, or every seed
    on a kink where the check is coarse, solved again at another step and refined where
    their own estimate misses), and the counts for the
    run's ``step`` record: ``seeds_checked``, ``seeds_refined`` (solved again at a finer
    step, which they keep) and ``seeds_unconverged`` (no step of :func:`seed_ladder` held).

    ``solve_seeds(job, seeds)`` solves some of the run's seeds (default
    :func:`_solve_seeds` on ``layout``; :func:`check_runs` passes one that batches the
    requests of several setups).
    """
    cfg, choice, idx = plan.config, plan.choice, layout.seeds
    lifts, stops = plan.lifts, plan.stops
    found = dict(seeds_checked=0, seeds_refined=0, seeds_unconverged=0)
    if not (lifts or stops):
        return out, found
    metrics = {k: np.asarray(v) for k, v in out.metrics.items()}
    h, duration = float(choice.step), float(cfg.duration)
    solver = cfg.solver
    h_check = coarser_check(h, pilot_start(plan.stable_step, duration), duration)
    rows = np.flatnonzero((np.asarray(out.status) == 0) & seeds_to_check(
        seed_exposure(metrics, lifts, stops), np.asarray(idx), choice.exposure,
        h_check is not None))
    if len(rows) == 0:
        return out, found
    solved = {}
    bar = _pilot_bar(layout.progress, plan.name, f"checking {len(rows)} seeds")

    if solve_seeds is None:
        def solve_seeds(job, seeds):
            return _solve_seeds(job, seeds, layout)

    def solve(sub, step):
        sol = solve_seeds(plan.job._replace(step=step), idx[rows[sub]])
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
# for a per-seed check: about what compiling a new batch shape costs on a CPU, at about a
# microsecond a seed-step and core for the paper's cars.
PAD_SEED_STEPS = 10_000_000


def _pads_whole_chunk(n_seeds: int, chunk: int, steps: int) -> bool:
    """Whether ``n_seeds`` seeds to check are solved in whole chunks of the run, the last
    one padded (the run's compiled program), rather than their rest in a shape of its own:
    while the padded seeds' ``steps`` cost less than a compile would (:data:`PAD_SEED_STEPS`).
    A small run pads (the 20-seed study would otherwise compile a shape for each of its cars
    and scenarios); one chunk of 4,096 seeds does not (the passive car's few hundred checked
    seeds would be solved as 4,096 at 1.5 times the run's steps).

    Example:
        >>> _pads_whole_chunk(72, 256, 7362), _pads_whole_chunk(344, 4096, 9000)
        (True, False)
    """
    padded = (chunk - n_seeds % chunk) % chunk
    return padded * steps <= PAD_SEED_STEPS


def _solve_seeds(job: Job, seeds: np.ndarray, layout: RunLayout) -> BatchSolution:
    """``job`` on some of the run's seeds: a few in groups of the pilot's batch on one device
    (the pilot's compiled programs, no new compile), many in the run's chunks (a batch of a
    few seeds runs far slower per seed than a chunk of hundreds)."""
    cfg, step, chunk, n_dev = job.config, job.step, layout.chunk, layout.devices
    master_seed = layout.master_seed
    if len(seeds) > max(PILOT_SEEDS, chunk // 16):
        # The run's chunks, and the rest padded to one more of them where the padding costs
        # less than a compile (_pads_whole_chunk: the run's own program, compiled already),
        # else in a multiple of an eighth of a chunk: at most eight more shapes to compile,
        # and at most an eighth of a chunk padded. (The 20-seed study's chunks of 4 left
        # rests of 1-3 seeds, a program each: 4 of its 14.)
        pad_whole = _pads_whole_chunk(len(seeds), chunk, math.ceil(cfg.duration / step))
        whole = len(seeds) // chunk * chunk
        step_c = chunk if pad_whole else max(n_dev, chunk // 8 // n_dev * n_dev)
        parts = []
        if whole:
            parts.append(run_chunks([job], seeds[:whole], master_seed, n_dev, chunk, False,
                                    False, "")[0])
        if whole < len(seeds):
            rest = -(-(len(seeds) - whole) // step_c) * step_c
            parts.append(run_chunks([job], seeds[whole:], master_seed, n_dev, rest, False,
                                    False, "")[0])
        return jax.tree_util.tree_map(lambda *a: np.concatenate([np.asarray(x) for x in a]),
                                      *parts)
    # groups of the pilot's batch on one device: the pilot's solve and road generator
    return run_chunks([job], seeds, master_seed, 1, len(pilot_seeds(1, layout.pilot_chunk)),
                      False, False, "", into=False)[0]


def check_runs(plans, outs, layout: RunLayout) -> list:
    """:func:`checked_seeds` for every piloted run of a call: ``(solution, counts)`` per plan
    (counts ``None`` where the step was not piloted, so nothing is checked).

    With ``layout.together``, the runs' checks go in lockstep (engine/_batching.py): each
    round, the seeds that the setups of one structure ask for at one step are solved as one
    batch of setups over the union of those seeds (:func:`_solve_together`). A check's later rungs
    solve one or two seeds over the whole run at an eighth of its step, where a loop's cost
    is its per-step overhead, which the batch then pays once for all the setups.

    Where the run's calls go side by side (``layout.threads`` > 1, a CPU), so do its checks,
    each setup's in a thread of its own, without a lockstep: the setups' checks are mostly
    at steps of their own, which no batch shares, and a round would wait for the setup
    whose ladder goes finest (20 HIS lap setups: 74 s against 86 s, warm).
    """
    todo = [i for i, p in enumerate(plans) if p.choice.rule == "pilot"]
    found = [(out, None) for out in outs]
    if not layout.together or len(todo) < 2:
        for i in todo:
            found[i] = checked_seeds(plans[i], outs[i], layout)
        return found

    quiet = dataclasses.replace(layout, progress=False)  # no bars from the threads
    if layout.threads > 1:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(min(layout.threads, len(todo)),
                                thread_name_prefix="hics-check") as pool:
            for i, res in zip(todo, pool.map(lambda i: checked_seeds(plans[i], outs[i], quiet),
                                             todo), strict=True):
                found[i] = res
        return found

    def task(i):
        return lambda solve: checked_seeds(plans[i], outs[i], quiet,
                                           solve_seeds=lambda *req: solve(req))

    for i, res in zip(todo, in_lockstep([task(i) for i in todo],
                                        lambda reqs: _solve_together(reqs, layout)),
                      strict=True):
        found[i] = res
    return found


def _solve_together(requests, layout: RunLayout) -> list:
    """One round of lockstep checks: ``requests`` of ``(job, seeds)``. Jobs that can
    share a batched program (:func:`~hics_jax.engine._executor.solve_jobs`' key) at the same
    step are solved together on the union of their seeds, in chunks of the pilot's batch or
    the run's chunk; a job alone, or a union larger than a chunk, as by itself."""
    groups: dict = {}
    for r, (job, _) in enumerate(requests):
        # at one step only: a batch runs to its finest member's step count, and the rungs of
        # setups whose steps differ would all pay the finest one's (a study's 100 setups, a
        # third of a million steps a round over every lane)
        key = _setups_key(job)
        groups.setdefault(("alone", r) if key is None else (*key, job.step), []).append(r)
    outs = [None] * len(requests)
    small = len(pilot_seeds(1, layout.pilot_chunk))
    for members in groups.values():
        union = np.unique(np.concatenate([np.asarray(requests[r][1]) for r in members]))
        chunk = small if len(union) <= small else layout.chunk
        if len(members) == 1 or len(union) > chunk or layout.devices != 1:
            for r in members:
                outs[r] = _solve_seeds(*requests[r], layout)
            continue
        sols = run_chunks([requests[r][0] for r in members], union, layout.master_seed, 1,
                          chunk, False, True, "", into=False)
        for r, sol in zip(members, sols, strict=True):
            at = np.searchsorted(union, np.asarray(requests[r][1]))
            outs[r] = jax.tree_util.tree_map(lambda a, at=at: np.asarray(a)[at], sol)
    return outs
