"""``hics lap``: quasi-steady lap simulation of a vehicle on a track, or a CSV trace."""

from __future__ import annotations

import argparse
from pathlib import Path

from .._errors import InputError
from ._common import as_flags

NAME = "lap"
HELP = "quasi-steady point-mass lap simulation (the open equivalent of OptimumLap)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "vehicle", metavar="VEHICLE_OR_SETUP",
        help="vehicle (bs19 or a vehicle TOML) or setup (bs19-passive, ... or a setup TOML)",
    )
    p.add_argument(
        "--track", default="fs-paper",
        help="fs-paper (default), a track TOML, or a CSV trace (t,v,a_long,a_lat)",
    )
    p.add_argument("--out", default=None, help="CSV file: t,s,v,a_long,a_lat on the time grid")
    p.add_argument("--plot", default=None, help="a .png file, or a folder for separate PNGs")
    p.add_argument("--ds", type=float, default=0.25, help="distance mesh step, m (default 0.25)")
    p.add_argument("--dt", type=float, default=0.01, help="time grid step, s (default 0.01)")


def load_vehicle_or_setup(ref: str):
    """A vehicle from a vehicle name or file, or the vehicle of a setup name or file."""
    from .. import BUILTIN_SETUPS, load_setup, load_vehicle
    from .._config import BUILTIN_VEHICLES, read_toml

    if ref in BUILTIN_VEHICLES:
        return load_vehicle(ref)
    if ref in BUILTIN_SETUPS:
        return load_setup(ref).vehicle
    path = Path(ref)
    if path.suffix.lower() != ".toml" or not path.is_file():
        raise InputError(
            f"VEHICLE_OR_SETUP: {ref!r} is neither a built-in "
            f"({', '.join((*BUILTIN_VEHICLES, *BUILTIN_SETUPS))}) nor a .toml file"
        )
    raw = read_toml(path, "vehicle or setup")
    # A vehicle file has the [mass] table itself; a setup names a model or extends one.
    if "mass" in raw and "model" not in raw and "extends" not in raw:
        return load_vehicle(path)
    return load_setup(path).vehicle


def run(args: argparse.Namespace) -> dict:
    import numpy as np

    from ..inputs import PointMass, plot_lap, read_trace_csv, simulate_lap, write_trace_csv

    vehicle = load_vehicle_or_setup(args.vehicle)
    for opt, val in (("--ds", args.ds), ("--dt", args.dt)):
        if not (np.isfinite(val) and val > 0):
            raise InputError(f"{opt}: must be > 0, got {val}")
    car = PointMass.from_vehicle(vehicle)
    track = str(args.track)
    if track.lower().endswith(".csv"):
        lap = None
        trace = read_trace_csv(track)
        source, start = "trace", None
    else:
        lap = simulate_lap(car, track, ds=args.ds, dt=args.dt)
        trace = lap.trace
        source, start = "lapsim", lap.track.start
    try:
        out = None if args.out is None else str(write_trace_csv(trace, args.out))
    except InputError as err:
        raise as_flags(err, path="--out") from None
    plots = None
    if args.plot is not None:
        try:
            plots = [str(p) for p in plot_lap(lap if lap is not None else trace, args.plot, car)]
        except InputError as err:
            raise as_flags(err, out="--plot", path="--plot") from None
    v = np.asarray(trace.v)
    a_long, a_lat = np.asarray(trace.a_long), np.asarray(trace.a_lat)
    src = lap if lap is not None else trace  # the distance mesh, where there is one
    return {
        "vehicle": vehicle.name,
        "track": lap.track.name if lap is not None else Path(track).stem,
        "source": source,
        "start": start,
        "lap_time_s": trace.lap_time,
        "distance_m": float(src.distance),
        "v_max_mps": float(np.max(v)),
        "v_min_mps": float(np.min(v)),
        "v_mean_mps": float(src.distance) / trace.lap_time,
        "a_lat_max_mps2": float(np.max(np.abs(a_lat))),
        "a_long_max_mps2": float(np.max(a_long)),
        "a_long_min_mps2": float(np.min(a_long)),
        "n_points": trace.n_points,
        "dt_s": float(trace.dt),
        "out": out,
        "plots": plots,
    }


def render(payload: dict) -> str:
    lines = [
        f"{payload['vehicle']} on {payload['track']} ({payload['source']}"
        + (f", {payload['start']} start" if payload["start"] else "")
        + f"): lap {payload['lap_time_s']:.3f} s over {payload['distance_m']:.1f} m",
        f"v {payload['v_min_mps']:.2f} .. {payload['v_max_mps']:.2f} m/s, "
        f"|a_lat| <= {payload['a_lat_max_mps2']:.2f} m/s², "
        f"a_long {payload['a_long_min_mps2']:.2f} .. {payload['a_long_max_mps2']:.2f} m/s²",
    ]
    for p in [payload["out"], *(payload["plots"] or [])]:
        if p:
            lines.append(f"wrote {p}")
    return "\n".join(lines)
