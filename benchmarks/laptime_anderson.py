"""Ride Monte Carlos to the axle-limited lap's fixed point, per car, coupling and Anderson
setting.

Every built-in car (μ0 = ``BS19_MU``, ``fs-paper``, 4 seeds, tolerance 1e-6 s, at most 20
ride Monte Carlos), coupled per track segment and per mesh interval, with Anderson's memory
and mixing (``AxleLapConfig.memory``, ``.relaxation``) at each of the given pairs. Writes one
row per run (iterations, converged lap, residuals, wall time) to
``benchmarks/results/laptime_axle_anderson_mixing.json``.

    python benchmarks/laptime_anderson.py                       # 6:0.5 6:1.0 3:1.0
    python benchmarks/laptime_anderson.py --settings 6:1.0 --couplings segment
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from _machine import machine

import hics_jax as h
from hics_jax.laptime import BS19_MU, AxleLapConfig, LapTimeNotConverged, axle_lap_time

HERE = Path(__file__).resolve().parent
CARS = ("bs19-passive", "bs19-his", "bs19-his-matched", "bs19-passive-targets",
        "bs19-his-targets", "fs-realistic-passive", "fs-realistic-his")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cars", nargs="+", default=list(CARS))
    p.add_argument("--couplings", nargs="+", choices=("segment", "interval"),
                   default=["segment", "interval"])
    p.add_argument("--settings", nargs="+", default=["6:0.5", "6:1.0", "3:1.0"],
                   help="memory:relaxation pairs")
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--out", type=Path,
                   default=HERE / "results" / "laptime_axle_anderson_mixing.json")
    args = p.parse_args()
    h.enable_x64()
    rows = []
    for car in args.cars:
        setup = h.load_setup(car)
        for coupling in args.couplings:
            for pair in args.settings:
                m, beta = pair.split(":")
                cfg = AxleLapConfig(mu=BS19_MU, tol=1e-6, max_iterations=20, memory=int(m),
                                    relaxation=float(beta),
                                    segment_mean=coupling == "segment")
                row = {"car": car, "coupling": coupling, "memory": int(m),
                       "relaxation": float(beta)}
                t0 = time.perf_counter()
                try:
                    r = axle_lap_time(setup, "fs-paper", args.seeds, config=cfg)
                    row |= {"converged": True, "iterations": r.iterations,
                            "lap_time_s": float(np.mean(np.asarray(r.lap_time_s))),
                            "residuals_s": r.residuals_s}
                except LapTimeNotConverged as err:
                    row |= {"converged": False, "message": str(err)}
                row["wall_s"] = round(time.perf_counter() - t0, 1)
                rows.append(row)
                print(json.dumps({k: v for k, v in row.items() if k != "residuals_s"}),
                      flush=True)
                args.out.write_text(json.dumps({"machine": machine(), "seeds": args.seeds,
                                                "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
