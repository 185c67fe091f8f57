"""A measured lever not yet in the engine: RK4 in propagator form for an exactly linear car.

    python benchmarks/archive/linear_propagator.py [--duration 6] [--batches 64,256,1024]
    python benchmarks/archive/linear_propagator.py --perturb      # the optimised-build anomaly

For a setup whose dynamics are exactly affine (``bs19-passive-linear``: linear dampers,
bilateral linear tyres, no stops), ``x' = A x + B u(t) + c(t)``, and one RK4 step is exactly
``x⁺ = Pₓ x + P_u [u(t), u(t+h/2), u(t+h)] + P_c [c(t), c(t+h/2), c(t+h)]``: one
``(14, 38) @ (38, B)`` product per step instead of four evaluations of the vector field.
This script times, on one device, at the same fixed step as the engine and on the same
roads:

- ``engine``: the engine's own batch solve (:func:`hics_jax.engine.solve_batch`, RK4);
- ``stages``: the propagator step plus the 60 stage outputs the engine's RK4 quadrature of
  the metric integrals needs, and the contact observation, in one ``(86, 38)`` product: the
  engine's numbers to rounding;
- ``trapezoid``: the propagator step, with the integrals taken by the trapezoid rule on the
  step-end outputs (15 outputs a step, not 60) and the contact tracking as in the engine.

and reports ns per seed and step, and each variant's largest relative difference from the
engine on the RMS/std metrics and on the contact metrics. Prints JSON.

``--perturb`` runs ``trapezoid`` twice on one set of roads, once with the step's road input
``u(t)`` multiplied by ``1 + 1e-15``. The two must agree to rounding (the map is linear and
stable); benchmarks/README.md records what XLA's optimised CPU build gives instead.
"""

from __future__ import annotations

import argparse
import json
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import hics_jax as h
from hics_jax.engine import (
    CONTACT_METRICS,
    METRICS,
    BatchConfig,
    contact_observation,
    finalize,
    finalize_tracking,
    make_roads,
    output_matrices,
    outputs,
    prepare,
    solve_batch,
    track_start,
    track_step,
)
from hics_jax.engine._simulate import _excitation, _initial_batch, _observe
from hics_jax.models import build_model, state_space

N_LOADS = 7


def rk4_maps(a, b, h_step):
    """Stage and step maps of RK4 on ``x' = A x + B v``, ``v`` sampled at ``t, t+h/2, t+h``.

    Returns ``(Xx, Xv, Px, Pv)``: stage ``i``'s state is ``Xx[i] x + Xv[i] [v0, vh, v1]``
    and the step's end state ``Px x + Pv [v0, vh, v1]``.
    """
    n = a.shape[0]
    eye = jnp.eye(n, dtype=a.dtype)
    pick = [jnp.concatenate([b if j == k else jnp.zeros_like(b) for j in range(3)], 1)
            for k in (0, 1, 1, 2)]
    xx, xv, ks = [eye], [jnp.zeros((n, 3 * b.shape[1]), a.dtype)], []
    for i, frac in enumerate((0.5, 0.5, 1.0, None)):
        kx, kv = a @ xx[-1], a @ xv[-1] + pick[i]
        ks.append((kx, kv))
        if frac is not None:
            xx.append(eye + h_step * frac * kx)
            xv.append(h_step * frac * kv)
    w = (1.0, 2.0, 2.0, 1.0)
    px = eye + h_step / 6 * sum(wi * k[0] for wi, k in zip(w, ks, strict=True))
    pv = h_step / 6 * sum(wi * k[1] for wi, k in zip(w, ks, strict=True))
    return xx, xv, px, pv


