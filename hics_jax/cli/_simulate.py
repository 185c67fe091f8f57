"""``hics simulate SETUP``: Monte Carlo over road seeds, aggregated metrics as JSON."""

from __future__ import annotations

import argparse

import numpy as np

from ._common import (
    add_run_options,
    dtype_from_args,
    positive_int,
    road_from_args,
    scenario_from_args,
    solver_from_args,
)

NAME = "simulate"
HELP = "simulate a setup over N random ISO 8608 roads and report its metrics (docs/conventions.md)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("setup", metavar="SETUP", help="built-in name or setup TOML path")
    p.add_argument("--seeds", type=positive_int("--seeds"), default=None,
                   help="road seeds (default 20; with --road-file only 1, since every seed "
                        "would drive the same profile)")
    p.add_argument("--seed-offset", type=positive_int("--seed-offset", 0), default=0,
                   help="index of the first road seed")
    p.add_argument("--per-seed", action="store_true", help="also list every seed's metrics")
    p.add_argument("--out", default=None, help="write the per-seed results to a .nc file")
    p.add_argument("--road-file", default=None, metavar="PROFILE.csv",
                   help="drive over a measured profile (columns s, left, right in m) instead of "
                        "random roads; its mean is removed")
    p.add_argument("--detrend", action="store_true",
                   help="with --road-file: also remove each track's linear trend")
    add_run_options(p)


def run(args: argparse.Namespace) -> dict:
    from .. import load_setup, simulate
    from .._errors import InputError

    setup = load_setup(args.setup)
    scenario = scenario_from_args(args)
    if args.detrend and not args.road_file:
        raise InputError("--detrend: only with --road-file")
    if args.road_file and args.seeds not in (None, 1):
        raise InputError(f"--seeds: a --road-file run has one seed (every seed would drive the "
                         f"same profile), got {args.seeds}")
    if args.seeds is None:
        args.seeds = 1 if args.road_file else 20
    road = road_from_args(args)
    if args.road_file:
        from dataclasses import replace

        road = replace(road, file=args.road_file, detrend=args.detrend)
    seeds = np.arange(args.seed_offset, args.seed_offset + args.seeds)
    res = simulate(
        setup, scenario, seeds,
        master_seed=args.master_seed,
        road=road,
        solver=solver_from_args(args),
        chunk_size=args.chunk_size,
        dtype=dtype_from_args(args),
        progress=True if args.progress else None,
    )
    agg = res.aggregate()
    status = np.asarray(res.status)
    payload = {
        "setup": setup.name,
        "model": setup.model,
        "scenario": scenario.name,
        "scenario_detail": scenario.describe(),
        "seeds": int(args.seeds),
        "seed_offset": int(args.seed_offset),
        "master_seed": int(args.master_seed),
        "road_file": args.road_file,
        "step": res.step,
        "n_failed": res.n_failed,
        "failures": failure_counts(status),
        "failed_seeds": [int(s) for s, ok in zip(res.seeds, res.ok, strict=True) if not ok],
        "solver": res.solver,
        "dtype": res.dtype,
        "metrics": {k: {"mean": v["mean"], "std": v["std"], "ci95": v["ci95"]}
                    for k, v in agg.items()},
    }
    if args.per_seed:
        payload["per_seed"] = res.per_seed()
        payload["per_seed"]["seed"] = [int(s) for s in res.seeds]
        payload["per_seed"]["status"] = [int(s) for s in np.asarray(res.status)]
    if args.out:
        payload["out"] = str(res.save(args.out))
    return payload


def failure_counts(status) -> dict[str, int]:
    """Failed seeds by cause, from the engine's per-seed status codes."""
    from ..engine import STATUS_DIVERGED, STATUS_NONFINITE, STATUS_SOLVER_FAILED

    status = np.asarray(status)
    return {"solver_failed": int(np.sum(status == STATUS_SOLVER_FAILED)),
            "non_finite": int(np.sum(status == STATUS_NONFINITE)),
            "diverged": int(np.sum(status == STATUS_DIVERGED))}


def render(payload: dict) -> str:
    lines = [
        f"{payload['setup']} on {payload['scenario']}: {payload['seeds']} seeds "
        f"({payload['n_failed']} failed), solver {payload['solver']}",
        f"{'metric':<24}{'mean':>13}{'std':>13}{'95% CI':>28}",
    ]
    for k, v in payload["metrics"].items():
        lo, hi = v["ci95"]
        if v["mean"] is None or v["mean"] != v["mean"]:
            lines.append(f"{k:<24}{'-':>13}{'-':>13}   (no seed succeeded)")
            continue
        lines.append(f"{k:<24}{v['mean']:>13.5g}{v['std']:>13.4g}   [{lo:.5g}, {hi:.5g}]")
    return "\n".join(lines)
