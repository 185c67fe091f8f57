"""``hics modes SETUP``: natural frequencies, damped frequencies and damping ratios."""

from __future__ import annotations

import argparse

NAME = "modes"
HELP = "modal analysis of a setup's linearised model (dampers at their low-speed rates)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("setup", metavar="SETUP", help="built-in name (bs19-passive, ...) or TOML path")
    p.add_argument("--plot", default=None,
                   help="PNG file: each mode's shape on a side and a front view of the car")


def run(args: argparse.Namespace) -> dict:
    from .. import load_setup
    from ..models import modes

    setup = load_setup(args.setup)
    payload = {
        "setup": setup.name,
        "model": setup.model,
        "modes": [m.as_json() for m in modes(setup)],
    }
    if args.plot:
        from ..response import plot_modes

        payload["plot"] = str(plot_modes(setup, args.plot))
    return payload


def render(payload: dict) -> str:
    lines = [
        f"{payload['setup']} ({payload['model']}): 7 modes of the linearised model",
        f"{'mode':<20}{'f_n [Hz]':>10}{'f_d [Hz]':>10}{'zeta':>9}",
    ]
    for m in payload["modes"]:
        lines.append(
            f"{m['label']:<20}{m['frequency_hz']:>10.3f}{m['damped_frequency_hz']:>10.3f}"
            f"{m['damping_ratio']:>9.3f}"
        )
    if payload.get("plot"):
        lines.append(f"wrote {payload['plot']}")
    return "\n".join(lines)
