"""Adam on the total derivative against random search, tuning a car for lap time.

Both methods tune the same free parameters of the same car inside the same box
(``[p0/4, 4 p0]``), on the axle-limited lap coupled to the ride per track segment
(``AxleLapConfig(segment_mean=True)``, μ0 = ``BS19_MU``, 1e-6 s), with every per-setup grid
held from the baseline. Each gets the same number of lap-time evaluations on the training
seeds: Adam ``--steps`` value-and-gradient evaluations (each a converged fixed point and
one adjoint solve), random search as many draws (each a converged fixed point). Each
method's pick is then scored, paired seed by seed against the baseline, on test seeds that
neither saw (the held-out seeds chose Adam's best step).

    python benchmarks/laptime_optimize.py --setup fs-realistic-passive --free arb_f,arb_r \\
        --steps 6 --seeds 4
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from _machine import machine

import hics_jax as h
from hics_jax.laptime import BS19_MU, AxleLapConfig, axle_lap_time
from hics_jax.optimize import TrainConfig, optimize, random_search
from hics_jax.study import paired as paired_comparison

HERE = Path(__file__).resolve().parent


def paired(base: np.ndarray, cand: np.ndarray) -> dict:
    """``cand - base`` seed by seed, its mean and Student-t 95% interval."""
    d = paired_comparison("lap_time_s", base, cand).as_json()
    return {"mean_s": d["diff_mean"], "ci95_s": d["diff_ci95"],
            "per_seed_s": (cand - base).tolist()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--setup", default="fs-realistic-passive")
    p.add_argument("--free", default="arb_f,arb_r")
    p.add_argument("--track", default="fs-paper")
    p.add_argument("--steps", type=int, default=6, help="evaluations per method")
    p.add_argument("--seeds", type=int, default=4, help="training seeds (and held-out)")
    p.add_argument("--test-seeds", type=int, default=8)
    p.add_argument("--lr", type=float, default=0.05)
    p.add_argument("--adjoint-tol", type=float, default=1e-3)
    p.add_argument("--search-seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    h.enable_x64()
    setup = h.load_setup(args.setup)
    free = tuple(args.free.split(","))
    lcfg = AxleLapConfig(track=args.track, mu=BS19_MU, segment_mean=True, tol=1e-6,
                         max_iterations=20, adjoint_tol=args.adjoint_tol)
    train = TrainConfig(steps=args.steps, lr=args.lr, n_train=args.seeds, n_val=args.seeds,
                        val_every=args.steps, patience=args.steps, gradient="reverse")
    common = dict(objective="laptime", laptime=lcfg, config=train, progress=False)
    out: dict = {"machine": machine(), "setup": args.setup, "free": free,
                 "track": args.track, "train_seeds": args.seeds, "val_seeds": args.seeds,
                 "test_seeds": args.test_seeds, "evaluations": args.steps,
                 "config": repr(lcfg)}
    runs = {}
    for name, fn, kw in (("adam", optimize, {}),
                         ("random", random_search, {"samples": args.steps,
                                                    "seed": args.search_seed})):
        t0 = time.perf_counter()
        r = fn(setup, free, **common, **kw)
        runs[name] = (r, time.perf_counter() - t0)
        j = r.as_json()
        out[name] = {"wall_s": round(runs[name][1], 1), "best_step": r.best_step,
                     "parameters": r.parameters, "history": r.history,
                     "initial": j.get("initial"), "final": j.get("final"),
                     "timing": r.timing}
        print(f"{name}: {runs[name][1]:.0f} s, best step {r.best_step}, "
              f"{ {n: v['final'] for n, v in r.parameters.items()} }", flush=True)
    # the picks on unseen seeds, paired with the baseline (grids held from the baseline)
    test = np.arange(20_000, 20_000 + args.test_seeds)
    held = lcfg.with_held_grids(setup, args.track)
    t0 = time.perf_counter()
    base = np.asarray(axle_lap_time(setup, args.track, test, config=held).lap_time_s, float)
    out["test"] = {"seeds": test.tolist(), "baseline_s": base.tolist()}
    for name, (r, _) in runs.items():
        lap = np.asarray(axle_lap_time(r.setup, args.track, test, config=held).lap_time_s,
                         float)
        out["test"][name] = {"lap_s": lap.tolist(), "minus_baseline": paired(base, lap)}
    a, b = (np.asarray(out["test"][k]["lap_s"]) for k in ("adam", "random"))
    out["test"]["adam_minus_random"] = paired(b, a)
    out["test"]["wall_s"] = round(time.perf_counter() - t0, 1)
    path = args.out or HERE / "results" / f"laptime_optimize_{args.setup.replace('-', '_')}.json"
    path.write_text(json.dumps(out, indent=1, default=float) + "\n")
    for k in ("adam", "random"):
        d = out["test"][k]["minus_baseline"]
        print(f"test seeds: {k} - baseline {d['mean_s']:+.4f} s, 95% CI "
              f"[{d['ci95_s'][0]:+.4f}, {d['ci95_s'][1]:+.4f}]")
    d = out["test"]["adam_minus_random"]
    print(f"test seeds: adam - random {d['mean_s']:+.4f} s, 95% CI "
          f"[{d['ci95_s'][0]:+.4f}, {d['ci95_s'][1]:+.4f}]")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