def _inputs(model):
    """``B`` with columns ``[y (4), y' (4), loads (7)]`` and the column split seed/shared."""
    a, b_y, b_v = state_space(model)
    to_rate = jnp.concatenate([jnp.zeros((7, 7)), jnp.diag(1.0 / model.mass)])
    b = jnp.concatenate([b_y, b_v, to_rate], 1)
    nv = b.shape[1]
    road = jnp.array([j for k in range(3) for j in range(k * nv, k * nv + 8)])
    loads = jnp.array([j for k in range(3) for j in range(k * nv + 8, k * nv + nv)])
    return a, b, road, loads


def make_variant(kind: str, h_step: float, n_steps: int, duration: float, perturb: float = 0.0):
    """A jitted ``(setup, trace, roads) -> metrics`` for ``kind`` in ``stages``/``trapezoid``."""

    def run(setup, trace, table):
        model = build_model(setup)
        x0, ref = _initial_batch(model, setup.vehicle, trace, table)
        n_seeds = x0.shape[1]
        a, b, road_cols, load_cols = _inputs(model)
        xx, xv, px, pv = rk4_maps(a, b, h_step)
        args = (model, setup.vehicle, trace, table, ref)
        tr0 = track_start(_observe(jnp.zeros((), x0.dtype), x0, args))

        def u_at(t):
            y, y_rate, loads = _excitation(setup.vehicle, trace, table, t)
            return jnp.concatenate([y, y_rate]), loads

        if kind == "stages":
            c_o, d_y, d_v = output_matrices(model)
            d = jnp.concatenate([d_y, d_v, jnp.zeros((15, N_LOADS))], 1)
            pick = [jnp.concatenate([d if j == k else jnp.zeros_like(d) for j in range(3)], 1)
                    for k in (0, 1, 1, 2)]
            z7, z4 = jnp.zeros(7), jnp.zeros(4)
            jac = jax.jacfwd(contact_observation, argnums=(1, 2, 3, 4))(model, z7, z7, z4, z4)
            obs0 = contact_observation(model, z7, z7, z4, z4)
            t_x = jnp.concatenate(jac[:2], 1)
            t_v = jnp.concatenate([jnp.zeros((16, 2 * b.shape[1])),
                                   jnp.concatenate([jac[2], jac[3], jnp.zeros((16, N_LOADS))], 1)],
                                  1)
            w_x = jnp.concatenate([px, *(c_o @ m for m in xx), t_x @ px])
            w_v = jnp.concatenate([pv, *(c_o @ m + p for m, p in zip(xv, pick, strict=True)),
                                   t_x @ pv + t_v])
            weights = jnp.array([1.0, 2.0, 2.0, 1.0]) * h_step / 6

            def body(i, carry):
                x, acc, tr = carry
                t0 = i * h_step
                (u0, l0), (uh, lh), (u1, l1) = u_at(t0), u_at(t0 + h_step / 2), u_at(t0 + h_step)
                z = jnp.concatenate([x, u0, uh, u1])
                out = (jnp.concatenate([w_x, w_v[:, road_cols]], 1) @ z
                       + (w_v[:, load_cols] @ jnp.concatenate([l0, lh, l1]))[:, None])
                o = out[14:74].reshape(4, 15, n_seeds) - ref[None]
                acc = acc + jnp.stack([jnp.tensordot(weights, o, 1),
                                       jnp.tensordot(weights, o * o, 1)])
                return out[:14], acc, track_step(tr, out[74:] + obs0[:, None], h_step)

            carry = (x0, jnp.zeros((2, 15, n_seeds), x0.dtype), tr0)
        else:
            w_road = jnp.concatenate([px, pv[:, road_cols]], 1)
            w_load = pv[:, load_cols]

            def body(i, carry):
                x, acc, tr, o0 = carry
                t0 = i * h_step
                (u0, l0), (uh, lh), (u1, l1) = u_at(t0), u_at(t0 + h_step / 2), u_at(t0 + h_step)
                z = jnp.concatenate([x, u0 * (1.0 + perturb), uh, u1])
                x1 = w_road @ z + (w_load @ jnp.concatenate([l0, lh, l1]))[:, None]
                q1, qd1, y1, yr1 = x1[:7], x1[7:], u1[:4], u1[4:]
                o1 = outputs(model, q1, qd1, y1, yr1) - ref
                acc = acc + (0.5 * h_step) * jnp.stack([o0 + o1, o0 * o0 + o1 * o1])
                tr = track_step(tr, contact_observation(model, q1, qd1, y1, yr1), h_step)
                return x1, acc, tr, o1

            carry = (x0, jnp.zeros((2, 15, n_seeds), x0.dtype), tr0,
                     jnp.zeros((15, n_seeds), x0.dtype))
        out = jax.lax.fori_loop(0, n_steps, body, carry)
        acc, tr = out[1], out[2]
        return jax.vmap(lambda a_, r, t: finalize(a_, r, duration) | finalize_tracking(t, duration),
                        in_axes=(2, 1, 1))(acc, ref, tr)

    return jax.jit(run)


