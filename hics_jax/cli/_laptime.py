"""``hics laptime SETUP``: the lap time a setup buys, with the ride fed back into the lap."""

from __future__ import annotations

import argparse

import numpy as np

from ._common import (
    add_lap_model_options,
    add_run_options,
    axle_only_options,
    dtype_from_args,
    nonnegative_float,
    positive_float,
    positive_int,
    road_from_args,
    solver_from_args,
)

NAME = "laptime"
HELP = ("lap time of a setup over N road seeds: ride Monte Carlo and a load-sensitive, "
        "aero-mapped lap at a fixed point, with the base lap and where the time goes "
        "(docs/laptime.md)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("setup", metavar="SETUP", help="built-in name or setup TOML path")
    p.add_argument("--track", default="fs-paper", help="fs-paper or a track TOML (standing start)")
    p.add_argument("--seeds", type=positive_int("--seeds"), default=8, help="road seeds (8)")
    p.add_argument("--seed-offset", type=positive_int("--seed-offset", 0), default=0,
                   help="index of the first road seed")
    p.add_argument("--pdy2", type=float, default=None,
                   help="override the vehicle's [laptime] pdy2 (tyre load sensitivity)")
    p.add_argument("--aero-pitch-loss", type=nonnegative_float("--aero-pitch-loss"),
                   default=None, help="override the share of C_L lost at aero_pitch_angle")
    p.add_argument("--aero-heave", type=float, default=None,
                   help="override the relative change of C_L per metre of ride-height rise")
    p.add_argument("--tol", type=positive_float("--tol"), default=None,
                   help="fixed-point tolerance on the lap time, s (axle 1e-6, point-mass "
                        "5e-3)")
    p.add_argument("--max-iterations", type=positive_int("--max-iterations"), default=None,
                   help="most ride Monte Carlos of the fixed point (axle 20, point-mass 15)")
    p.add_argument("--relaxation", type=positive_float("--relaxation"), default=None,
                   help="share of each iteration's change taken, in (0, 1] (axle: "
                        "Anderson's mixing, 1; point-mass 0.6)")
    add_lap_model_options(p)
    p.add_argument("--plot", default=None, metavar="FILE.png",
                   help="draw where the time goes, corner by corner")
    add_run_options(p, scenario=False)


def run(args: argparse.Namespace) -> dict:
    import dataclasses

    from .. import load_setup
    from .._errors import InputError
    from ..laptime import ZERO, LapTimeConfig, lap_time

    setup = load_setup(args.setup)
    params = setup.vehicle.laptime or ZERO
    if args.pdy2 is not None:
        params = dataclasses.replace(params, pdy2=np.asarray(float(args.pdy2)))
    if args.aero_pitch_loss is not None:
        params = dataclasses.replace(params, aero_pitch_loss=np.asarray(args.aero_pitch_loss))
    if args.aero_heave is not None:
        params = dataclasses.replace(params, aero_heave=np.asarray(float(args.aero_heave)))
    if args.relaxation is not None and not 0 < args.relaxation <= 1:
        raise InputError(f"--relaxation: must lie in (0, 1], got {args.relaxation}")
    seeds = np.arange(args.seed_offset, args.seed_offset + args.seeds)
    model = args.model or "axle"
    given = {k: v for k, v in (("tol", args.tol), ("max_iterations", args.max_iterations),
                               ("relaxation", args.relaxation)) if v is not None}
    if model == "axle":
        from ..laptime import AxleLapConfig, axle_lap_time

        acfg = AxleLapConfig(road=road_from_args(args), solver=solver_from_args(args),
                             master_seed=args.master_seed, params=params, mu=args.mu,
                             segment_mean=args.segment_mean is not False,
                             **{"max_iterations": 20} | given)
        res = axle_lap_time(setup, args.track, seeds, config=acfg,
                            dtype=dtype_from_args(args))
    else:
        axle_only_options(args)
        cfg = LapTimeConfig(road=road_from_args(args), solver=solver_from_args(args),
                            master_seed=args.master_seed, params=params,
                            **{"tol": 5e-3, "max_iterations": 15, "relaxation": 0.6} | given)
        res = lap_time(setup, args.track, seeds, config=cfg, dtype=dtype_from_args(args))
    payload = res.as_json()
    payload["model"] = model
    payload["iso_class"] = args.iso_class.upper()
    payload["seed_offset"] = int(args.seed_offset)
    if args.plot:
        from ..laptime import plot_time_loss

        payload["plot"] = str(plot_time_loss(res, args.plot))
    return payload


def render(payload: dict) -> str:
    lt = payload["lap_time_s"]
    lo, hi = lt["ci95"]
    lines = [
        f"{payload['setup']} on {payload['track']} (ISO class {payload['iso_class']}, "
        f"{payload['seeds']} seeds, {payload['iterations']} iterations)",
        f"base lap (rigid car, smooth road)  {payload['base_lap_time_s']:.3f} s",
        f"lap time                           {lt['mean']:.3f} s  95% CI [{lo:.3f}, {hi:.3f}]",
        "time lost to:",
    ]
    for k, v in payload["breakdown_s"].items():
        lines.append(f"  {k:<32} {v:+.3f} s")
    lines.append(f"{'segment':<28}{'base s':>9}{'lap s':>9}{'loss s':>9}")
    for seg in payload["segments"]:
        lines.append(f"{seg['name']:<28}{seg['base_s']:>9.3f}{seg['lap_s']:>9.3f}"
                     f"{seg['loss_s']:>+9.3f}")
    return "\n".join(lines)
