"""``hics road``: write one seed of an ISO 8608 two-track road profile as CSV."""

from __future__ import annotations

import argparse
from pathlib import Path

from .._errors import InputError
from .._io import atomic_write
from ._common import as_flags

TRACK_WIDTH_MAX = 100.0  # m: the coherence model's physical range (docs/limits.md)
NAME = "road"
HELP = "generate an ISO 8608 road profile (left and right tracks) and write it as CSV"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--iso-class", default="A", help="ISO 8608 class A-H (default A)")
    p.add_argument("--length", required=True, help="road length, m (or with a unit: '1 km')")
    p.add_argument("--seed", type=int, default=0, help="seed index (default 0)")
    p.add_argument("--master-seed", type=int, default=0, help="master seed (default 0)")
    p.add_argument("--dx", default="0.05", help="grid step, m (default 0.05)")
    p.add_argument(
        "--band", nargs=2, type=float, default=None, metavar=("LO", "HI"),
        help="frequency band, cycles/m (default 0.011 2.83)",
    )
    p.add_argument(
        "--level", choices=("upper", "geometric_mean"), default="upper",
        help="Gd(n0): the class upper bound (Eq. 32, default) or its geometric mean",
    )
    p.add_argument(
        "--track-width", default=None,
        help="make left and right coherent (isotropic model) with this track width, m",
    )
    p.add_argument("--out", default=None, help="CSV file to write (columns s,left,right)")
    p.add_argument("--plot", default=None, help="PNG file: the profile and its PSD vs ISO")


def _length(value: str, opt: str) -> float:
    """A length option: a plain number (m) or a string with a unit ("1 km")."""
    from .._units import parse_quantity

    try:
        return parse_quantity(float(value), "length", opt)
    except ValueError:
        return parse_quantity(value, "length", opt)


def run(args: argparse.Namespace) -> dict:
    import numpy as np

    from ..inputs import ISO_BAND, iso8608_road, iso_class_k, plot_road

    iso_class = str(args.iso_class).strip().upper()
    try:
        iso_class_k(iso_class)
    except InputError:
        raise InputError(f"--iso-class: expected one of A-H, got {args.iso_class!r}") from None
    length = _length(args.length, "--length")
    dx = _length(args.dx, "--dx")
    width = None
    if args.track_width is not None:
        width = _length(args.track_width, "--track-width")
        if not 0 <= width <= TRACK_WIDTH_MAX:  # a car's track, not a motorway's width
            raise InputError(f"--track-width: must lie in [0, {TRACK_WIDTH_MAX:g}] m, "
                             f"got {width:g} m")
    for opt, val in (("--seed", args.seed), ("--master-seed", args.master_seed)):
        if not 0 <= val < 2**32:
            raise InputError(f"{opt}: must be an integer in [0, 2^32), got {val}")
    band = tuple(args.band) if args.band is not None else ISO_BAND
    try:
        road = iso8608_road(
            args.seed, length=length, iso_class=iso_class, dx=dx, master_seed=args.master_seed,
            band=band, level=args.level, track_width=width,
        )
    except InputError as err:  # name the option, not the keyword argument
        msg = str(err)
        for key in ("length", "dx", "band", "track_width"):
            if msg.startswith(f"{key}:"):
                msg = "--" + key.replace("_", "-") + msg[len(key) :]
        raise InputError(msg) from None
    h = np.asarray(road.heights)
    out = None
    if args.out is not None:
        out = Path(args.out)
        table = np.column_stack([road.s, h[0], h[1]])
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            with atomic_write(out) as fh:
                np.savetxt(fh, table, delimiter=",", header="s,left,right", comments="",
                           fmt="%.17g")
        except OSError as err:
            raise InputError(f"--out: cannot write {out} ({err})") from None
    plot = None
    if args.plot is not None:
        try:
            plot = str(plot_road(road, args.plot, iso_class, args.level, band))
        except InputError as err:
            raise as_flags(err, path="--plot") from None
    return {
        "iso_class": iso_class,
        "level": args.level,
        "length_m": road.length,
        "dx_m": road.dx,
        "band_cpm": list(band),
        "seed": args.seed,
        "master_seed": args.master_seed,
        "n_points": road.n_points,
        "rms_left_m": float(np.sqrt(np.mean(h[0] ** 2))),
        "rms_right_m": float(np.sqrt(np.mean(h[1] ** 2))),
        "track_width_m": width,
        "out": None if out is None else str(out),
        "plot": plot,
    }


def render(payload: dict) -> str:
    lines = [
        f"ISO 8608 class {payload['iso_class']} ({payload['level']}), seed {payload['seed']}: "
        f"{payload['length_m']:.2f} m, {payload['n_points']} points at {payload['dx_m']} m",
        f"RMS left {1e3 * payload['rms_left_m']:.3f} mm, "
        f"right {1e3 * payload['rms_right_m']:.3f} mm",
    ]
    if payload["out"]:
        lines.append(f"wrote {payload['out']}")
    if payload["plot"]:
        lines.append(f"wrote {payload['plot']}")
    return "\n".join(lines)
