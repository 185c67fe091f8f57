"""How many ride Monte Carlos the lap time's fixed point needs at 1e-6 s, and whether the
lap time is smooth in the setup and its gradient points the right way.

    python benchmarks/laptime_fixed_point.py fixed-point [--setup bs19-his] [--seeds 4]
    python benchmarks/laptime_fixed_point.py scan [--setup bs19-his] [--param k_b]
        [--model point-mass|axle] [--points 11] [--warp-matched] [--held-only]
        [--save-dt S] [--step-divisor N] [--tyre-width W]
    python benchmarks/laptime_fixed_point.py gradient [--setup bs19-passive] [--param k_f]
        [--track T] [--steps 0.01,0.0025]
    python benchmarks/laptime_fixed_point.py jacobian [--setup bs19-his] [--track T]
        [--seeds 2] [--krylov 10]

``fixed-point``: the point-mass coupling (``hics_jax.lap_time``, damped iteration, 0.6) and
the axle-limited coupling (``hics_jax.laptime.axle_lap_time``, Anderson acceleration) at a
tolerance of 1e-6 s: iterations, lap times, converged or not. ``scan``: the point-mass (or
``--model axle``) coupling's converged lap at 11 points over ±5% of ``--param``, converged
and with the trace held, against a cubic fit (the departures); its options isolate where
held-trace bumps come from (the ride's step, its saved-output rate, the contact law's width,
the seed count, a HIS's warp damper). ``gradient``: ``jax.grad`` of the axle-limited coupled
mean lap time (implicit function theorem) and with the trace held, against central
differences of the converged lap at steps of 1% and 0.25% (``--steps``). Each prints one
JSON object. ``jacobian``: the axle coupling's map ``F`` after two plain iterations: its
Jacobian-vector product (forward mode) against central differences of ``F`` at three steps
(how far ``F`` is linear), and Ritz values of ``∂F/∂x`` from a Krylov sequence (a spectral
radius above 1 is why a damped iteration cannot converge).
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
from hics_jax.laptime import (
    BS19_MU,
    AxleLapConfig,
    LapTimeConfig,
    LapTimeNotConverged,
    axle_lap_time,
)


def _calibrated(setup):
    lap = dataclasses.replace(setup.vehicle.lapsim, mu=np.asarray(BS19_MU))
    return dataclasses.replace(setup, vehicle=dataclasses.replace(setup.vehicle, lapsim=lap))


def _load(args):
    """The setup named by ``--setup``; with ``--warp-matched``, its warp damper matched to
    bs19-passive's wheel modes (``hics_jax.study.warp_matched``), every other rate kept."""
    setup = h.load_setup(args.setup)
    if args.warp_matched:
        from hics_jax.study import warp_matched

        setup = warp_matched(h.load_setup("bs19-passive"), setup)
    return setup


# a HIS unit's damping, named as its damper's rate (the suspension has no such field)
_HIS_DAMPERS = {"c_b": "damper_b", "c_p": "damper_p", "c_r": "damper_r", "c_w": "damper_w"}


def _his_damper(setup, name):
    return _HIS_DAMPERS.get(name) if setup.model == "his" else None


def _value(setup, name):
    """The suspension parameter ``name`` (a HIS unit's ``c_*``: its damper's rate)."""
    damper = _his_damper(setup, name)
    if damper is not None:
        return float(getattr(setup.suspension, damper).rate)
    return float(getattr(setup.suspension, name))


def _with(setup, name, value):
    damper = _his_damper(setup, name)
    if damper is not None:
        d = dataclasses.replace(getattr(setup.suspension, damper), rate=value)
        return dataclasses.replace(setup, suspension=dataclasses.replace(
            setup.suspension, **{damper: d}))
    return dataclasses.replace(setup, suspension=dataclasses.replace(
        setup.suspension, **{name: value}))


