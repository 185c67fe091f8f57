"""XLA's classic CPU emitters against its newer fusion emitters, on the engine's programs.

    python benchmarks/archive/xla_emitters.py [--duration 6] [--seeds 256] [--repeats 5]

For each model, one process per build (``XLA_FLAGS=--xla_cpu_use_fusion_emitters=...``, so
every program of the process is built alike): the forward solve (``solve_batch``, jitted,
one device, the a-priori step of the default method) and the road generator, each compiled
(timed apart) and then run ``repeats`` times (``block_until_ready``, medians). The two builds'
metrics are compared seed by seed. Prints JSON; benchmarks/README.md reads it. The library
asks for the classic emitters in its own solves (``hics_jax/_xla.py``) and keeps the default
ones for its road generator; this is the measurement behind both choices.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CHILD = r"""
import dataclasses, json, statistics, sys, time
import jax, jax.numpy as jnp, numpy as np
import hics_jax as h
from hics_jax.engine import BatchConfig, SolverConfig, make_roads, prepare, solve_batch
from hics_jax.engine._simulate import resolve_method

h.enable_x64()
name, duration, seeds, repeats = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
setup, trace = prepare(h.load_setup(name), h.ConstantSpeed(duration=duration))
cfg = BatchConfig.for_trace(trace, solver=SolverConfig(metric_tol=None))
cfg = dataclasses.replace(cfg, solver=resolve_method(setup, cfg.solver))  # auto, resolved
idx, ms = jnp.arange(seeds), jnp.asarray(0)

def timed(fn, *args):
    t = time.perf_counter(); lowered = jax.jit(fn).lower(*args); t1 = time.perf_counter()
    compiled = lowered.compile(); t2 = time.perf_counter()
    runs, out = [], None
    for _ in range(repeats + 1):
        t3 = time.perf_counter(); out = jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t3)
    return out, {"trace_lower_s": t1 - t, "compile_s": t2 - t1,
                 "run_s": statistics.median(runs[1:])}

roads, road_t = timed(lambda i, m: make_roads(i, m, cfg, jnp.float64), idx, ms)
sol, solve_t = timed(lambda s, r: solve_batch(s, trace, None, None, cfg, roads=r), setup, roads)
print(json.dumps({"solve": solve_t, "roads": road_t, "solver": str(cfg.solver.method),
                  "metrics": {k: np.asarray(v).tolist() for k, v in sol.metrics.items()}}))
"""


def run_build(classic: bool, name: str, a) -> dict:
    flags = f"--xla_cpu_use_fusion_emitters={'false' if classic else 'true'}"
    env = {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", CHILD, name, str(a.duration), str(a.seeds),
                          str(a.repeats)], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=6.0)
    p.add_argument("--seeds", type=int, default=256)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--models", default="bs19-passive-linear,bs19-passive,bs19-his")
    a = p.parse_args()
    import numpy as np

    result = {"duration_s": a.duration, "seeds": a.seeds, "load": os.getloadavg(),
              "models": {}}
    for name in a.models.split(","):
        newer, classic = run_build(False, name, a), run_build(True, name, a)
        worst = max(float(np.max(np.abs(np.asarray(classic["metrics"][k])
                                        / np.asarray(newer["metrics"][k]) - 1)))
                    for k in newer["metrics"] if np.all(np.asarray(newer["metrics"][k]) != 0))
        row = {"method": newer["solver"], "newer": {k: newer[k] for k in ("solve", "roads")},
               "classic": {k: classic[k] for k in ("solve", "roads")},
               "metrics_max_rel_diff": worst}
        for part in ("solve", "roads"):
            row[f"{part}_run_newer_over_classic"] = (newer[part]["run_s"]
                                                     / classic[part]["run_s"])
            row[f"{part}_compile_newer_over_classic"] = (newer[part]["compile_s"]
                                                         / classic[part]["compile_s"])
        result["models"][name] = row
        print(json.dumps({name: row}), file=sys.stderr, flush=True)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
