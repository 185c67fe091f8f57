"""Issue 14: what a second ``hics simulate`` of the same setup spends compiling.

Runs the same ``hics simulate`` command twice in fresh processes on an empty persistent
cache (``HICS_CACHE_DIR`` in a temporary directory), with JAX's compile log on, and sums
from its stderr the seconds spent tracing, lowering to MLIR and in XLA's compile (a cache hit
is a compile of a few milliseconds), with the wall time of each call.

    python benchmarks/cli_second_call.py --models bs19-passive,bs19-his --seeds 8 --duration 24
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
PHASES = {
    "trace_s": r"Finished tracing .* in ([\d.e-]+) sec",
    "lower_s": r"Finished jaxpr to MLIR module conversion .* in ([\d.e-]+) sec",
    "xla_compile_s": r"Finished XLA compilation of .* in ([\d.e-]+) sec",
}


def one_call(model: str, seeds: int, duration: float, cache: str) -> dict:
    env = dict(os.environ, HICS_CACHE_DIR=cache, JAX_LOG_COMPILES="1")
    cmd = [sys.executable, "-m", "hics_jax.cli", "simulate", model, "--seeds", str(seeds),
           "--duration", str(duration), "--json"]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(p.stderr[-3000:])
    out = {"wall_s": wall, "step": json.loads(p.stdout).get("step")}
    for key, pat in PHASES.items():
        out[key] = sum(float(x) for x in re.findall(pat, p.stderr))
    out["cache_hits"] = len(re.findall(r"[Pp]ersistent compilation cache hit", p.stderr))
    out["xla_compiles"] = len(re.findall(PHASES["xla_compile_s"], p.stderr))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default="bs19-passive,bs19-his")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--duration", type=float, default=24.0)
    ap.add_argument("--out", default=str(HERE / "results" / "cli_second_call.json"))
    args = ap.parse_args(argv)
    res = {}
    for model in args.models.split(","):
        with tempfile.TemporaryDirectory() as cache:
            first = one_call(model, args.seeds, args.duration, cache)
            second = one_call(model, args.seeds, args.duration, cache)
        res[model] = {"first": first, "second": second}
        print(json.dumps({model: res[model]}), flush=True)
    Path(args.out).write_text(json.dumps({"seeds": args.seeds, "duration_s": args.duration,
                                          "load_avg_end": os.getloadavg(), "runs": res},
                                         indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
