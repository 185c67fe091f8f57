"""Gradient cost against the adjoint's checkpoints (issue 14): one setup, one method.

    python benchmarks/grad_adjoints.py bs19-his 0.00489 lawson4 [--duration 24]
        [--params stiffness|mass-geometry] [--recursive] [--forward] [--direct]

``value_and_grad`` of mean ``pitch_std`` over the jitted forward, 8 seeds, one device, at
the given step rounded down to whole steps of the duration (as the engine runs it), with a
checkpoint at every step (the engine's default adjoint when the steps fit in memory), and
with ``--recursive`` also diffrax's recursive default, with ``--direct`` diffrax's
``DirectAdjoint``, and with ``--forward`` forward mode (``jax.jacfwd`` through
``diffrax.ForwardMode``: one tangent per parameter, no checkpoints, so for two or three
parameters a candidate); 7 interleaved repeats (``--repeats``), best of each, in wall time
and in CPU time (all threads; on a shared box the steadier one).

``--params``: ``stiffness`` (default) differentiates the three springs an optimiser frees
first (HIS ``k_b, k_p, k_r``; passive ``k_f, k_r, arb_f``); ``mass-geometry`` the mass and
the front semi-wheelbase ``(m, a1)``, which also moves the front wheels' road input.
"""

import argparse
import time

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

import hics_jax as h
from hics_jax.engine import BatchConfig, compiler_options, prepare, solve_batch, whole_step


def params(kind, model):
    if kind == "mass-geometry":
        return lambda s: (s.vehicle.m, s.vehicle.a1)
    if model == "his":
        return lambda s: (s.suspension.k_b, s.suspension.k_p, s.suspension.k_r)
    return lambda s: (s.suspension.k_f, s.suspension.k_r, s.suspension.arb_f)


def _time(fn, p):
    """Wall and CPU seconds of one call. The CPU time (all threads) does not count what the
    host's other tenants take, so it moves less on a shared box than the wall time does."""
    t, c = time.perf_counter(), time.process_time()
    jax.block_until_ready(fn(p))
    return time.perf_counter() - t, time.process_time() - c


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("setup")
    ap.add_argument("dt", type=float)
    ap.add_argument("method")
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--params", choices=("stiffness", "mass-geometry"), default="stiffness")
    ap.add_argument("--recursive", action="store_true")
    ap.add_argument("--forward", action="store_true")
    ap.add_argument("--direct", action="store_true")
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args(argv)
    h.enable_x64()
    sc = h.ConstantSpeed(duration=a.duration)
    s_c, trace = prepare(h.load_setup(a.setup), sc)
    where = params(a.params, s_c.model)
    idx, ms = jnp.arange(8), jnp.asarray(0)
    dt = whole_step(a.dt, a.duration)
    n = round(a.duration / dt) + 1
    p0 = where(s_c)
    adjoints = [("every step", diffrax.RecursiveCheckpointAdjoint(checkpoints=n))]
    if a.recursive:
        adjoints.append(("recursive default", diffrax.RecursiveCheckpointAdjoint()))
    if a.direct:
        adjoints.append(("direct", diffrax.DirectAdjoint()))
    if a.forward:
        adjoints.append(("forward mode", diffrax.ForwardMode()))
    for label, adj in adjoints:
        cfg = BatchConfig.for_trace(trace, None, h.SolverConfig(method=a.method, dt=dt,
                                                                 adjoint=adj))

        def f(p, cfg=cfg):
            s = eqx.tree_at(where, s_c, p)
            return jnp.mean(solve_batch(s, trace, idx, ms, cfg).metrics["pitch_std"])

        # built as the library builds its programs (hics_jax/_xla.py)
        opts = compiler_options()
        fwd = jax.jit(f, compiler_options=opts)
        if isinstance(adj, diffrax.ForwardMode):
            def value_twice(q, f=f):  # the value as the aux output too: one forward solve
                v = f(q)
                return v, v

            # the value and one JVP per parameter, in one program
            vg = jax.jit(lambda p: jax.jacfwd(value_twice, has_aux=True)(p),
                         compiler_options=opts)
        else:
            vg = jax.jit(jax.value_and_grad(f), compiler_options=opts)
        _time(fwd, p0), _time(vg, p0)
        tf = tg = cf = cg = float("inf")
        for _ in range(a.repeats):  # interleaved, so a change of load hits both alike
            (wf, pf), (wg, pg) = _time(fwd, p0), _time(vg, p0)
            tf, tg, cf, cg = min(tf, wf), min(tg, wg), min(cf, pf), min(cg, pg)
        print(a.setup, a.method, f"{a.duration:g} s", a.params, label,
              f"dt {dt * 1e3:.3f} ms fwd {tf:.3f} vg {tg:.3f} ratio {tg / tf:.2f}"
              f" | cpu fwd {cf:.3f} vg {cg:.3f} ratio {cg / cf:.2f}", flush=True)


if __name__ == "__main__":
    main()
