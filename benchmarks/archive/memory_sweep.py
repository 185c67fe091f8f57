"""Peak resident memory and throughput of a 100,000-seed sweep (issue 7).

    python benchmarks/archive/memory_sweep.py [--study benchmarks/archive/studies/sweep_100k.toml]

Runs ``hics sweep`` in a child process (so that its peak RSS is its own), then prints the
seeds/s over the whole sweep and the child's peak resident set size.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--study", default=str(Path(__file__).with_name("studies") / "sweep_100k.toml"))
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="hics_sweep_")
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "hics_jax.cli", "sweep", args.study, "--out",
                          out, "--overwrite", "--json"], stdout=subprocess.PIPE, text=True,
                         check=True)  # stderr (progress, errors) passes through
    wall = time.perf_counter() - t0
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    summary = json.loads(res.stdout)
    from hics_jax.sweep import load_study

    seeds = load_study(args.study).seeds
    report = {"study": args.study, "seeds": seeds, "wall_s": wall, "seeds_per_s": seeds / wall,
              "peak_rss_gib": peak_kib / 2**20, "failed_seeds": summary["failed_seeds"],
              "results": summary["results"]}
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