def _worst(a: dict, b: dict, keys) -> float:
    return max(float(np.max(np.abs(np.asarray(a[k]) - np.asarray(b[k]))
                            / np.maximum(np.abs(np.asarray(b[k])), 1e-300))) for k in keys)


def _best_time(fn, *args, repeats=3):
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--duration", type=float, default=6.0)
    p.add_argument("--step", type=float, default=6.78e-3,
                   help="RK4 step, s (rounded to whole steps)")
    p.add_argument("--batches", default="64,256,1024")
    p.add_argument("--perturb", action="store_true")
    args = p.parse_args()
    h.enable_x64()
    setup = h.load_setup("bs19-passive-linear")
    setup_c, trace = prepare(setup, h.ConstantSpeed(duration=args.duration))
    cfg = BatchConfig.for_trace(trace, h.RoadSpec(), h.SolverConfig(method="rk4"))
    n_steps = round(args.duration / args.step)
    h_step = args.duration / n_steps
    engine = eqx.filter_jit(lambda s, m, r: solve_batch(s, m, None, None, cfg, roads=r,
                                                        step=jnp.asarray(h_step)).metrics)
    integrals = [k for k in METRICS if k not in CONTACT_METRICS]
    report = {"setup": setup.name, "duration": args.duration, "step": h_step, "steps": n_steps,
              "device": str(jax.devices()[0]), "rows": []}
    if args.perturb:
        roads = make_roads(jnp.arange(8), jnp.asarray(0), cfg)
        plain = make_variant("trapezoid", h_step, n_steps, args.duration)(setup_c, trace, roads)
        nudged = make_variant("trapezoid", h_step, n_steps, args.duration, 1e-15)(
            setup_c, trace, roads)
        report["perturbed_vs_plain"] = {"integrals": _worst(nudged, plain, integrals),
                                        "contact": _worst(nudged, plain, CONTACT_METRICS)}
        print(json.dumps(report, indent=1))
        return
    variants = {k: make_variant(k, h_step, n_steps, args.duration) for k in ("stages", "trapezoid")}
    for n_seeds in (int(b) for b in args.batches.split(",")):
        roads = jax.block_until_ready(make_roads(jnp.arange(n_seeds), jnp.asarray(0), cfg))
        ref = engine(setup_c, trace, roads)
        row = {"batch": n_seeds, "engine_ns": 1e9 * _best_time(engine, setup_c, trace, roads)
               / (n_steps * n_seeds)}
        for name, fn in variants.items():
            got = fn(setup_c, trace, roads)
            row[f"{name}_ns"] = 1e9 * _best_time(fn, setup_c, trace, roads) / (n_steps * n_seeds)
            row[f"{name}_vs_engine"] = {"integrals": _worst(got, ref, integrals),
                                        "contact": _worst(got, ref, CONTACT_METRICS)}
        report["rows"].append(row)
        print(json.dumps(row), flush=True)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
