"""The paired lap-time comparisons of docs/laptime.md and the README, on the axle-limited lap.

Runs ``hics compare A B --metric lap_time --model axle --mu 1.2727 --segment-mean --seeds 8
--json`` for the paper's pair, the like-for-like pair, the pair at the paper's targets and
the realistic pair, exactly as a user would type it, and writes every payload, with the
command and its wall time, to one JSON file. ``python tools/doc_tables.py --write`` then
renders the tables of docs/laptime.md and the README from that file.

    python benchmarks/laptime_compare.py                      # all four pairs (about 20 min)
    python benchmarks/laptime_compare.py --pairs realistic    # one of them
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from _machine import machine

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "laptime_compare_axle.json"

PAIRS = {
    "paper": ("bs19-passive", "bs19-his"),
    "matched": ("bs19-passive", "bs19-his-matched"),
    "targets": ("bs19-passive-targets", "bs19-his-targets"),
    "realistic": ("fs-realistic-passive", "fs-realistic-his"),
}
MU = "1.2727"  # BS19_MU: the axle lap's calibration to the paper's 19.62 s (docs/laptime.md)


def command(a: str, b: str, seeds: int) -> list[str]:
    return ["hics", "compare", a, b, "--metric", "lap_time", "--model", "axle", "--mu", MU,
            "--segment-mean", "--seeds", str(seeds), "--json"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", nargs="+", choices=tuple(PAIRS), default=list(PAIRS))
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    hics = shutil.which("hics") or str(Path(sys.executable).with_name("hics"))
    old = json.loads(args.out.read_text()) if args.out.exists() else {}
    rows = dict(old.get("pairs", {}))
    for key in args.pairs:
        a, b = PAIRS[key]
        cmd = command(a, b, args.seeds)
        t0 = time.perf_counter()
        proc = subprocess.run([hics, *cmd[1:]], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            sys.exit(f"{' '.join(cmd)}: exit {proc.returncode}: {proc.stderr.strip()}")
        rows[key] = {"command": " ".join(cmd), "wall_s": round(wall, 1),
                     "payload": json.loads(proc.stdout)}
        print(f"{key}: {a} -> {b} in {wall:.0f} s", flush=True)
        args.out.write_text(json.dumps({"machine": machine(), "pairs": rows}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
