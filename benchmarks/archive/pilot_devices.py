"""The step pilot and small runs on one CPU device against two (issue 14, time to first result).

    XLA_FLAGS=--xla_force_host_platform_device_count=2 python benchmarks/archive/pilot_devices.py \\
        [--setup bs19-his] [--scenario lap] [--runs bs19-his]

Part 1 times the step pilot of ``--setup`` on ``--scenario`` (``lap``: the fs-paper lap;
``constant``: 24 s at 25 m/s), once with its 4 seeds on one device and once split over two:
the whole ladder from an empty in-process step cache, in the turns ``--order`` gives (the
first of each device count includes its compile; the persistent XLA cache is whatever the
environment says). Part 2 times whole ``simulate`` calls of
``--runs`` (24 s, constant speed) at 4-64 seeds on one and on two devices, best of 3 after a
warm-up. Prints JSON lines. The engine runs the pilot, and runs of at most 4 seeds, on one
device (engine/_simulate.py); this script is what chose that.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import hics_jax as h
from hics_jax.engine import _accuracy as A
from hics_jax.engine import _simulate as S


def pilot_seconds(setup, scenario, n_dev: int) -> dict:
    """The pilot's wall time for ``n_dev`` devices, and the step it chose."""
    setup_c, man = S.prepare(setup, scenario)
    cfg = S.BatchConfig.for_trace(man, h.RoadSpec(), h.SolverConfig(), 0)
    cfg = dataclasses.replace(cfg, solver=S.resolve_method(setup_c, cfg.solver))
    anon = S._anonymous(setup_c, man)
    A._CACHE.clear()
    t = time.perf_counter()
    c = A.choose_step(*anon, cfg, 0, n_dev, S._compiled, S._compiled_roads, S._road_key(cfg))
    return {"pilot_devices": n_dev, "method": cfg.solver.name, "seconds": time.perf_counter() - t,
            "step": c.step, "bound": c.error}


def run_seconds(setup, n: int, n_dev: int, repeats: int = 3) -> float:
    """Best wall time of a whole ``simulate`` of ``n`` seeds on ``n_dev`` devices."""
    sc = h.ConstantSpeed()
    h.simulate(setup, sc, n, devices=n_dev, chunk_size=n)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        h.simulate(setup, sc, n, devices=n_dev, chunk_size=n)
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--setup", default="bs19-his")
    p.add_argument("--scenario", choices=("lap", "constant"), default="lap")
    p.add_argument("--runs", default="bs19-his")
    p.add_argument("--order", default="1,2,2,1", help="device counts of the pilot, in turn")
    p.add_argument("--no-runs", action="store_true", help="part 1 only")
    args = p.parse_args()
    h.enable_x64()
    sc = h.Lap("fs-paper") if args.scenario == "lap" else h.ConstantSpeed()
    setup = h.load_setup(args.setup)
    for n_dev in map(int, args.order.split(",")):
        print(json.dumps({"setup": args.setup, "scenario": args.scenario,
                          **pilot_seconds(setup, sc, n_dev)}), flush=True)
    if args.no_runs:
        return
    runs = h.load_setup(args.runs)
    for n in (4, 8, 16, 32, 64):
        # Below the engine's own rule: devices=2 with 4 seeds would run on one device.
        one = run_seconds(runs, n, 1)
        two = run_seconds(runs, n, 2) if n > A.PILOT_SEEDS else None
        print(json.dumps({"setup": args.runs, "seeds": n, "one_device_s": one,
                          "two_devices_s": two}), flush=True)


if __name__ == "__main__":
    main()
