"""Does the default step hold the metric tolerance on every seed, not only the pilot's?

    python benchmarks/archive/seed_convergence.py [--setup bs19-his] [--scenario lap] [--seeds 20]
        [--factor 8]

Runs ``--setup`` on ``--scenario`` (``lap``: the fs-paper lap; ``constant``: 24 s at 25 m/s)
for seeds ``0 … seeds-1`` at the engine's default (the method and step its pilot chose from
seeds 0-3, and a finer step for each seed its per-seed check refined), and again with the
same method at ``1/factor`` of the pilot's step for every seed. For each seed it
prints the worst relative difference over the RMS/std metrics and which metric it is: with
the method's observed order near 2, the finer solve's own error is about ``factor²`` times
smaller, so the difference is the default's error on that seed to within a few percent.
Prints one JSON object (``seeds_over_tolerance`` counts the seeds whose difference exceeds
the tolerance; ``worst`` the largest). benchmarks/README.md (2026-12-21) and docs/solver.md
have what it found: on ``bs19-his``'s lap, before the per-seed check, seed 4 was 5% off at
the default step; with it, no seed of 100 is over 0.1%.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import hics_jax as h
from hics_jax.engine import CONTACT_METRICS, METRICS


def seed_errors(setup, scenario, seeds, factor: float) -> dict:
    """The default run's per-seed worst relative difference to a run at ``1/factor`` of its step."""
    keys = [k for k in METRICS if k not in CONTACT_METRICS]
    run = h.simulate(setup, scenario, seeds, progress=False)
    fine = h.simulate(setup, scenario, seeds, progress=False,
                      solver=h.SolverConfig(method=run.solver, dt=run.step["step"] / factor))
    rel = np.array([[abs(float(run.metrics[k][i]) / float(fine.metrics[k][i]) - 1.0)
                     for k in keys] for i in range(len(seeds))])
    worst = rel.max(axis=1)
    tol = run.step["tolerance"]
    return {
        "solver": run.solver, "step": run.step, "fine_step": run.step["step"] / factor,
        "per_seed": {int(s): {"worst": float(w), "metric": keys[int(rel[i].argmax())]}
                     for i, (s, w) in enumerate(zip(seeds, worst, strict=True))},
        "seeds_over_tolerance": int(np.sum(worst > tol)) if tol is not None else None,
        "worst": float(worst.max()),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--setup", default="bs19-his")
    p.add_argument("--scenario", choices=("lap", "constant"), default="lap")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--factor", type=float, default=8.0)
    args = p.parse_args()
    h.enable_x64()
    scenario = h.Lap("fs-paper") if args.scenario == "lap" else h.ConstantSpeed()
    out = seed_errors(h.load_setup(args.setup), scenario, np.arange(args.seeds), args.factor)
    print(json.dumps({"setup": args.setup, "scenario": args.scenario, **out}, indent=1))


if __name__ == "__main__":
    main()
