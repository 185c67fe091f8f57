"""How many ride Monte Carlos the lap time's fixed point needs at 1e-6 s, and whether the
lap time is smooth in the setup and its gradient points the right way.

    python benchmarks/laptime_fixed_point.py fixed-point [--setup bs19-his] [--seeds 4]
    python benchmarks/laptime_fixed_point.py scan [--setup bs19-his] [--param k_b]
        [--model point-mass|axle] [--points 11]
    python benchmarks/laptime_fixed_point.py gradient [--setup bs19-passive] [--param k_f]
        [--track T]

``fixed-point``: the point-mass coupling (``hics_jax.lap_time``, damped iteration, 0.6) and
the axle-limited coupling (``hics_jax.laptime.axle_lap_time``, Anderson acceleration) at a
tolerance of 1e-6 s: iterations, lap times, converged or not. ``scan``: the point-mass (or
``--model axle``) coupling's converged lap at 11 points over ±5% of ``--param``, converged
and with the trace held, against a cubic fit (the departures). ``gradient``: ``jax.grad`` of
the axle-limited coupled mean lap time (implicit function theorem) and with the trace held,
against central differences of the converged lap at steps of 1% and 0.25%. Each prints one
JSON object.
docs/laptime.md ("The axle-limited lap") has what they found.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

import hics_jax as h
from hics_jax.laptime import AxleLapConfig, LapTimeConfig, LapTimeNotConverged, axle_lap_time
from hics_jax.laptime._axle import BS19_MU


def _calibrated(setup):
    lap = dataclasses.replace(setup.vehicle.lapsim, mu=np.asarray(BS19_MU))
    return dataclasses.replace(setup, vehicle=dataclasses.replace(setup.vehicle, lapsim=lap))


def _with(setup, name, value):
    return dataclasses.replace(setup, suspension=dataclasses.replace(
        setup.suspension, **{name: value}))


def fixed_point(args) -> dict:
    setup = h.load_setup(args.setup)
    out = {}
    t0 = time.perf_counter()
    cfg = LapTimeConfig(tol=1e-6, max_iterations=60)
    try:
        r = h.lap_time(setup, args.track, args.seeds, config=cfg)
        out["point_mass"] = {"converged": True, "iterations": r.iterations,
                             "history_s": r.history_s}
    except LapTimeNotConverged as err:
        out["point_mass"] = {"converged": False, "message": str(err)}
    out["point_mass"]["wall_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    acfg = AxleLapConfig(tol=1e-6, max_iterations=args.max_iterations)
    try:
        r = axle_lap_time(_calibrated(setup), args.track, args.seeds, config=acfg)
        out["axle"] = {"converged": True, "iterations": r.iterations, "history_s": r.history_s,
                       "base_lap_time_s": r.base_lap_time_s,
                       "lap_time_s": float(np.mean(np.asarray(r.lap_time_s)))}
    except LapTimeNotConverged as err:
        out["axle"] = {"converged": False, "message": str(err)}
    out["axle"]["wall_s"] = time.perf_counter() - t0
    return out


def scan(args) -> dict:
    setup = h.load_setup(args.setup)
    if args.model == "axle":
        setup = _calibrated(setup)
        cfg = AxleLapConfig(tol=1e-6, max_iterations=args.max_iterations).with_fixed_step(setup)
        run = axle_lap_time
    else:
        cfg = LapTimeConfig(tol=1e-6, max_iterations=80).with_fixed_step(setup)
        run = h.lap_time
    v0 = float(getattr(setup.suspension, args.param))
    e = np.linspace(-0.05, 0.05, args.points)
    base = run(setup, args.track, args.seeds, config=cfg)
    conv, held, its = [], [], []
    for ei in e:
        s = _with(setup, args.param, np.asarray(v0 * (1 + ei)))
        try:
            r = run(s, args.track, args.seeds, config=cfg)
            conv.append(float(np.mean(np.asarray(r.lap_time_s))))
            its.append(r.iterations)
        except LapTimeNotConverged:
            conv.append(float("nan"))
            its.append(None)
        rh = run(s, args.track, args.seeds, config=cfg, hold=base)
        held.append(float(np.mean(np.asarray(rh.lap_time_s))))

    def departures(y):
        y = np.asarray(y)
        ok = np.isfinite(y)
        fit = np.polyval(np.polyfit(e[ok], y[ok], 3), e)
        return (y - fit).tolist()

    return {"param": args.param, "e": e.tolist(), "converged_s": conv, "iterations": its,
            "held_s": held, "converged_departure_s": departures(conv),
            "held_departure_s": departures(held), "solver_dt": cfg.solver.dt}


def gradient(args) -> dict:
    setup = _calibrated(h.load_setup(args.setup))
    cfg = AxleLapConfig(tol=args.tol, max_iterations=args.max_iterations)
    if args.hold_grids:
        cfg = cfg.with_held_grids(setup, args.track)
    v0 = float(getattr(setup.suspension, args.param))
    base = axle_lap_time(setup, args.track, args.seeds, config=cfg)

    def mean_lap(v, hold=None):
        s = _with(setup, args.param, v)
        return jnp.mean(axle_lap_time(s, args.track, args.seeds, config=cfg,
                                      hold=hold).lap_time_s)

    t0 = time.perf_counter()
    g = float(jax.grad(mean_lap)(jnp.asarray(v0)))
    t_grad = time.perf_counter() - t0
    g_held = float(jax.grad(lambda v: mean_lap(v, base))(jnp.asarray(v0)))
    fd = {}
    for step in (0.01, 0.0025):
        dv = step * v0
        fd[str(step)] = (float(mean_lap(v0 + dv)) - float(mean_lap(v0 - dv))) / (2 * dv)
    return {"param": args.param, "value": v0, "hold_grids": bool(args.hold_grids),
            "grad_implicit": g, "grad_held": g_held,
            "central_differences": fd, "grad_wall_s": t_grad,
            "iterations": base.iterations, "tol": args.tol}


def main() -> None:
    h.enable_x64()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("fixed-point", "scan", "gradient"))
    p.add_argument("--setup", default="bs19-his")
    p.add_argument("--param", default="k_b")
    p.add_argument("--track", default="fs-paper")
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--tol", type=float, default=1e-6)
    p.add_argument("--max-iterations", type=int, default=12)
    p.add_argument("--model", choices=("point-mass", "axle"), default="point-mass")
    p.add_argument("--points", type=int, default=11)
    p.add_argument("--hold-grids", action="store_true",
                   help="gradient: hold the lap's grids and the ride window from the baseline")
    args = p.parse_args()
    fn = {"fixed-point": fixed_point, "scan": scan, "gradient": gradient}[args.what]
    print(json.dumps(fn(args), indent=1))


if __name__ == "__main__":
    main()
