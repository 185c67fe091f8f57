"""``hics event SETUP --event KIND``: the transient ride test over one discrete road event."""

from __future__ import annotations

import argparse

from ._common import DURATION_MAX, SPEED_MAX, float_in, positive_int

NAME = "event"
HELP = ("drive a setup over a bump, pothole, kerb or step (alone or on an ISO road) and report "
        "peak tyre load, peak travel and time to settle per wheel")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("setup", metavar="SETUP", help="built-in name or setup TOML path")
    p.add_argument("--event", required=True, choices=("bump", "pothole", "kerb", "step"),
                   help="the kind of road event")
    p.add_argument("--height", default="0.02",
                   help="bump/kerb height, pothole depth or step rise, m or with a unit "
                        "('25 mm'; default 0.02 m; a step may be negative)")
    p.add_argument("--length", default=None,
                   help="bump length, pothole/kerb plateau, step rise length, m "
                        "(default 0.5, 0.3, 0.3, 0.1)")
    p.add_argument("--ramp", default="0.1", help="pothole/kerb edge length, m (default 0.1)")
    p.add_argument("--at", default="10", help="distance of the event's start, m (default 10)")
    p.add_argument("--track", choices=("left", "right", "both"), default="both",
                   help="the wheel track(s) the event lies on")
    p.add_argument("--speed", type=float_in("--speed", 0, SPEED_MAX, "m/s"), default=10.0,
                   help="constant speed, m/s")
    p.add_argument("--duration", type=float_in("--duration", 0, DURATION_MAX, "s"), default=None,
                   help="s (default: until the rear wheels leave the event, plus 3 s)")
    p.add_argument("--iso-class", default=None,
                   help="add the event to a random ISO 8608 road of this class (default: flat)")
    p.add_argument("--seeds", type=positive_int("--seeds"), default=1,
                   help="random-road seeds (with --iso-class)")
    p.add_argument("--dx", default="0.01", help="road grid step, m (default 0.01)")
    p.add_argument("--threshold", type=float_in("--threshold", 0, 1), default=0.05,
                   help="settling band, fraction of the peak (default 0.05)")
    p.add_argument("--plot", default=None, help="PNG file: the response against time")


_DEFAULT_LENGTH = {"bump": 0.5, "pothole": 0.3, "kerb": 0.3, "step": 0.1}


def _metres(value, opt: str, allow_negative: bool = False) -> float:
    from .._errors import InputError
    from .._units import parse_quantity

    text = str(value).strip()
    neg = allow_negative and text.startswith("-")
    body = text[1:].strip() if neg else text
    try:
        x = parse_quantity(float(body), "length", opt)
    except ValueError:
        try:
            x = parse_quantity(body, "length", opt)
        except InputError:
            raise
        except Exception:
            raise InputError(f"{opt}: expected a length in m, got {value!r}") from None
    return -x if neg else x


def run(args: argparse.Namespace) -> dict:
    from .. import load_setup
    from .._errors import InputError
    from ..inputs import RoadEvent, iso_class_k
    from ..response import event_response, plot_event_response

    setup = load_setup(args.setup)
    iso = None
    if args.iso_class is not None:
        try:
            iso_class_k(args.iso_class)
        except InputError:
            raise InputError(f"--iso-class: expected one of A-H, got {args.iso_class!r}") from None
        iso = args.iso_class.strip().upper()
    elif args.seeds != 1:
        raise InputError("--seeds: a flat road has one seed; add --iso-class for random roads")
    length = _DEFAULT_LENGTH[args.event] if args.length is None else _metres(args.length,
                                                                              "--length")
    try:
        ev = RoadEvent(args.event, at=_metres(args.at, "--at"),
                       height=_metres(args.height, "--height", allow_negative=True),
                       length=length, ramp=_metres(args.ramp, "--ramp"), track=args.track)
        resp = event_response(setup, [ev], speed=args.speed, duration=args.duration,
                              iso_class=iso, seeds=args.seeds, dx=_metres(args.dx, "--dx"),
                              threshold=args.threshold)
    except InputError as err:  # name the option, not the keyword argument
        msg = str(err)
        for key in ("at", "height", "length", "ramp", "track", "threshold", "duration"):
            for prefix in (f"event {key}:", f"{key}:"):
                if msg.startswith(prefix):
                    msg = f"--{key}" + msg[len(prefix) - 1:]
        raise InputError(msg) from None
    payload = resp.as_json()
    payload["iso_class"] = iso
    payload["plot"] = str(plot_event_response(resp, args.plot)) if args.plot else None
    return payload


def render(payload: dict) -> str:
    ev = payload["events"][0]
    lines = [f"{payload['setup']} at {payload['speed_mps']:g} m/s over a {ev['kind']} of "
             f"{1e3 * ev['height']:g} mm at {ev['at']:g} m ({ev['track']})",
             f"{'wheel':<6}{'peak load [N]':>14}{'min load [N]':>14}{'travel [mm]':>13}"
             f"{'rebound [mm]':>14}{'settle [s]':>12}"]
    for w, r in payload["wheels"].items():
        st = r["settle_time_s"]
        lines.append(f"{w:<6}{r['peak_tyre_load_N']:>14.0f}{r['min_tyre_load_N']:>14.0f}"
                     f"{1e3 * r['peak_travel_m']:>13.2f}{1e3 * r['peak_rebound_m']:>14.2f}"
                     f"{'not settled' if st != st else f'{st:.3f}':>12}")
    if payload["plot"]:
        lines.append(f"wrote {payload['plot']}")
    return "\n".join(lines)
