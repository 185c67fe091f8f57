"""Issues 14 and 15: what building one engine program costs in Python, before XLA sees it.

    python benchmarks/archive/trace_cost.py [--repeats 3]

For each default setup, in a fresh process per repeat (so that nothing is cached from an
earlier program), traces and lowers the jitted chunk solve (1 s, 4 seeds, the a-priori
step) and the ``value_and_grad`` of its mean ``pitch_std`` with respect to ``(m, a1)``, and
compiles both. Prints one JSON line per repeat and setup, and the medians. Point
``PYTHONPATH`` at another checkout to time its engine the same way (benchmarks/README.md).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

SETUPS = {"bs19-passive-linear": "linear-rk4", "bs19-passive": "rk4", "bs19-his": "lawson4"}


def one(name: str, method: str) -> dict:
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    import hics_jax as h
    from hics_jax.engine import BatchConfig, compiler_options, prepare, solve_batch

    h.enable_x64()
    jax.jit(lambda x: jnp.sin(x) @ x).trace(jnp.ones((3, 3)))  # JAX's own first-use cost
    setup, trace = prepare(h.load_setup(name), h.ConstantSpeed(duration=1.0))
    cfg = BatchConfig.for_trace(trace, None, h.SolverConfig(method=method, metric_tol=None))
    seeds, ms = jnp.arange(4), jnp.asarray(0)

    def where(s):
        return s.vehicle.m, s.vehicle.a1

    def loss(p):
        s = eqx.tree_at(where, setup, p)
        return jnp.mean(solve_batch(s, trace, seeds, ms, cfg).metrics["pitch_std"])

    out = {"setup": name, "method": method}
    for label, fn, arg in (("solve", lambda s: solve_batch(s, trace, seeds, ms, cfg), setup),
                           ("grad", jax.value_and_grad(loss), where(setup))):
        jitted = jax.jit(fn, compiler_options=compiler_options())
        t0 = time.perf_counter()
        traced = jitted.trace(arg)
        t1 = time.perf_counter()
        lowered = traced.lower()
        t2 = time.perf_counter()
        lowered.compile()
        t3 = time.perf_counter()
        out |= {f"{label}_trace_s": t1 - t0, f"{label}_lower_s": t2 - t1,
                f"{label}_compile_s": t3 - t2}
    return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--one", nargs=2, help=argparse.SUPPRESS)  # setup, method: the child
    args = p.parse_args()
    if args.one:
        print(json.dumps(one(*args.one)))
        return
    rows = []
    for _ in range(args.repeats):
        for name, method in SETUPS.items():
            r = subprocess.run([sys.executable, __file__, "--one", name, method],
                               capture_output=True, text=True, check=True)
            rows.append(json.loads(r.stdout.strip().splitlines()[-1]))
            print(json.dumps(rows[-1]), flush=True)
    keys = [k for k in rows[0] if k.endswith("_s")]
    med = {n: {k: round(statistics.median(r[k] for r in rows if r["setup"] == n), 3)
               for k in keys} for n in SETUPS}
    print(json.dumps({"medians": med}, indent=1))


if __name__ == "__main__":
    main()
