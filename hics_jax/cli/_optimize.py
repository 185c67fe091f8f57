"""``hics optimize SETUP``: tune suspension parameters for grip and pitch, or for lap time
(``--objective laptime``), docs/optimisation.md.

Settings come from, in increasing priority: the defaults, an ``[optimize]`` table in the
``--config`` TOML, and the command-line flags. The library parses the table and owns the
defaults (:func:`hics_jax.optimize.read_optimize_config`, :func:`optimize_defaults`). Example
config::

    [optimize]
    free = ["k_b", "c_b", "c_p"]
    scenario = "constant"        # constant | lap | both
    seeds = 12
    steps = 40
    [optimize.weights]
    grip = 0.5
    pitch = 0.5
    [optimize.limits]
    roll_gradient = 1.5          # deg/g
    ride_height = "40 mm"
    aero_speed = "25 m/s"
    [optimize.bounds]
    k_b = ["100 kN/m", "600 kN/m"]
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .._errors import InputError
from .._registry import names
from ._common import (
    DURATION_MAX,
    SPEED_MAX,
    add_lap_model_options,
    as_flags,
    axle_only_options,
    float_in,
    positive_float,
    positive_int,
)

NAME = "optimize"
HELP = ("tune the suspension for grip and pitch, or for lap time, with optax, under roll and "
        "ride-height limits")

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("setup", metavar="SETUP", help="built-in name or setup TOML path")
    p.add_argument("--config", default=None, help="TOML file with an [optimize] table")
    p.add_argument("--free", default=None,
                   help="comma-separated parameters (HIS: " + ",".join(names("his"))
                        + "; passive: " + ",".join(names("passive")) + ")")
    p.add_argument("--scenario", choices=("constant", "lap", "both"), default=None,
                   help="what the objective is taken over (constant)")
    p.add_argument("--speed", type=float_in("--speed", 0, SPEED_MAX, "m/s"), default=None,
                   help="m/s (25)")
    p.add_argument("--duration", type=float_in("--duration", 0, DURATION_MAX, "s"), default=None,
                   help="constant-speed run length, s (8)")
    p.add_argument("--track", default=None, help="lap track (fs-paper)")
    p.add_argument("--seeds", type=positive_int("--seeds"), default=None,
                   help="training seeds 0..N-1 (12)")
    p.add_argument("--val-seeds", type=positive_int("--val-seeds"), default=None,
                   help="held-out seeds (12)")
    p.add_argument("--val-offset", type=positive_int("--val-offset", 0), default=None,
                   help="first held-out seed index (10000)")
    p.add_argument("--steps", type=positive_int("--steps", 0), default=None, help="(40)")
    p.add_argument("--lr", type=positive_float("--lr"), default=None,
                   help="Adam learning rate in log units (0.05)")
    p.add_argument("--clip-norm", type=positive_float("--clip-norm"), default=None,
                   help="gradient clipping norm, log units (1.0)")
    p.add_argument("--val-every", type=positive_int("--val-every"), default=None, help="(5)")
    p.add_argument("--patience", type=positive_int("--patience"), default=None,
                   help="validations without improvement before stopping (3)")
    p.add_argument("--bound-factor", type=positive_float("--bound-factor"), default=None,
                   help="keep unbounded parameters within [p0/F, p0*F] (4)")
    p.add_argument("--w-grip", type=float, default=None, help="grip weight (0.5)")
    p.add_argument("--w-pitch", type=float, default=None, help="pitch weight (0.5)")
    p.add_argument("--roll-limit", type=positive_float("--roll-limit"), default=None,
                   help="roll gradient limit, deg/g (1.5)")
    p.add_argument("--ride-height-limit", type=positive_float("--ride-height-limit"),
                   default=None, help="static aero ride-height change limit, m (0.040)")
    p.add_argument("--aero-speed", type=positive_float("--aero-speed"), default=None,
                   help="speed of the ride-height limit, m/s (25)")
    p.add_argument("--master-seed", type=positive_int("--master-seed", 0), default=None,
                   help="the study's master seed (0)")
    p.add_argument("--objective", choices=("grip-pitch", "laptime"), default=None,
                   help="grip-pitch (default), or laptime: the mean ride-coupled lap time "
                        "on --track (hics laptime's), under the same limits")
    add_lap_model_options(p, "--lap-model", segment_mean=False)  # with --objective laptime
    p.add_argument("--method", choices=("adam", "random"), default=None,
                   help="adam (default) or the gradient-free random-search baseline")
    p.add_argument("--samples", type=positive_int("--samples"), default=None,
                   help="random search: number of forward evaluations (100)")
    p.add_argument("--search-seed", type=positive_int("--search-seed", 0), default=None,
                   help="random search: seed of the samples drawn (0)")
    p.add_argument("--out", default=None, help="write the best setup to this TOML file")
    p.add_argument("--checkpoint", default=None, help="JSON checkpoint, written every step")
    p.add_argument("--resume", action="store_true", help="continue from --checkpoint")
    p.add_argument("--report", default=None, metavar="DIR",
                   help="write history.png and before_after.md into DIR")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument("--no-history", action="store_true", help="leave the history out of JSON")


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    """Defaults (from the library's dataclasses), then the config file, then the flags."""
    from ..optimize import optimize_defaults, read_optimize_config

    cfg = optimize_defaults()
    if args.config is not None:
        cfg.update(read_optimize_config(args.config))
    for k in cfg:
        v = getattr(args, k, None)
        if v is not None:
            cfg[k] = v
    for flag, key in (("w_grip", "w_grip"), ("w_pitch", "w_pitch"),
                      ("roll_limit", "limit_roll_gradient"),
                      ("ride_height_limit", "limit_ride_height"),
                      ("aero_speed", "limit_aero_speed")):
        v = getattr(args, flag)
        if v is not None:
            cfg[key] = v
    return cfg


def run(args: argparse.Namespace) -> dict:
    import time

    from .. import load_setup
    from ..optimize import (
        Problem,
        make_scenarios,
        optimize,
        random_search,
        train_config,
        weights_and_limits,
    )

    t0 = time.perf_counter()
    cfg = _settings(args)
    setup = load_setup(args.setup)
    free = _checked(args, cfg, setup.model)  # exit 2 before any solve
    scenarios = make_scenarios(cfg["scenario"], speed=cfg["speed"], duration=cfg["duration"],
                               track=cfg["track"])
    problem = Problem(scenarios=scenarios, master_seed=int(cfg["master_seed"]))
    try:  # the settings' own checks, spelt as this command's flags
        weights, limits = weights_and_limits(cfg)
        train = train_config(cfg)
    except InputError as err:
        raise as_flags(err, *_SETTING_FLAGS) from None
    progress = False if args.no_progress else True
    objective = cfg["objective"]
    laptime = None
    if objective == "laptime":
        from ..laptime import AxleLapConfig, LapTimeConfig

        args.lap_model = args.lap_model or "axle"  # the default lap, as hics laptime's
        if args.lap_model == "axle":
            # an adjoint to 1e-3 is ample for a descent direction, and a third of the cost
            laptime = AxleLapConfig(track=cfg["track"], master_seed=problem.master_seed,
                                    mu=args.mu, segment_mean=True, max_iterations=20,
                                    adjoint_tol=1e-3)
        else:
            axle_only_options(args, "--lap-model")
            laptime = LapTimeConfig(track=cfg["track"], master_seed=problem.master_seed)
        scenarios = ()
    elif args.lap_model is not None or args.mu is not None:
        raise InputError("--lap-model, --mu: only with --objective laptime")
    common = dict(problem=problem, weights=weights, limits=limits,
                  bounds=cfg["bounds"], config=train, progress=progress,
                  objective=objective, laptime=laptime)
    try:
        if cfg["method"] == "adam":
            res = optimize(setup, free, checkpoint=args.checkpoint, resume=args.resume, **common)
        else:
            res = random_search(setup, free, samples=int(cfg["samples"]),
                                seed=int(cfg["search_seed"]), **common)
    except InputError as err:
        raise as_flags(err, "resume", "checkpoint", "samples", "free") from None
    payload = _payload(args, setup, cfg, res, problem, train, weights, scenarios, t0)
    _write_outputs(args, cfg, setup, res, payload)
    sys.stderr.flush()
    return payload


_SETTING_FLAGS = ("bound_factor", "lr", "clip_norm", "steps", "seeds", "val_seeds",
                  "val_offset", "val_every", "patience", "w_grip", "w_pitch", "aero_speed")


def _checked(args: argparse.Namespace, cfg: dict, model: str):
    """The free parameters, once every setting that can be refused before a solve is checked
    (one line, exit 2)."""
    from ..optimize import OBJECTIVES, parse_free

    try:
        free = parse_free(cfg["free"], model)
    except InputError as err:
        err = as_flags(err, **{"free parameters": "--free"})
        raise err if str(err).startswith("--free:") else InputError(f"--free: {err}") from None
    for k in ("seeds", "val_seeds", "val_every", "patience", "samples"):
        if cfg[k] < 1:
            raise InputError(f"{k}: must be >= 1, got {cfg[k]}")
    if args.resume and not args.checkpoint:
        raise InputError("--resume: needs --checkpoint PATH")
    if cfg["method"] not in ("adam", "random"):
        raise InputError(f"method: expected adam or random, got {cfg['method']!r}")
    if cfg["objective"] not in OBJECTIVES:
        raise InputError(f"objective: expected one of {', '.join(OBJECTIVES)}, "
                         f"got {cfg['objective']!r}")
    return free


def _payload(args, setup, cfg: dict, res, problem, train, weights, scenarios,
             t0: float) -> dict:
    """The command's JSON object: the run's settings, then the result's own record."""
    import time

    objective = cfg["objective"]
    body = res.as_json()
    return {
        "setup": setup.name,
        "model": setup.model,
        "method": cfg["method"],
        "objective_kind": objective,
        **({"lap_model": args.lap_model} if objective == "laptime" else {}),
        "scenario": "lap time" if objective == "laptime" else cfg["scenario"],
        "scenario_detail": ([{"track": cfg["track"]}] if objective == "laptime"
                            else [s.describe() for s in scenarios]),
        "seeds": train.n_train,
        "val_seeds": train.n_val,
        "val_offset": train.val_offset,
        "master_seed": problem.master_seed,
        "weights": {"grip": weights.grip, "pitch": weights.pitch},
        "objective": {w: {"initial": body["initial"][w]["objective"],
                          "final": body["final"][w]["objective"]} for w in ("train", "val")},
        **body,
        "wall_time_s": time.perf_counter() - t0,
    }


def _write_outputs(args, cfg: dict, setup, res, payload: dict) -> None:
    """The best setup's TOML and the report, where asked; their paths go in ``payload``."""
    from ..optimize import write_report, write_setup_toml

    if args.out:
        import dataclasses

        # The name is a static field: replace it rather than tree_at it (which keeps the
        # tyre contact, stops and gravity flag of the setup).
        best = dataclasses.replace(res.setup, name=f"{setup.name}-optimized")
        desc = (f"hics optimize {setup.name} ({cfg['method']}, {cfg['scenario']}): "
                f"held-out objective {payload['final']['val']['objective']:.4f}")
        payload["out"] = str(write_setup_toml(best, args.out, description=desc))
    if args.report:
        payload["report"] = write_report(payload, args.report)
    if args.no_history:
        payload.pop("history")


def render(payload: dict) -> str:
    lines = [f"{payload['setup']} ({payload['model']}), {payload['method']} on "
             f"{payload['scenario']}: {payload['steps_run']} steps, "
             f"{payload['wall_time_s']:.1f} s"]
    for w in ("train", "val"):
        o = payload["objective"][w]
        lines.append(f"  objective {w:<5} {o['initial']:.4f} -> {o['final']:.4f} "
                     f"({100 * (o['final'] / o['initial'] - 1):+.1f}%)")
    for k, c in payload["constraints"]["final"].items():
        lines.append(f"  {k:<26} {c['value']:.5g} (limit {c['limit']:.5g}) "
                     f"{'ok' if c['satisfied'] else 'VIOLATED'}")
    for n, p in payload["parameters"].items():
        if not isinstance(p["initial"], list):
            lines.append(f"  {n:<6} {p['initial']:.6g} -> {p['final']:.6g} {p['unit']}")
    if "out" in payload:
        lines.append(f"  wrote {payload['out']}")
    return "\n".join(lines)
