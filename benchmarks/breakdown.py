"""Where the engine's time goes: one vector-field evaluation, timed by parts (1 device).

At a batch of B seeds (default 4096, where per-call overheads are amortised), the time per
seed of: the whole vmapped field of the engine; its road/excitation part (per-seed gathers);
its acceleration part (small dense products in the (B, 14) layout); the solve's time per
stage (from a short 1-device run); and the same for the SoA variant's field
(benchmarks/engine_variants.py). Also XLA's FLOP count per evaluation.

    python benchmarks/breakdown.py --out benchmarks/results/breakdown.json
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
sys.path.insert(0, str(HERE))

import _problem as P  # noqa: E402
import engine_variants as EV  # noqa: E402

import hics_jax as h  # noqa: E402
from hics_jax.engine import _simulate as S  # noqa: E402
from hics_jax.models import element_forces  # noqa: E402


def tm(f, *a, n=30):
    jax.block_until_ready(f(*a))
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*a))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--out", default=str(HERE / "results" / "breakdown.json"))
    args = ap.parse_args()
    B = args.batch
    out = {"batch": B, "device": str(jax.devices()[0]), "models": {}}
    for name in ("bs19-passive", "bs19-his"):
        row = measure(name, B)
        out["models"][name] = row
        print(name, json.dumps(row, indent=1), flush=True)
    Path(args.out).write_text(json.dumps(out, indent=1))


def measure(name, B):
    """The parts of one model's field and solve, ns per seed."""
    setup_c, man = S.prepare(h.load_setup(name), h.ConstantSpeed())
    st = P.static_config(setup_c, man)
    make = jax.jit(jax.vmap(lambda i: S._make_road(i, 0, st, jnp.float64)))
    roads = make(jnp.arange(B))
    road_gen = tm(make, jnp.arange(B), n=5) / B * 1e9
    model = h.models.build_model(setup_c)
    veh = setup_c.vehicle
    x0, ref = jax.jit(jax.vmap(lambda r: S._initial(model, veh, man, r)))(roads)
    acc = jnp.zeros((B, 2, 15))
    t = jnp.asarray(3.3)

    def one(t, x, a, road, r):
        return S._vector_field(t, (x, a), (model, veh, man, road, r))

    field = jax.jit(lambda t, x, a, rd, r: jax.vmap(one, in_axes=(None, 0, 0, 0, 0))(
        t, x, a, rd, r))
    exc = jax.jit(lambda t, rd: jax.vmap(lambda r: S._excitation(veh, man, r, t)[:2])(rd))
    accel = jax.jit(lambda x, y, yr: jax.vmap(lambda x, y, yr: h.models.acceleration(
        model, x[:7], x[7:], y, yr, jnp.zeros(7)))(x, y, yr))
    y = jnp.zeros((B, 4))
    row = {
        "road_generation_ns_per_seed": road_gen,
        "engine_field_ns_per_seed": tm(field, t, x0, acc, roads, ref) / B * 1e9,
        "engine_excitation_ns_per_seed": tm(exc, t, roads) / B * 1e9,
        "engine_acceleration_ns_per_seed": tm(accel, x0, y, y) / B * 1e9,
    }
    # the SoA variant's pieces
    tab = EV._road_table(roads)
    n_pts = roads.heights.shape[-1]
    pd = model.P @ model.D
    shared = jax.jit(lambda s, tab: EV._shared_road(tab, roads.dx, n_pts, s))
    row["variant_excitation_ns_per_seed"] = 2 * tm(shared, jnp.asarray(82.5), tab) / B * 1e9
    xs = x0.T

    def soa_acc(x):
        q, qd = x[:7], x[7:]
        fd = pd.T @ element_forces(model, pd @ qd)
        return (-model.K @ q - fd) / model.mass[:, None]

    row["variant_acceleration_ns_per_seed"] = tm(jax.jit(soa_acc), xs) / B * 1e9
    # per-stage time inside the solve (1 device, 2 s run)
    for label, fn in (("engine", None),
                      ("variant", EV.variant_fn(name, 2.0, layout="soa", solver="rk4u"))):
        if fn is None:
            run = lambda: h.simulate(h.load_setup(name), h.ConstantSpeed(duration=2.0),  # noqa: E731
                                     seeds=B, chunk_size=B, devices=1).metrics
        else:
            run = lambda fn=fn: fn(np.arange(B))  # noqa: E731
        jax.block_until_ready(run())
        ts = []
        for _ in range(2):
            t0 = time.perf_counter()
            jax.block_until_ready(run())
            ts.append(time.perf_counter() - t0)
        steps = int(np.ceil(2.0 / float(S.stable_step(model, h.SolverConfig())) - 1e-9))
        row[f"{label}_solve_ns_per_seed_stage"] = min(ts) / (steps * 4 * B) * 1e9
    ca = field.lower(t, x0, acc, roads, ref).compile().cost_analysis()
    ca = ca[0] if isinstance(ca, list | tuple) else ca
    row["xla_flops_per_seed_eval"] = ca["flops"] / B
    return row


if __name__ == "__main__":
    main()
