"""Issue 39: the wall time of ``hics sensitivity`` from empty caches.

Runs ``hics sensitivity`` in a fresh process with an empty persistent compile cache and
step cache (``HICS_CACHE_DIR`` in a temporary directory, which holds both) and an empty
output folder, so that every unit is solved, every program compiled and every step piloted,
and writes the wall time, the number of runs and the machine's load to
``benchmarks/results/sensitivity_wall_<tag>.json``. ``--warm`` then runs it once more in a
new process with the same caches and a new empty output folder (every unit solved again,
no program compiled, no step piloted).

    python benchmarks/sensitivity_wall.py --seeds 12 --warm              # the default study
    python benchmarks/sensitivity_wall.py --seeds 6 --robustness-only    # the reading space

``--robustness-only`` runs the readings (``READING_FACTORS``) and every pair's grid, not
the damper scalings, road classes and lap smoothing (the robustness run of
docs/reproduction.md).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--robustness-only", action="store_true")
    ap.add_argument("--pairs", default=None)
    ap.add_argument("--factor", action="append", default=None,
                    help="only these factors (repeatable), as hics sensitivity --factor")
    ap.add_argument("--max-batch", type=int, default=None)
    ap.add_argument("--warm", action="store_true",
                    help="then once more with the same caches and a new output folder")
    ap.add_argument("--tag", default=time.strftime("%d%b_%H%M").lower())
    args = ap.parse_args()
    sys.path.insert(0, str(HERE.parent))
    from hics_jax.study import READING_FACTORS

    def run(cache: str) -> tuple[float, dict, list]:
        with tempfile.TemporaryDirectory() as out:
            cmd = [sys.executable, "-m", "hics_jax.cli", "sensitivity", "--seeds",
                   str(args.seeds), "--out", out, "--no-figures", "--json"]
            if args.robustness_only:
                cmd += [x for f in READING_FACTORS for x in ("--factor", f)]
            for f in args.factor or ():
                cmd += ["--factor", f]
            if args.pairs:
                cmd += ["--pairs", args.pairs]
            if args.max_batch:
                cmd += ["--max-batch", str(args.max_batch)]
            env = dict(os.environ, HICS_CACHE_DIR=cache)
            t0 = time.perf_counter()
            p = subprocess.run(cmd, env=env, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if p.returncode != 0:
                raise SystemExit(p.stderr[-3000:])
            return wall, json.loads(p.stdout), [c.replace(out, "OUT") for c in cmd[1:]]

    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as cache:
        wall, res, cmd = run(cache)
        warm = run(cache)[0] if args.warm else None
    row = {"seeds": args.seeds, "robustness_only": args.robustness_only,
           "factors": args.factor, "pairs": args.pairs, "wall_s": wall, "warm_wall_s": warm,
           "runs_total": res["runs_total"], "cpu_count": os.cpu_count(),
           "loadavg_before": load0, "loadavg_after": os.getloadavg(),
           "command": " ".join(cmd)}
    path = HERE / "results" / f"sensitivity_wall_{args.tag}.json"
    path.write_text(json.dumps(row, indent=1))
    print(json.dumps(row, indent=1))


if __name__ == "__main__":
    main()
