"""The engine's default settings, per model: step chosen, error bound, seeds/s, gradient cost.

    XLA_FLAGS=--xla_force_host_platform_device_count=2 \\
        python benchmarks/default_race.py [--seeds 256] [--duration 24] [--models ...]

For each model: the first ``simulate`` (compile, step pilot, solve) and a second one of the
same case (compiled, step remembered) are timed apart; seeds/s is the second's, and the
second's roads and solve are also timed apart (``roads_s``, ``solve_s``); the second call and
the Numba peer's run are also given per CPU second of the process (``seeds_per_cpu_s``,
every thread), which the shared box's other tenants do not add to; ``--pairs N`` also
alternates the engine's call and the peer's N times and gives the ratio per pair (its
median moves far less than one run of each, a minute apart, on a shared box);
``--peer-metrics bounce`` races a peer that keeps one output metric instead of all 30;
``--his-pairs N`` alternates the HIS's call and the passive car's N times and gives their
throughput ratio per pair (``his_over_passive``; its ``engine_seeds_per_s`` is the HIS's). The
gradient cost is ``value_and_grad`` of a mean metric with respect to two setup parameters
over the forward pass, both jitted on one device at the step the default chose (timed after
a warm-up call, ``block_until_ready``; 7 interleaved repeats, best of each). Prints JSON;
benchmarks/README.md reads it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import hics_jax as h
from hics_jax.engine import BatchConfig, Executor, compiler_options, prepare, solve_batch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def _timed(fn, *a):
    t = time.perf_counter()
    out = jax.block_until_ready(fn(*a))
    return out, time.perf_counter() - t


def _cpu_timed(fn, *a):
    """``(out, wall s, CPU s)``: the CPU time of every thread of this process, which the
    box's other tenants do not add to, so on a shared box it moves less than the wall."""
    t, c = time.perf_counter(), time.process_time()
    out = jax.block_until_ready(fn(*a))
    return out, time.perf_counter() - t, time.process_time() - c


def numba_peer(name: str, seeds: int, duration: float, metrics: str = "all"):
    """The Numba RK4 peer (benchmarks/_problem.py) on the same linear-tyre bench model, at
    its own best step: the largest RK4 step that the engine's pilot shows to hold the
    tolerance (the peer's arithmetic is the engine's RK4 to rounding), or RK4's stable step
    where that binds first (the HIS). ``metrics="bounce"``: the peer keeps one output metric
    (the bounce's two integrals) instead of all 30. Returns its figures and its compiled run
    (no args)."""
    import _problem as P

    sc = h.ConstantSpeed(duration=duration)
    best = h.simulate(P.bench_setup(name), sc, 4, progress=False,
                      solver=h.SolverConfig(method="rk4")).step
    prob = P.export_model(name, duration=duration)
    road = P.export_roads(prob, list(range(seeds)))
    P.numba_run(prob, road, dt=best["step"], duration=0.05, metrics=metrics)  # compile

    def run():
        return P.numba_run(prob, road, dt=best["step"], metrics=metrics)

    _, wall, cpu = _cpu_timed(run)
    return {"model": "bench (linear tyres)", "rk4_step": best, "seeds_per_s": seeds / wall,
            "seeds_per_cpu_s": seeds / cpu, "metrics": metrics,
            "threads": int(os.environ.get("NUMBA_NUM_THREADS", os.cpu_count()))}, run


def paired_ratios(engine, peer, seeds: int, pairs: int) -> dict:
    """The engine's seeds/s over the peer's, from ``pairs`` back-to-back pairs of runs (the
    order alternating), so that a change of the shared box's load hits both runs of a pair
    alike: the median, min and max of the per-pair ratios, in wall and in CPU time."""
    wall, cpu, eng = [], [], []
    for i in range(pairs):
        order = (engine, peer) if i % 2 == 0 else (peer, engine)
        t = {}
        for fn in order:
            _, w, c = _cpu_timed(fn)
            t[fn] = (w, c)
        wall.append(t[peer][0] / t[engine][0])
        cpu.append(t[peer][1] / t[engine][1])
        eng.append(seeds / t[engine][0])

    def spread(xs):
        return {"median": float(np.median(xs)), "min": min(xs), "max": max(xs), "n": len(xs)}

    return {"ratio_wall": spread(wall), "ratio_cpu": spread(cpu), "engine_seeds_per_s":
            spread(eng)}


