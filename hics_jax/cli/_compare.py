"""``hics compare A B``: two setups on the same road seeds, paired differences and verdicts."""

from __future__ import annotations

import argparse

import numpy as np

from ._common import (
    add_lap_model_options,
    add_run_options,
    axle_only_options,
    positive_float,
    positive_int,
    road_from_args,
    scenario_from_args,
    solver_from_args,
)

NAME = "compare"
HELP = ("compare setup B with setup A on the same road seeds: paired differences b - a, "
        "ratios b / a with 95% intervals, and a verdict per metric")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("a", metavar="A", help="the reference setup (built-in name or TOML path)")
    p.add_argument("b", metavar="B", help="the setup compared with it")
    p.add_argument("--seeds", type=positive_int("--seeds"), default=20, help="road seeds (20)")
    p.add_argument("--seed-offset", type=positive_int("--seed-offset", 0), default=0,
                   help="index of the first road seed")
    p.add_argument("--threshold", type=positive_float("--threshold"), default=5.0,
                   help="practical-relevance threshold of the verdicts, %% (5)")
    p.add_argument("--metric", action="append", default=None,
                   help="compare only this metric (repeatable; default all); lap_time: the "
                        "paired lap time of hics laptime on --track (docs/laptime.md)")
    p.add_argument("--pdy2", type=float, default=None,
                   help="with --metric lap_time: override the vehicle's tyre load sensitivity")
    p.add_argument("--aero-pitch-loss", type=float, default=None,
                   help="with --metric lap_time: override the aero map's pitch loss")
    add_lap_model_options(p)  # with --metric lap_time
    add_run_options(p)


def run(args: argparse.Namespace) -> dict:
    from .. import load_setup
    from .._errors import InputError
    from ..study import compare_setups

    if not args.threshold < 100:
        raise InputError(f"--threshold: must be < 100 %, got {args.threshold}")
    a, b = load_setup(args.a), load_setup(args.b)
    seeds = np.arange(args.seed_offset, args.seed_offset + args.seeds)
    if args.metric and "lap_time" in args.metric:
        return _lap_time(args, a, b, seeds)
    if args.pdy2 is not None or args.aero_pitch_loss is not None:
        raise InputError("--pdy2, --aero-pitch-loss: only with --metric lap_time")
    if args.model is not None or args.mu is not None or args.segment_mean is not None:
        raise InputError("--model, --mu, --segment-mean: only with --metric lap_time")
    try:
        c = compare_setups(
            a, b, scenario_from_args(args), seeds, threshold=args.threshold / 100.0,
            master_seed=args.master_seed, road=road_from_args(args),
            solver=solver_from_args(args),
            metrics=tuple(args.metric) if args.metric else None,
            progress=True if args.progress else None,
        )
    except InputError as err:
        msg = str(err)
        raise InputError(msg.replace("metrics: ", "--metric: ", 1)) from None
    payload = c.as_json()
    payload["n_failed"] = {"a": c.a.n_failed, "b": c.b.n_failed}
    payload["scenario"] = args.scenario
    payload["scenario_detail"] = c.a.scenario
    return payload


def _lap_time(args: argparse.Namespace, a, b, seeds) -> dict:
    """``--metric lap_time``: the paired lap-time difference (alone: it runs its own laps)."""
    from .._errors import InputError
    from ..laptime import LapTimeConfig
    from ..study import compare_lap_times

    others = [m for m in args.metric if m != "lap_time"]
    if others:
        raise InputError(f"--metric: lap_time is compared on its own, not with {others[0]!r}")
    import dataclasses

    from ..laptime import ZERO

    params = a.vehicle.laptime or ZERO
    if args.pdy2 is not None:
        params = dataclasses.replace(params, pdy2=np.asarray(float(args.pdy2)))
    if args.aero_pitch_loss is not None:
        if not args.aero_pitch_loss >= 0:
            raise InputError(f"--aero-pitch-loss: must be >= 0, got {args.aero_pitch_loss}")
        params = dataclasses.replace(params, aero_pitch_loss=np.asarray(args.aero_pitch_loss))
    model = args.model or "axle"
    if model == "axle":
        from ..laptime import AxleLapConfig

        cfg = AxleLapConfig(road=road_from_args(args), solver=solver_from_args(args),
                            master_seed=args.master_seed, params=params, mu=args.mu,
                            max_iterations=20, segment_mean=args.segment_mean is not False)
    else:
        axle_only_options(args)
        cfg = LapTimeConfig(road=road_from_args(args), solver=solver_from_args(args),
                            master_seed=args.master_seed, params=params)
    comp, ra, rb = compare_lap_times(a, b, seeds, track=args.track,
                                     threshold=args.threshold / 100.0, config=cfg)
    return {"a": a.name, "b": b.name, "scenario": "lap", "scenario_detail":
            {"type": "laptime", "track": args.track, "iso_class": args.iso_class.upper()},
            "seeds": len(seeds), "threshold": args.threshold / 100.0,
            "metrics": {"lap_time": comp.as_json()},
            "seed_indices": [int(i) for i in seeds],
            "per_seed": {"lap_time": {"a": np.asarray(ra.lap_time_s, float).tolist(),
                                      "b": np.asarray(rb.lap_time_s, float).tolist()}},
            "base_lap_time_s": {"a": ra.base_lap_time_s, "b": rb.base_lap_time_s},
            "breakdown_s": {"a": ra.breakdown_s, "b": rb.breakdown_s},
            "params": ra.params, "model": model,
            "iterations": {"a": ra.iterations, "b": rb.iterations}}


def render(payload: dict) -> str:
    lines = [f"{payload['b']} against {payload['a']} ({payload['scenario']}, "
             f"{payload['seeds']} paired seeds; equal within ±{100 * payload['threshold']:g}%)",
             f"{'metric':<22}{'a mean':>12}{'b mean':>12}{'b/a':>8}{'95% CI':>18}  verdict"]
    for k, m in payload["metrics"].items():
        lo, hi = m["ratio_ci95"]
        ci = "" if lo is None or np.isnan(lo) else f"[{lo:.3f}, {hi:.3f}]"
        ratio = m["ratio_mean"]
        r = "" if ratio is None or np.isnan(ratio) else f"{ratio:.3f}"
        lines.append(f"{k:<22}{m['a_mean']:>12.4g}{m['b_mean']:>12.4g}{r:>8}{ci:>18}  "
                     f"{m['verdict']}")
    return "\n".join(lines)
