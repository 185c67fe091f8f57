"""``hics optimize SETUP``: tune suspension parameters for grip and pitch (docs/optimisation.md).

Settings come from, in increasing priority: the defaults, an ``[optimize]`` table in the
``--config`` TOML, and the command-line flags. Example config::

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
from pathlib import Path
from typing import Any

from .._errors import InputError
from .._registry import kind_of, names
from ._common import positive_float, positive_int

NAME = "optimize"
HELP = "tune the suspension for grip and pitch with optax, under roll and ride-height limits"

# Defaults of the settings that the config may also give: key -> (default, kind).
_DEFAULTS: dict[str, Any] = {
    "free": None, "scenario": "constant", "speed": 25.0, "duration": 8.0, "track": "fs-paper",
    "seeds": 12, "val_seeds": 12, "val_offset": 10_000, "steps": 40, "lr": 0.05,
    "clip_norm": 1.0, "val_every": 5, "patience": 3, "bound_factor": 4.0, "master_seed": 0,
    "method": "adam", "samples": 100, "search_seed": 0,
}
_INT_KEYS = ("seeds", "val_seeds", "val_offset", "steps", "val_every", "patience",
             "master_seed", "samples", "search_seed")
_FLOAT_KIND = {"speed": "velocity", "duration": "time", "lr": "dimensionless",
               "clip_norm": "dimensionless", "bound_factor": "dimensionless"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("setup", metavar="SETUP", help="built-in name or setup TOML path")
    p.add_argument("--config", default=None, help="TOML file with an [optimize] table")
    p.add_argument("--free", default=None,
                   help="comma-separated parameters (HIS: " + ",".join(names("his"))
                        + "; passive: " + ",".join(names("passive")) + ")")
    p.add_argument("--scenario", choices=("constant", "lap", "both"), default=None)
    p.add_argument("--speed", type=positive_float("--speed"), default=None, help="m/s (25)")
    p.add_argument("--duration", type=positive_float("--duration"), default=None,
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
    p.add_argument("--clip-norm", type=positive_float("--clip-norm"), default=None)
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
    p.add_argument("--master-seed", type=positive_int("--master-seed", 0), default=None)
    p.add_argument("--method", choices=("adam", "random"), default=None,
                   help="adam (default) or the gradient-free random-search baseline")
    p.add_argument("--samples", type=positive_int("--samples"), default=None,
                   help="random search: number of forward evaluations (100)")
    p.add_argument("--search-seed", type=positive_int("--search-seed", 0), default=None)
    p.add_argument("--out", default=None, help="write the best setup to this TOML file")
    p.add_argument("--checkpoint", default=None, help="JSON checkpoint, written every step")
    p.add_argument("--resume", action="store_true", help="continue from --checkpoint")
    p.add_argument("--report", default=None, metavar="DIR",
                   help="write history.png and before_after.md into DIR")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument("--no-history", action="store_true", help="leave the history out of JSON")


def _read_config(path: str | None) -> dict[str, Any]:
    """The [optimize] table of ``path``, validated, values in SI."""
    if path is None:
        return {}
    from .._config import read_toml
    from .._units import parse_quantity

    raw = read_toml(Path(path), "optimize config")
    table = raw.get("optimize")
    if not isinstance(table, dict):
        raise InputError(f"{Path(path).name}: missing table [optimize]")
    where = f"{Path(path).name} [optimize]"
    allowed = set(_DEFAULTS) | {"weights", "limits", "bounds"}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r} (allowed: "
                         f"{', '.join(sorted(allowed))})")
    out: dict[str, Any] = {}
    for k, v in table.items():
        w = f"{where} {k}"
        if k in ("weights", "limits", "bounds"):
            if not isinstance(v, dict):
                raise InputError(f"{w}: expected a table")
            continue
        if k == "free":
            if isinstance(v, list) and all(isinstance(x, str) for x in v):
                out[k] = ",".join(v)
            elif isinstance(v, str):
                out[k] = v
            else:
                raise InputError(f"{w}: expected a list of names")
        elif k in ("scenario", "track", "method"):
            if not isinstance(v, str):
                raise InputError(f"{w}: expected a string, got {v!r}")
            out[k] = v
        elif k in _INT_KEYS:
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise InputError(f"{w}: expected an integer >= 0, got {v!r}")
            out[k] = v
        else:
            x = parse_quantity(v, _FLOAT_KIND[k], w)
            if not x > 0:
                raise InputError(f"{w}: must be > 0, got {v!r}")
            out[k] = x
    wt = table.get("weights", {})
    for k in wt:
        if k not in ("grip", "pitch"):
            raise InputError(f"{where}.weights: unknown key {k!r} (allowed: grip, pitch)")
        out[f"w_{k}"] = parse_quantity(wt[k], "dimensionless", f"{where}.weights {k}")
    lim = table.get("limits", {})
    kinds = {"roll_gradient": "dimensionless", "ride_height": "length",
             "aero_speed": "velocity", "penalty": "dimensionless"}
    for k, v in lim.items():
        if k not in kinds:
            raise InputError(f"{where}.limits: unknown key {k!r} (allowed: "
                             f"{', '.join(kinds)})")
        x = parse_quantity(v, kinds[k], f"{where}.limits {k}")
        if not x > 0:
            raise InputError(f"{where}.limits {k}: must be > 0, got {v!r}")
        out[f"limit_{k}"] = x
    bounds = {}
    for k, v in table.get("bounds", {}).items():
        try:
            kind = kind_of(k)
        except InputError:
            raise InputError(f"{where}.bounds: unknown parameter {k!r}") from None
        if not (isinstance(v, list) and len(v) == 2):
            raise InputError(f"{where}.bounds {k}: expected [lower, upper]")
        bounds[k] = tuple(parse_quantity(x, kind, f"{where}.bounds {k}") for x in v)
    out["bounds"] = bounds
    return out


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    cfg = dict(_DEFAULTS)
    cfg.update(_read_config(args.config))
    for k in _DEFAULTS:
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
        Limits,
        Problem,
        TrainConfig,
        Weights,
        make_scenarios,
        optimize,
        parse_free,
        random_search,
        write_setup_toml,
    )
    from ..optimize._report import write_report

    t0 = time.perf_counter()
    cfg = _settings(args)
    setup = load_setup(args.setup)
    try:  # exit 2 on a bad name, before any solve
        free = parse_free(cfg["free"], setup.model)
    except InputError as err:
        raise InputError(f"--free: {err}") from None
    for k in ("seeds", "val_seeds", "val_every", "patience", "samples"):
        if cfg[k] < 1:
            raise InputError(f"{k}: must be >= 1, got {cfg[k]}")
    if args.resume and not args.checkpoint:
        raise InputError("--resume: needs --checkpoint PATH")
    if cfg["method"] not in ("adam", "random"):
        raise InputError(f"method: expected adam or random, got {cfg['method']!r}")
    scenarios = make_scenarios(cfg["scenario"], speed=cfg["speed"], duration=cfg["duration"],
                               track=cfg["track"])
    problem = Problem(scenarios=scenarios, master_seed=int(cfg["master_seed"]))
    weights = Weights(grip=float(cfg.get("w_grip", 0.5)), pitch=float(cfg.get("w_pitch", 0.5)))
    d = Limits()
    limits = Limits(
        roll_gradient=float(cfg.get("limit_roll_gradient", d.roll_gradient)),
        ride_height=float(cfg.get("limit_ride_height", d.ride_height)),
        aero_speed=float(cfg.get("limit_aero_speed", d.aero_speed)),
        penalty=float(cfg.get("limit_penalty", d.penalty)),
    )
    train = TrainConfig(
        steps=int(cfg["steps"]), lr=float(cfg["lr"]), clip_norm=float(cfg["clip_norm"]),
        n_train=int(cfg["seeds"]), n_val=int(cfg["val_seeds"]),
        val_offset=int(cfg["val_offset"]), val_every=int(cfg["val_every"]),
        patience=int(cfg["patience"]), bound_factor=float(cfg["bound_factor"]),
    )
    progress = False if args.no_progress else True
    common = dict(problem=problem, weights=weights, limits=limits,
                  bounds=cfg.get("bounds", {}), config=train, progress=progress)
    if cfg["method"] == "adam":
        res = optimize(setup, free, checkpoint=args.checkpoint, resume=args.resume, **common)
    else:
        res = random_search(setup, free, samples=int(cfg["samples"]),
                            seed=int(cfg["search_seed"]), **common)
    body = res.as_json()
    payload = {
        "setup": setup.name,
        "model": setup.model,
        "method": cfg["method"],
        "scenario": cfg["scenario"],
        "scenario_detail": [s.describe() for s in scenarios],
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
    if args.out:
        import dataclasses

        # The name is a static field: replace it rather than tree_at it (which keeps the
        # tyre contact, stops and gravity flag of the setup).
        best = dataclasses.replace(res.setup, name=f"{setup.name}-optimized")
        desc = (f"hics optimize {setup.name} ({cfg['method']}, {cfg['scenario']}): "
                f"held-out objective {body['final']['val']['objective']:.4f}")
        payload["out"] = str(write_setup_toml(best, args.out, description=desc))
    if args.report:
        payload["report"] = write_report(payload, args.report)
    if args.no_history:
        payload.pop("history")
    sys.stderr.flush()
    return payload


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