def fixed_point(args) -> dict:
    setup = _load(args)
    out = {}
    t0 = time.perf_counter()
    cfg = LapTimeConfig(tol=1e-6, max_iterations=60)
    if not args.axle_only:
        try:
            r = h.lap_time(setup, args.track, args.seeds, config=cfg)
            out["point_mass"] = {"converged": True, "iterations": r.iterations,
                                 "history_s": r.history_s}
        except LapTimeNotConverged as err:
            out["point_mass"] = {"converged": False, "message": str(err)}
        out["point_mass"]["wall_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    acfg = AxleLapConfig(tol=1e-6, max_iterations=args.max_iterations, memory=args.memory,
                         relaxation=args.relaxation, segment_mean=args.segment_mean)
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
    setup = _load(args)
    if args.tyre_width is not None:
        setup = dataclasses.replace(setup, tyre=dataclasses.replace(
            setup.tyre, width=np.asarray(args.tyre_width)))
    if args.model == "axle":
        setup = _calibrated(setup)
        cfg = AxleLapConfig(tol=1e-6, max_iterations=args.max_iterations,
                            segment_mean=args.segment_mean,
                            save_dt=args.save_dt).with_fixed_step(setup)
        # a finer ride step than the setup's own, held as that one is
        cfg = dataclasses.replace(cfg, solver=dataclasses.replace(
            cfg.solver, dt=cfg.solver.dt / args.step_divisor))
        run = axle_lap_time
    else:
        cfg = LapTimeConfig(tol=1e-6, max_iterations=80).with_fixed_step(setup)
        run = h.lap_time
    v0 = _value(setup, args.param)
    e = np.linspace(-0.05, 0.05, args.points)
    base = run(setup, args.track, args.seeds, config=cfg)
    conv, held, its = [], [], []
    for ei in e:
        s = _with(setup, args.param, np.asarray(v0 * (1 + ei)))
        try:
            if args.held_only:
                raise LapTimeNotConverged("not sought (--held-only)")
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
        if not ok.any():
            return [float("nan")] * len(y)
        fit = np.polyval(np.polyfit(e[ok], y[ok], 3), e)
        return (y - fit).tolist()

    return {"param": args.param, "e": e.tolist(), "converged_s": conv, "iterations": its,
            "held_s": held, "converged_departure_s": departures(conv),
            "held_departure_s": departures(held), "solver_dt": cfg.solver.dt,
            "seeds": args.seeds, "warp_matched": bool(args.warp_matched),
            "save_dt": getattr(cfg, "save_dt", None), "tyre_width": float(setup.tyre.width),
            "segment_mean": bool(args.segment_mean)}


def gradient(args) -> dict:
    setup = _calibrated(_load(args))
    cfg = AxleLapConfig(tol=args.tol, max_iterations=args.max_iterations,
                        segment_mean=args.segment_mean)
    if args.hold_grids:
        cfg = cfg.with_held_grids(setup, args.track)
    v0 = _value(setup, args.param)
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
    for step in args.steps:
        dv = step * v0
        fd[str(step)] = (float(mean_lap(v0 + dv)) - float(mean_lap(v0 - dv))) / (2 * dv)
    return {"param": args.param, "value": v0, "hold_grids": bool(args.hold_grids),
            "grad_implicit": g, "grad_held": g_held,
            "central_differences": fd, "grad_wall_s": t_grad,
            "iterations": base.iterations, "tol": args.tol,
            "segment_mean": bool(args.segment_mean)}


