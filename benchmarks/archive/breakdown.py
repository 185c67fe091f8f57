"""Where the engine's time goes: one vector-field evaluation, timed by parts (1 device).

At a batch of B seeds (default 4096, where per-call overheads are amortised), the time per
seed (ns) of, for the current engine (``engine_*``) and for the old one (``before_*``, the
first rung of benchmarks/archive/engine_variants.py):

- ``*_field``: one evaluation of the whole vector field. Engine: ``_vector_field`` on a
  batch-last state (``(14, B)``, ``(2, 15, B)``) with one shared ``RoadBatch``; before: the
  per-seed field vmapped over ``(B, 14)`` with per-seed ``Road`` s;
- ``*_excitation``: its road and loads part (``_excitation``; engine: one ``dynamic_slice``
  per axle of the node-major table; before: per-seed gathers);
- ``*_acceleration``: its equations of motion (``acceleration``; engine on ``(7, B)``
  arrays, before vmapped over ``(B, 7)``);
- ``*_solve_ns_per_seed_stage``: a short 1-device solve (same harness for both) over the
  number of RK4 stages;

plus the road generation and ``road_batch`` build per seed, and XLA's FLOP count per seed
of one evaluation of the engine's field (and of the old one).

    python benchmarks/archive/breakdown.py --out benchmarks/archive/results/breakdown.json
    python benchmarks/archive/breakdown.py --smoke      # tiny B, short run, writes nothing
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

HERE = Path(__file__).resolve().parent
# archived: _problem.py (the maintained peers) is one folder up
sys.path[:0] = [str(HERE), str(HERE.parent)]

import _problem as P  # noqa: E402
import engine_variants as EV  # noqa: E402

import hics_jax as h  # noqa: E402

h.enable_x64()
from hics_jax.engine import _simulate as S  # noqa: E402
from hics_jax.inputs import road_batch  # noqa: E402
from hics_jax.models import acceleration  # noqa: E402


def tm(f, *a, n=30):
    jax.block_until_ready(f(*a))
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*a))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--solve-duration", type=float, default=2.0,
                    help="simulated seconds of the per-stage solve timing")
    ap.add_argument("--smoke", action="store_true",
                    help="B = 16, 0.2 s roads and solve, 3 timings each; no file unless --out")
    ap.add_argument("--out", default=None,
                    help="results JSON (default benchmarks/archive/results/breakdown.json; "
                         "none with --smoke)")
    args = ap.parse_args()
    B, dur, n = args.batch, args.solve_duration, 30
    road_dur = None  # the paper's 24 s case
    if args.smoke:
        B, dur, n, road_dur = 16, 0.2, 3, 0.2
    out_path = args.out or (None if args.smoke else str(HERE / "results" / "breakdown.json"))
    out = {"batch": B, "solve_duration_s": dur, "device": str(jax.devices()[0]), "models": {}}
    for name in ("bs19-passive", "bs19-his"):
        row = measure(name, B, dur, n, road_dur)
        out["models"][name] = row
        print(name, json.dumps(row, indent=1), flush=True)
    if out_path:
        Path(out_path).write_text(json.dumps(out, indent=1))


def measure(name, B, solve_duration=2.0, n=30, road_duration=None):
    """The parts of one model's field and solve, engine and before, ns per seed."""
    sc = h.ConstantSpeed() if road_duration is None else h.ConstantSpeed(duration=road_duration)
    setup_c, man = S.prepare(P.bench_setup(name), sc)
    st = P.static_config(setup_c, man)
    make = jax.jit(jax.vmap(lambda i: S._make_road(i, 0, st, jnp.float64)))
    idx = jnp.arange(B)
    roads = make(idx)
    ns = 1e9 / B
    row = {"road_generation_ns_per_seed": tm(make, idx, n=min(n, 5)) * ns}
    rb_make = jax.jit(road_batch)
    rb = rb_make(roads)
    row["road_batch_build_ns_per_seed"] = tm(rb_make, roads, n=min(n, 5)) * ns
    model = h.models.build_model(setup_c)
    veh = setup_c.vehicle
    x0, ref = jax.jit(jax.vmap(lambda r: S._initial(model, veh, man, r)))(roads)
    t = jnp.asarray(0.5 * float(man.lap_time))
    loads0 = jnp.zeros(7)

    # the engine: batch-last state, one RoadBatch
    e_field = jax.jit(lambda t, x, a, rb, r: EV._field(t, (x, a), (model, veh, man, rb, r)))
    e_exc = jax.jit(lambda t, rb: S._excitation(veh, man, rb, t))
    e_acc = jax.jit(lambda x, y, yr: acceleration(model, x[:7], x[7:], y, yr, loads0))
    xs, acc_s, y_s = x0.T, jnp.zeros((2, 15, B)), jnp.zeros((4, B))
    row["engine_field_ns_per_seed"] = tm(e_field, t, xs, acc_s, rb, ref.T, n=n) * ns
    row["engine_excitation_ns_per_seed"] = tm(e_exc, t, rb, n=n) * ns
    row["engine_acceleration_ns_per_seed"] = tm(e_acc, xs, y_s, y_s, n=n) * ns

    # before: the per-seed field vmapped over (B, 14), per-seed Roads
    b_field = jax.jit(lambda t, x, a, rd, r: EV._aos_field(t, (x, a), (model, veh, man, rd, r)))
    b_exc = jax.jit(lambda t, rd: jax.vmap(lambda r: S._excitation(veh, man, r, t))(rd))
    b_acc = jax.jit(jax.vmap(lambda x, y, yr: acceleration(model, x[:7], x[7:], y, yr, loads0)))
    acc_a, y_a = jnp.zeros((B, 2, 15)), jnp.zeros((B, 4))
    row["before_field_ns_per_seed"] = tm(b_field, t, x0, acc_a, roads, ref, n=n) * ns
    row["before_excitation_ns_per_seed"] = tm(b_exc, t, roads, n=n) * ns
    row["before_acceleration_ns_per_seed"] = tm(b_acc, x0, y_a, y_a, n=n) * ns

    # per-stage time inside a short 1-device solve, same harness for both
    steps = int(np.ceil(solve_duration / float(S.stable_step(model, h.SolverConfig())) - 1e-9))
    for label, rung in (("engine", EV.ENGINE), ("before", "before")):
        fn = EV.variant_fn(name, solve_duration, devices=1, rung=rung)
        jax.block_until_ready(fn(np.arange(B)))
        ts = []
        for _ in range(2):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(np.arange(B)))
            ts.append(time.perf_counter() - t0)
        row[f"{label}_solve_ns_per_seed_stage"] = min(ts) / (steps * 4) * ns
    row["speedup_field"] = row["before_field_ns_per_seed"] / row["engine_field_ns_per_seed"]
    row["speedup_solve"] = (row["before_solve_ns_per_seed_stage"]
                            / row["engine_solve_ns_per_seed_stage"])

    def flops(f, *a):
        ca = f.lower(*a).compile().cost_analysis()
        return (ca[0] if isinstance(ca, list | tuple) else ca)["flops"] / B

    row["xla_flops_per_seed_eval"] = flops(e_field, t, xs, acc_s, rb, ref.T)
    row["xla_flops_per_seed_eval_before"] = flops(b_field, t, x0, acc_a, roads, ref)
    return row


if __name__ == "__main__":
    main()
