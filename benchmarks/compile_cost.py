"""What one compiled solve costs to build: tracing and lowering, then XLA's compile.

    python benchmarks/compile_cost.py [--setups bs19-passive,bs19-his] [--programs forward,grad]
        [--out FILE]

For each setup, at its default method (RK4 for the passive cars, Lawson RK4 for the HIS),
two programs of :func:`hics_jax.engine.solve_batch` on 8 seeds of a 2 s run with the step
as an argument (the engine's own form, so one program serves every step):

- ``forward``: the metrics;
- ``grad``: ``value_and_grad`` of mean ``pitch_std`` with respect to the whole setup.

Each program is built in a fresh process (nothing traced before it is reused) with the
persistent compilation cache off, and reports the seconds of ``jit(...).lower`` (tracing
plus lowering to StableHLO), of ``.compile()`` (XLA), and the StableHLO's size.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

ONE = r"""
import json, sys, time
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_enable_compilation_cache", False)
import equinox as eqx
import hics_jax as h
from hics_jax.engine import BatchConfig, make_roads, prepare, solve_batch

name, program = sys.argv[1], sys.argv[2]
base = h.load_setup(name)
setup, trace = prepare(base, h.ConstantSpeed(duration=2.0))
method = "lawson4" if base.model == "his" else "rk4"
cfg = BatchConfig.for_trace(trace, solver=h.SolverConfig(method=method))
roads = make_roads(jnp.arange(8), jnp.asarray(0), cfg)
dyn, static = eqx.partition(setup, eqx.is_array)

def forward(d, r, dt):
    return solve_batch(eqx.combine(d, static), trace, None, None, cfg, roads=r, step=dt)

def objective(d, r, dt):
    return jnp.mean(forward(d, r, dt).metrics["pitch_std"])

fn = forward if program == "forward" else jax.value_and_grad(objective)
t0 = time.perf_counter()
lowered = jax.jit(fn).lower(dyn, roads, jnp.asarray(0.004))
t1 = time.perf_counter()
lowered.compile()
t2 = time.perf_counter()
print(json.dumps({"setup": name, "method": method, "program": program,
                  "lower_s": t1 - t0, "compile_s": t2 - t1,
                  "stablehlo_chars": len(lowered.as_text())}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setups", default="bs19-passive,bs19-his")
    ap.add_argument("--programs", default="forward,grad", help="which programs to build")
    ap.add_argument("--out", default=None, help="write the rows as JSON here")
    args = ap.parse_args(argv)
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    rows = []
    for name in args.setups.split(","):
        for program in args.programs.split(","):
            if program not in ("forward", "grad"):
                ap.error(f"--programs: expected forward or grad, got {program!r}")
            out = subprocess.run([sys.executable, "-c", ONE, name, program], env=env,
                                 capture_output=True, text=True, check=True)
            row = json.loads(out.stdout.strip().splitlines()[-1])
            rows.append(row)
            print(f"{name:22s} {row['method']:8s} {program:8s} lower {row['lower_s']:6.2f} s"
                  f"  compile {row['compile_s']:6.2f} s  StableHLO {row['stablehlo_chars']:,}")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"load": os.getloadavg(), "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