def jacobian(args) -> dict:
    import diffrax
    import equinox as eqx

    from hics_jax.laptime import fixed_point_map

    setup = _calibrated(_load(args))
    cfg = AxleLapConfig(tol=args.tol, solver=h.SolverConfig(adjoint=diffrax.ForwardMode()))
    step, x0 = fixed_point_map(setup, args.track, args.seeds, config=cfg)

    def f(x):
        return step(x)[0]

    jvp = eqx.filter_jit(lambda x, v: jax.jvp(f, (x,), (v,))[1])
    x = jnp.asarray(x0)
    for _ in range(2):
        x = f(x)
    fx = np.asarray(f(x))
    d = fx - np.asarray(x)
    rng = np.random.default_rng(0)
    dirs = {"residual": d, "smooth_random": np.cumsum(rng.normal(size=d.shape), axis=1)}
    lin = {}
    for name, v in dirs.items():
        v = v / np.abs(v).max()
        jv = np.asarray(jvp(x, jnp.asarray(v)))
        rows = {"jv_max": float(np.abs(jv).max())}
        for eps in (1e-3, 1e-4, 1e-5):
            cd = (np.asarray(f(x + eps * v)) - np.asarray(f(x - eps * v))) / (2 * eps)
            rows[f"rel_err_{eps:g}"] = float(np.linalg.norm(cd - jv) / np.linalg.norm(jv))
        lin[name] = rows
    v = rng.normal(size=d.shape)
    v /= np.linalg.norm(v)
    basis, norms = [], []
    for _ in range(args.krylov):
        w = np.asarray(jvp(x, jnp.asarray(v)))
        basis.append(v.ravel())
        norms.append(float(np.linalg.norm(w)))
        v = w / norms[-1]
    basis.append(v.ravel())
    a = np.stack(basis[:-1], axis=1)
    b = np.stack(basis[1:], axis=1) * np.asarray(norms)
    q, r = np.linalg.qr(a)
    ritz = np.linalg.eigvals(q.T @ b @ np.linalg.inv(r))
    ritz = ritz[np.argsort(-np.abs(ritz))]
    return {"setup": args.setup, "track": args.track, "seeds": args.seeds,
            "linearity": lin, "krylov_norm_ratios": norms,
            "ritz_values": [[float(z.real), float(z.imag)] for z in ritz],
            "ritz_abs": [float(abs(z)) for z in ritz]}


def main() -> None:
    h.enable_x64()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("fixed-point", "scan", "gradient", "jacobian"))
    p.add_argument("--setup", default="bs19-his")
    p.add_argument("--param", default="k_b")
    p.add_argument("--track", default="fs-paper")
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--tol", type=float, default=1e-6)
    p.add_argument("--max-iterations", type=int, default=12)
    p.add_argument("--model", choices=("point-mass", "axle"), default="point-mass")
    p.add_argument("--points", type=int, default=11)
    p.add_argument("--axle-only", action="store_true", help="fixed-point: skip the point mass")
    p.add_argument("--memory", type=int, default=6, help="fixed-point: Anderson's memory")
    p.add_argument("--relaxation", type=float, default=1.0, help="fixed-point: its mixing")
    p.add_argument("--segment-mean", action="store_true",
                   help="the axle coupling's grip change per track segment (its mean)")
    p.add_argument("--warp-matched", action="store_true",
                   help="a HIS with its warp damper matched to bs19-passive's wheel modes")
    p.add_argument("--held-only", action="store_true",
                   help="scan: the trace held only (no fixed point at each point)")
    p.add_argument("--save-dt", type=float, default=0.005,
                   help="scan, axle: the ride's saved-output step, s")
    p.add_argument("--step-divisor", type=float, default=1.0,
                   help="scan, axle: the ride's held step divided by this")
    p.add_argument("--tyre-width", type=float, default=None,
                   help="scan: the smooth contact law's width w, N (default: the setup's)")
    p.add_argument("--krylov", type=int, default=10, help="jacobian: Krylov vectors")
    p.add_argument("--steps", type=lambda s: tuple(float(x) for x in s.split(",")),
                   default=(0.01, 0.0025),
                   help="gradient: the central differences' relative steps (0.01,0.0025)")
    p.add_argument("--hold-grids", action="store_true",
                   help="gradient: hold the lap's grids and the ride window from the baseline")
    args = p.parse_args()
    fn = {"fixed-point": fixed_point, "scan": scan, "gradient": gradient,
          "jacobian": jacobian}[args.what]
    print(json.dumps(fn(args), indent=1))


if __name__ == "__main__":
    main()
