"""Road generation per seed for the paper case (610 m road, two tracks, heights and slopes).

    python benchmarks/archive/road_cost.py [--seeds 1024] [--repeats 5]

Times the engine's per-seed road (``_make_road`` under one ``jit(vmap)``) for a batch, best
of ``repeats`` after a warm-up, and prints JSON. Point ``PYTHONPATH`` at another checkout to
time its generator the same way (benchmarks/README.md has the before/after).
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp

import hics_jax as h
from hics_jax.engine import _simulate as S


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, default=1024)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    h.enable_x64()
    cfg = S.BatchConfig.for_trace(h.ConstantSpeed().trace())
    make = jax.jit(jax.vmap(lambda i: S._make_road(i, jnp.asarray(0), cfg, jnp.float64)))
    idx = jnp.arange(args.seeds)
    road = jax.block_until_ready(make(idx))
    best = float("inf")
    for _ in range(args.repeats):
        t = time.perf_counter()
        jax.block_until_ready(make(idx))
        best = min(best, time.perf_counter() - t)
    print(json.dumps({"n_points": int(road.heights.shape[-1]), "seeds": args.seeds,
                      "ms_per_seed": 1e3 * best / args.seeds}))


if __name__ == "__main__":
    main()
