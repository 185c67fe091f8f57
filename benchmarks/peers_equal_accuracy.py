"""The peers at equal accuracy: each at the loosest tolerance that holds 0.1% on every metric.

    XLA_FLAGS=--xla_force_host_platform_device_count=2 \\
        python benchmarks/peers_equal_accuracy.py [--duration 6] [--seeds 0,1] [--batch 64]
        [--models ...] [--scipy RK45,LSODA,BDF] [--diffrax tsit5,dopri5,kvaerno5] [--rtols ...]

On the bench models (linear tyres, smooth dampers: ``_problem.bench_setup``), for each peer:
walk its tolerance ladder from loose to tight until every RMS/std metric of every checked seed
is within 0.1% of a Dopri8 reference (rtol 1e-11), then time it there.

- scipy ``solve_ivp``: RK45, and LSODA and BDF (the stiff HIS), one seed at a time (as a
  user calls it), seconds per seed;
- diffrax's stock adaptive solvers through the engine (Tsit5, Dopri5, Kvaerno5: the same
  vector field, diffrax's PID controller), a batch of ``--batch`` seeds, second call timed;
- the engine's default (its own step choice), the same batch.

Prints one JSON line per result and a summary; benchmarks/README.md quotes it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _problem as P

import hics_jax as h

h.enable_x64()
BAR = 1e-3
LADDER = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 3e-7, 1e-7)
REF = dict(method="dopri8", rtol=1e-11, atol=1e-13, dt=1e-4, max_steps_per_second=400_000)


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def err_of(m, ref):
    return float(np.nanmax(np.abs(m / ref - 1.0)))


def engine(setup, sc, seeds, solver):
    def run():
        r = h.simulate(setup, sc, seeds=np.asarray(seeds), solver=solver, progress=False,
                       chunk_size=len(seeds))
        jax.block_until_ready(r.metrics)
        return r

    t0 = time.perf_counter()
    run()
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    r = run()
    return r, first, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--models", default="bs19-passive,bs19-his")
    ap.add_argument("--scipy", default="RK45,LSODA,BDF", help="scipy methods ('' for none)")
    ap.add_argument("--diffrax", default="tsit5,dopri5,kvaerno5", help="diffrax methods")
    ap.add_argument("--rtols", default=",".join(f"{r:g}" for r in LADDER),
                    help="the tolerance ladder, loose to tight")
    a = ap.parse_args(argv)
    ladder = tuple(float(r) for r in a.rtols.split(","))
    seeds = [int(s) for s in a.seeds.split(",")]
    sc = h.ConstantSpeed(duration=a.duration)
    out = {"duration_s": a.duration, "check_seeds": seeds, "batch": a.batch,
           "devices": len(jax.local_devices()), "bar": BAR, "models": {}}
    for name in a.models.split(","):
        setup = P.bench_setup(name)
        ref_res, _, _ = engine(setup, sc, seeds, h.SolverConfig(**REF))
        ref = P.engine_metrics(ref_res)
        res = out["models"][name] = {}
        prob = P.export_model(name, duration=a.duration)
        road = P.export_roads(prob, seeds)
        # scipy: one seed at a time; the engine's roads, exported (the same realisation)
        for method in [m for m in a.scipy.split(",") if m]:
            row = None
            for rtol in ladder:
                t0 = time.perf_counter()
                ms, nf = zip(*[P.scipy_seed(prob, road, j, rtol, method=method)
                               for j in range(len(seeds))], strict=True)
                dt = (time.perf_counter() - t0) / len(seeds)
                e = err_of(np.array(ms), ref)
                log(f"{name} scipy {method} rtol {rtol:g}: err {e:.2e}, {dt:.2f} s/seed")
                if e <= BAR:
                    row = {"rtol": rtol, "error": e, "s_per_seed": dt,
                           "seeds_per_s": 1.0 / dt, "nfev": list(nf)}
                    break
                if dt * len(ladder) > 600:  # a peer this slow is not worth the next rung
                    break
            res[f"scipy {method}"] = row or {"note": "no rung met the bar in time"}
            print(json.dumps({name: {f"scipy {method}": res[f"scipy {method}"]}}), flush=True)
        batch = list(range(a.batch))
        for method in [m for m in a.diffrax.split(",") if m]:
            row = None
            for rtol in ladder:
                cfg = h.SolverConfig(method=method, rtol=rtol, atol=rtol * 1e-3)
                try:
                    r, first, second = engine(setup, sc, seeds, cfg)
                except Exception as err:  # a rung that does not run is recorded, not fatal
                    log(f"{name} diffrax {method} rtol {rtol:g}: {type(err).__name__}: {err}")
                    continue
                e = err_of(P.engine_metrics(r), ref)
                log(f"{name} diffrax {method} rtol {rtol:g}: err {e:.2e}")
                if e <= BAR and bool(np.all(np.asarray(r.status) == 0)):
                    rb, first, second = engine(setup, sc, batch, cfg)
                    row = {"rtol": rtol, "error": e, "first_call_s": first,
                           "seeds_per_s": a.batch / second,
                           "steps": int(np.median(np.asarray(rb.num_steps)))}
                    break
            res[f"diffrax {method}"] = row or {"note": "no rung met the bar"}
            print(json.dumps({name: {f"diffrax {method}": res[f"diffrax {method}"]}}), flush=True)
        r, _, _ = engine(setup, sc, seeds, h.SolverConfig())
        e = err_of(P.engine_metrics(r), ref)
        rb, first, second = engine(setup, sc, batch, h.SolverConfig())
        res["engine default"] = {"solver": rb.solver, "step": rb.step, "error": e,
                                 "first_call_s": first, "seeds_per_s": a.batch / second}
        print(json.dumps({name: {"engine default": res["engine default"]}}), flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
