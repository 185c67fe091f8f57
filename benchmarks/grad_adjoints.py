"""Gradient cost against the adjoint's checkpoints (issue 14): one setup, one method, 6 s.

    python benchmarks/grad_adjoints.py bs19-his 0.004 lawson4

``value_and_grad`` of mean ``pitch_std`` w.r.t. ``(m, a1)`` over the jitted forward, 8 seeds,
one device; a checkpoint at every step against diffrax's recursive default, 7 interleaved
repeats, best of each.
"""

import sys
import time

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

import hics_jax as h
from hics_jax.engine import BatchConfig, prepare, solve_batch


def where(s):
    return s.vehicle.m, s.vehicle.a1


def _time(fn, p):
    t = time.perf_counter()
    jax.block_until_ready(fn(p))
    return time.perf_counter() - t


def main() -> None:
    h.enable_x64()
    name, dt, method = sys.argv[1], float(sys.argv[2]), sys.argv[3]
    sc = h.ConstantSpeed(duration=6.0)
    s_c, trace = prepare(h.load_setup(name), sc)
    idx, ms = jnp.arange(8), jnp.asarray(0)
    n = round(6.0 / dt) + 1
    p0 = where(s_c)
    for label, adj in [("every step", diffrax.RecursiveCheckpointAdjoint(checkpoints=n)),
                       ("recursive default", diffrax.RecursiveCheckpointAdjoint())]:
        cfg = BatchConfig.for_trace(trace, None, h.SolverConfig(method=method, dt=dt,
                                                                 adjoint=adj))

        def f(p, cfg=cfg):
            s = eqx.tree_at(where, s_c, p)
            return jnp.mean(solve_batch(s, trace, idx, ms, cfg).metrics["pitch_std"])

        fwd, vg = jax.jit(f), jax.jit(jax.value_and_grad(f))
        _time(fwd, p0), _time(vg, p0)
        tf = tg = float("inf")
        for _ in range(7):  # interleaved, so a change of load hits both alike
            tf, tg = min(tf, _time(fwd, p0)), min(tg, _time(vg, p0))
        print(name, method, label, f"fwd {tf:.3f} vg {tg:.3f} ratio {tg / tf:.2f}", flush=True)


if __name__ == "__main__":
    main()
