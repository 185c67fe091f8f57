"""Issue 40: S setups x N seeds as one batch against S separate runs.

Builds ``--setups`` variants of one car (its ``k_r``, the HIS's roll stiffness or a
passive car's rear springs, spread over × 0.8 … 1.2) and runs them on one scenario twice over:
``simulate`` one setup after another, then ``simulate_setups(..., batch_setups=True)``, then
``simulate_setups`` as it runs by default (on a CPU: the setups side by side, one thread a
core), in turn, ``--reps`` times, in one process. The first round pays the compiles; the later
ones are run time only (each run pilots its own step: a library call outside a
``StepCache`` block remembers none). Every setup's numbers are compared between the two.

    python benchmarks/setups_batched.py --model bs19-his --scenario lap --setups 20 --seeds 12
    python benchmarks/setups_batched.py --model bs19-his --scenario constant --setups 20 --seeds 12
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np

import hics_jax as h
from hics_jax.engine import simulate_setups

HERE = Path(__file__).resolve().parent


def variants(model: str, n: int) -> list:
    base = h.load_setup(model)
    sus = base.suspension
    field = "k_r"  # the HIS's roll unit, a passive car's rear springs
    scales = np.linspace(0.8, 1.2, n)
    return [dataclasses.replace(
        base, name=f"{base.name} {field}x{s:.3f}",
        suspension=dataclasses.replace(sus, **{field: getattr(sus, field) * s}))
        for s in scales]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default="bs19-his")
    ap.add_argument("--scenario", choices=("lap", "constant"), default="lap")
    ap.add_argument("--setups", type=int, default=20)
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    h.enable_x64()
    from _machine import machine

    info = machine()
    sc = h.Lap("fs-paper") if args.scenario == "lap" else h.ConstantSpeed()
    setups = variants(args.model, args.setups)
    rounds = []
    for rep in range(args.reps):
        t0 = time.perf_counter()
        alone = [h.simulate(s, sc, args.seeds, progress=False) for s in setups]
        np.asarray(alone[-1].metrics["bounce_rms"])
        t_sep = time.perf_counter() - t0
        t0 = time.perf_counter()
        batched = simulate_setups(setups, sc, args.seeds, batch_setups=True, progress=False)
        np.asarray(batched[-1].metrics["bounce_rms"])
        t_bat = time.perf_counter() - t0
        t0 = time.perf_counter()
        default = simulate_setups(setups, sc, args.seeds, progress=False)
        np.asarray(default[-1].metrics["bounce_rms"])
        t_def = time.perf_counter() - t0
        worst = max(
            float(np.max(np.abs(np.asarray(b.metrics[k]) / np.asarray(a.metrics[k]) - 1)))
            for a, b in zip(alone, batched, strict=True)
            for k in ("bounce_rms", "roll_rms", "pitch_rms"))
        same = all(np.array_equal(np.asarray(a.metrics[k]), np.asarray(b.metrics[k]),
                                  equal_nan=True)
                   for a, b in zip(alone, default, strict=True) for k in a.metrics)
        row = {"round": rep, "separate_s": t_sep, "batched_s": t_bat,
               "speedup": t_sep / t_bat, "worst_rel_diff_rms": worst,
               "default_s": t_def, "default_speedup": t_sep / t_def,
               "default_bitwise_separate": same,
               "steps_ms": [round(r.step["step"] * 1e3, 4) for r in batched],
               "seeds_refined": [r.step.get("seeds_refined", 0) for r in batched],
               "load_avg": os.getloadavg()}
        rounds.append(row)
        print(json.dumps(row), flush=True)
    tag = time.strftime("%d%b_%H%M").lower()
    out = Path(args.out or HERE / "results" /
               f"setups_batched_{args.model}_{args.scenario}_{args.setups}x{args.seeds}_{tag}.json")
    out.write_text(json.dumps({"args": vars(args), "machine": info, "rounds": rounds}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
