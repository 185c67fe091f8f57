"""``hics spectral SETUP``: expected metrics from the frequency response (no Monte Carlo)."""

from __future__ import annotations

import argparse

from ._common import DURATION_MAX, SPEED_MAX, float_in

NAME = "spectral"
HELP = "expected time-std and RMS of every output from the frequency response (linear model)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("setup", metavar="SETUP", help="built-in name or setup TOML path")
    p.add_argument("--speed", type=float_in("--speed", 0, SPEED_MAX, "m/s"), default=25.0,
                   help="constant speed, m/s")
    p.add_argument("--duration", type=float_in("--duration", 0, DURATION_MAX, "s"), default=24.0,
                   help="run length the finite-time std is taken over, s")
    p.add_argument("--iso-class", default="A", help="ISO 8608 road class, A-H")


def run(args: argparse.Namespace) -> dict:
    from .. import ConstantSpeed, load_setup
    from ..engine import RoadSpec, spectral_prediction
    from ..inputs import iso_class_k

    setup = load_setup(args.setup)
    iso_class_k(args.iso_class)
    pred = spectral_prediction(
        setup, ConstantSpeed(speed=args.speed, duration=args.duration),
        RoadSpec(iso_class=args.iso_class.upper()),
    )
    import jax

    laws = {d.law for d in jax.tree_util.tree_leaves(
        setup.suspension, is_leaf=lambda x: hasattr(x, "law")) if hasattr(d, "law")}
    metrics = {}
    for out, p in pred.items():
        metrics[f"{out}_std"] = p["std"]
        metrics[f"{out}_rms"] = p["rms"]
        metrics[f"{out}_std_stationary"] = p["std_stationary"]
    return {
        "setup": setup.name,
        "model": setup.model,
        "linear": laws == {"linear"},
        "speed_mps": args.speed,
        "duration_s": args.duration,
        "iso_class": args.iso_class.upper(),
        "metrics": metrics,
    }


def render(payload: dict) -> str:
    m = payload["metrics"]
    outs = [k[:-4] for k in m if k.endswith("_std") and not k.endswith("_std_stationary")]
    lines = [f"{payload['setup']} ({payload['model']}{', linear' if payload['linear'] else ''})"
             f" at {payload['speed_mps']:g} m/s for {payload['duration_s']:g} s on ISO class "
             f"{payload['iso_class']}: expected from the frequency response",
             f"{'output':<24}{'std':>13}{'rms':>13}{'std, stationary':>18}"]
    for o in outs:
        lines.append(f"{o:<24}{m[o + '_std']:>13.5g}{m[o + '_rms']:>13.5g}"
                     f"{m[o + '_std_stationary']:>18.5g}")
    return "\n".join(lines)
