"""Solver choice, measured: accuracy against a tight reference and speed, both models.

Reference: diffrax Dopri8 at rtol 1e-11 on the same vector field (cross-checked against scipy
DOP853 at rtol 1e-10 for seed 0). Accuracy is the worst relative error over all 30 metrics
and the probe seeds. Speed is seeds/s on a batch, run time only (compile reported apart).

    python benchmarks/archive/solver_study.py --seeds 4 --batch 64 --out docs/solver_results.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

# archived: _problem.py (the maintained peers) is one folder up
sys.path[:0] = [str(Path(__file__).resolve().parent), str(Path(__file__).resolve().parents[1])]
import _problem as P  # noqa: E402
import engine_variants as EV  # noqa: E402
from _problem import METRICS  # noqa: E402

import hics_jax as h  # noqa: E402

h.enable_x64()  # the engine's default precision

CANDIDATES = [
    ("rk4", {}),  # the default: fixed-step RK4, automatic step from the stiffness
    ("rk4", {"dt": 1e-3}),
    ("rk4", {"dt": 4e-4}),
    ("heun", {"dt": 2.5e-4}),
    ("tsit5", {"rtol": 1e-4, "atol": 1e-7}),
    ("tsit5", {"rtol": 1e-6, "atol": 1e-9}),
    ("dopri5", {"rtol": 1e-5, "atol": 1e-8}),
    ("kvaerno5", {"rtol": 1e-5, "atol": 1e-8, "dt": 1e-3}),
    ("kvaerno3", {"rtol": 1e-4, "atol": 1e-7, "dt": 1e-3}),
]


def metrics_of(res):
    return np.stack([np.asarray(res.metrics[k]) for k in METRICS])


def scipy_reference(setup, seed, duration):
    """scipy DOP853 at rtol 1e-10 on the same jitted vector field (one seed)."""
    import jax.numpy as jnp
    from scipy.integrate import solve_ivp

    from hics_jax.engine import _simulate as S

    setup, man = S.prepare(setup, h.ConstantSpeed(duration=duration))
    road_len = float(man.distance) + S.RoadSpec().margin
    st = S._Static(road=S.RoadSpec(), solver=h.SolverConfig(), road_length=road_len,
                   duration=duration)
    road = S._make_road(seed, 0, st, jnp.float64)
    model = h.models.build_model(setup)
    x0, ref = S._initial(model, setup.vehicle, man, road)
    args = (model, setup.vehicle, man, road, ref)
    f = jax.jit(lambda t, z: jnp.concatenate(
        [a.reshape(-1) for a in EV._field(t, (z[:14], z[14:].reshape(2, 15)), args)]))
    z0 = np.concatenate([np.asarray(x0), np.zeros(30)])
    sol = solve_ivp(lambda t, z: np.asarray(f(t, z)), (0.0, duration), z0, method="DOP853",
                    rtol=1e-10, atol=1e-12)
    acc = jnp.asarray(sol.y[14:, -1].reshape(2, 15))
    m = S.finalize(acc, ref, duration)
    return np.array([float(m[k]) for k in METRICS]), sol.nfev


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--duration", type=float, default=24.0)
    ap.add_argument("--scipy", action="store_true", help="also cross-check with scipy DOP853")
    ap.add_argument("--out", default=None)
    ap.add_argument("--models", default="bs19-passive,bs19-his")
    ap.add_argument("--methods", default=None, help="comma list to keep, e.g. rk4,tsit5")
    args = ap.parse_args()
    sc = h.ConstantSpeed(duration=args.duration)
    out = {"device": str(jax.devices()[0]), "duration_s": args.duration, "models": {}}
    keep = None if args.methods is None else set(args.methods.split(","))
    for name in args.models.split(","):
        setup = P.bench_setup(name)
        ref_cfg = h.SolverConfig(method="dopri8", rtol=1e-11, atol=1e-13, dt=1e-4,
                                 max_steps_per_second=200_000)
        ref = metrics_of(h.simulate(setup, sc, args.seeds, solver=ref_cfg))
        rows = []
        if args.scipy:
            sp, nfev = scipy_reference(setup, 0, args.duration)
            rows.append({"method": "scipy DOP853 rtol 1e-10 (seed 0)",
                         "max_rel_err": float(np.max(np.abs(sp / ref[:, 0] - 1))), "nfev": nfev})
        for meth, kw in CANDIDATES:
            if keep is not None and meth not in keep:
                continue
            cfg = h.SolverConfig(method=meth, **kw)
            res = h.simulate(setup, sc, args.seeds, solver=cfg)
            err = float(np.nanmax(np.abs(metrics_of(res) / ref - 1)))
            steps = float(np.mean(np.asarray(res.num_steps)))
            t0 = time.perf_counter()
            r = h.simulate(setup, sc, args.batch, solver=cfg, chunk_size=args.batch)
            jax.block_until_ready(r.metrics)
            t_first = time.perf_counter() - t0
            t0 = time.perf_counter()
            r = h.simulate(setup, sc, args.batch, solver=cfg, chunk_size=args.batch)
            jax.block_until_ready(r.metrics)
            t_run = time.perf_counter() - t0
            row = {"method": meth, **kw, "max_rel_err": err, "steps": steps,
                   "seeds_per_s": args.batch / t_run, "compile_s": t_first - t_run,
                   "failed": int(r.n_failed)}
            print(name, row, flush=True)
            rows.append(row)
        out["models"][name] = rows
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