def roads_and_solve(setup, sc, seeds: int, res, chunk: int = 256) -> dict:
    """The second call's two parts timed apart, with the engine's public compiled programs
    (:class:`hics_jax.engine.Executor`, every device) in chunks as the driver takes them:
    generating the roads, and solving on them. The Numba peer is handed its roads, so its
    seeds/s compares with the solve's. Each chunk's roads are generated in new memory (the
    driver writes a later chunk's into the last one's table, a little faster)."""
    setup_c, trace = prepare(setup, sc)
    # the method the default resolved to, as the run's own configuration holds it
    cfg = BatchConfig.for_trace(trace, h.RoadSpec(), h.SolverConfig(method=res.solver))
    n_dev = len(jax.local_devices())
    chunk = max(n_dev, min(chunk, seeds) // n_dev * n_dev)
    ex = Executor(cfg, devices=n_dev)
    step = res.step["step"]
    idx = [jnp.arange(c, c + chunk) for c in range(0, seeds, chunk)]
    table = jax.block_until_ready(ex.roads(idx[0]))
    jax.block_until_ready(ex(setup_c, trace, table, step))  # compiled already: a check
    t = time.perf_counter()
    for i in idx:
        table = jax.block_until_ready(ex.roads(i))
    t_roads = time.perf_counter() - t
    # the solve of each chunk on one table: a fixed-step solve costs the same whatever its
    # seeds
    t = time.perf_counter()
    for _ in idx:
        jax.block_until_ready(ex(setup_c, trace, table, step))
    t_solve = time.perf_counter() - t
    n = chunk * len(idx)
    return {"roads_s": t_roads, "solve_s": t_solve, "solve_seeds_per_s": n / t_solve,
            "chunk": chunk}


def race(name: str, seeds: int, duration: float, grad_seeds: int, numba: bool = False,
         bench: bool = False, pairs: int = 0, peer_metrics: str = "all") -> dict:
    if bench:
        import _problem as P

        setup = P.bench_setup(name)
    else:
        setup = h.load_setup(name)
    sc = h.ConstantSpeed(duration=duration)
    _, first = _timed(lambda: h.simulate(setup, sc, seeds, progress=False).metrics)
    res, second, second_cpu = _cpu_timed(lambda: h.simulate(setup, sc, seeds, progress=False))
    out = {"solver": res.solver, "step": res.step, "first_call_s": first,
           "second_call_s": second, "seeds_per_s": seeds / second,
           "seeds_per_cpu_s": seeds / second_cpu, "seeds": seeds,
           "devices": len(jax.local_devices())}
    out |= roads_and_solve(setup, sc, seeds, res)
    print(json.dumps({name: out}), flush=True)
    if numba:
        out["numba"], peer = numba_peer(name, seeds, duration, peer_metrics)
        if pairs:
            out["paired"] = paired_ratios(
                lambda: h.simulate(setup, sc, seeds, progress=False), peer, seeds, pairs)
        print(json.dumps({name: out}), flush=True)
    if not grad_seeds:
        return out
    # gradient cost at the chosen discretisation
    solver = h.SolverConfig(method=res.solver, dt=res.step["step"])
    s_c, trace = prepare(setup, sc)
    cfg = BatchConfig.for_trace(trace, None, solver)
    idx, ms = jnp.arange(grad_seeds), jnp.asarray(0)
    def where(s):
        return s.vehicle.m, s.vehicle.a1

    def f(p):
        s = eqx.tree_at(where, s_c, p)
        return jnp.mean(solve_batch(s, trace, idx, ms, cfg).metrics["pitch_std"])

    p0 = where(s_c)
    # built as the library builds its programs (the optimiser's step is one of them)
    fwd = jax.jit(f, compiler_options=compiler_options())
    vg = jax.jit(jax.value_and_grad(f), compiler_options=compiler_options())
    for fn in (fwd, vg):
        _timed(fn, p0)
    t_f = t_g = float("inf")
    for _ in range(7):  # interleaved, so that a change of the box's load hits both alike
        t_f, t_g = min(t_f, _timed(fwd, p0)[1]), min(t_g, _timed(vg, p0)[1])
    out |= {"grad_seeds": grad_seeds, "forward_s": t_f, "value_and_grad_s": t_g,
            "grad_over_forward": t_g / t_f}
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, default=256)
    p.add_argument("--grad-seeds", type=int, default=16)
    p.add_argument("--duration", type=float, default=24.0)
    p.add_argument("--models", default="bs19-passive-linear,bs19-passive,bs19-his")
    p.add_argument("--numba", action="store_true",
                   help="race the Numba peer too (on the bench models: linear tyres)")
    p.add_argument("--pairs", type=int, default=0,
                   help="with --numba: this many alternating engine/peer pairs, ratio per pair")
    p.add_argument("--peer-metrics", choices=("all", "bounce"), default="all",
                   help="with --numba: the peer integrates all 30 metrics, or the bounce's alone")
    p.add_argument("--his-pairs", type=int, default=0,
                   help="this many alternating bs19-his/bs19-passive calls (after the races), "
                        "their throughput ratio per pair")
    p.add_argument("--no-grad", action="store_true")
    args = p.parse_args(argv)
    h.enable_x64()
    out = {"load": os.getloadavg(), "models": {}}
    for name in args.models.split(","):
        out["models"][name] = race(name, args.seeds, args.duration,
                                   0 if args.no_grad else args.grad_seeds, args.numba,
                                   bench=args.numba, pairs=args.pairs,
                                   peer_metrics=args.peer_metrics)
    if args.his_pairs:
        sc = h.ConstantSpeed(duration=args.duration)
        setups = {n: h.load_setup(n) for n in ("bs19-his", "bs19-passive")}
        calls = {n: (lambda s=s: h.simulate(s, sc, args.seeds, progress=False))
                 for n, s in setups.items()}
        for fn in calls.values():  # compiled and the step chosen, if the races did not
            fn()
        # HIS throughput over the passive car's = the passive's time over the HIS's
        out["his_over_passive"] = paired_ratios(calls["bs19-his"], calls["bs19-passive"],
                                                args.seeds, args.his_pairs)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
