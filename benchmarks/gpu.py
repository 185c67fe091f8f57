"""GPU throughput (issue 6, item 5): one short prepared script for an H100 / H200.

Seeds/s of the paper's 24 s case, both bench models (linear tyres), the engine's default
solver, float32 and float64, for batches up to 1,000,000 seeds (budget-capped), one device,
through :func:`hics_jax.simulate`; and the ratio to the scipy peer's per-seed throughput
measured on the CPU (read from benchmarks/results/throughput-full.json when present).

Targets: 100,000 seeds in under 10 s (float32), and over 1,000x the scipy peer.

    python benchmarks/gpu.py --out benchmarks/results/gpu-h100.json     # ~5 min
    python benchmarks/gpu.py --quick                                     # batches <= 10^4
    python benchmarks/gpu.py --smoke                                     # the CPU check: 4 seeds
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

import hics_jax as h  # noqa: E402

h.enable_x64()


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def run(name, n, chunk, dtype, duration=24.0):
    t0 = time.perf_counter()
    res = h.simulate(P.bench_setup(name), h.ConstantSpeed(duration=duration), seeds=n,
                     chunk_size=chunk, dtype=dtype, devices=1, progress=False)
    jax.block_until_ready(res.metrics)
    return time.perf_counter() - t0, res


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--smoke", action="store_true",
                    help="4 seeds of 0.5 s, bs19-passive, float32: that the script runs")
    ap.add_argument("--out", default=str(HERE / "results" / "gpu.json"))
    ap.add_argument("--budget-s", type=float, default=480.0, help="stop adding batches after")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    dev = jax.devices()[0]
    log("device:", dev, dev.platform)
    batches = [1_000, 10_000] if args.quick else [1_000, 10_000, 100_000, 1_000_000]
    duration, models, dtypes = 24.0, ("bs19-passive", "bs19-his"), (jnp.float32, jnp.float64)
    if args.smoke:
        batches, duration, models, dtypes = [4], 0.5, ("bs19-passive",), (jnp.float32,)
    cpu = HERE / "results" / "throughput-full.json"
    scipy_sps = {}
    if cpu.exists():
        c = json.loads(cpu.read_text())
        scipy_sps = {k: v["scipy"]["seeds_per_s"]["median"] for k, v in c["models"].items()
                     if "scipy" in v}
    out = {"device": str(dev), "platform": dev.platform, "kind": getattr(dev, "device_kind", ""),
           "jax": jax.__version__, "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
           "duration_s": duration, "rows": []}
    # float32 first (the target), passive then HIS; float64 after.
    for dtype in dtypes:
        for name in models:
            for n in batches:
                if time.perf_counter() - t_start > args.budget_s:
                    log("budget reached; skipping", name, n)
                    continue
                # One compiled call for up to 50,000 seeds: a chunk holds its roads (about
                # 200 kB per seed in float32, 400 kB in float64), so 10^6 seeds are chunked.
                chunk = min(n, 50_000)
                try:
                    t_first, _ = run(name, n, chunk, dtype, duration)
                    t_run, res = run(name, n, chunk, dtype, duration)
                except Exception as exc:
                    out["rows"].append({"model": name, "dtype": jnp.dtype(dtype).name,
                                        "seeds": n, "error": f"{type(exc).__name__}: "
                                        f"{str(exc)[:200]}"})
                    log(out["rows"][-1])
                    continue
                m = np.asarray(res.metrics["bounce_rms"])
                row = {"model": name, "dtype": jnp.dtype(dtype).name, "seeds": n,
                       "run_s": t_run, "compile_s": t_first - t_run, "seeds_per_s": n / t_run,
                       "failed": int(np.sum(np.asarray(res.status) != 0)),
                       "steps": int(np.asarray(res.num_steps)[0]),
                       "solver": res.solver, "step": res.step,
                       "bounce_rms_mean": float(np.mean(m))}
                if name in scipy_sps and duration == 24.0:
                    row["over_scipy_cpu"] = row["seeds_per_s"] / scipy_sps[name]
                if n == 100_000 and dtype == jnp.float32:
                    row["target_100k_under_10s"] = bool(t_run < 10.0)
                try:
                    row["peak_bytes_in_use"] = dev.memory_stats().get("peak_bytes_in_use")
                except Exception:
                    pass
                out["rows"].append(row)
                log(row)
                Path(args.out).write_text(json.dumps(out, indent=1))
    out["wall_s"] = time.perf_counter() - t_start
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
