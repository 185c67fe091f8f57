"""The benchmark problem exported to NumPy, and the two peers: scipy solve_ivp and Numba.

Everything the engine integrates per seed is exported once from hics_jax into plain arrays
(model matrices, damper-law parameters, constant loads, the ISO 8608 roads, the equilibrium
start and the metric reference ``o_ref``), then the peers re-implement the *same* vector
field by hand:

- the 7-DOF equations ``M q'' = -K q - Dᵀ Pᵀ f_D(P D q') + Eᵀ(k_t y + c_t (y' - x_w')) + Q``;
- the smooth damper law of ``hics_jax.models.damper_force_smooth`` (λ = 1 form:
  three square roots per element), or the linear law ``C_D v`` (``bs19-passive-linear``);
- the cubic-Hermite road interpolation of ``hics_jax.inputs.road_eval`` (front wheels at
  ``s + wheelbase``, rear at ``s``, ``s = v t``);
- the metrics accumulated online as 30 extra states, ``∫ (o - o_ref) dt`` and
  ``∫ (o - o_ref)² dt``, finished exactly as ``hics_jax.engine.finalize``.

The Numba peer is written the way a performance-minded engineer would: ``njit`` with
``prange`` over seeds, preallocated per-seed work arrays, the damper inlined, the products
``P D`` and ``1/M`` precomputed, fastmath off (IEEE, same accuracy as the engine), the same
fixed RK4 step as the engine's automatic step for each model.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import numpy as np

import hics_jax as h
from hics_jax.engine import OUTPUTS, BatchConfig, prepare, stable_step
from hics_jax.inputs import iso8608_road, stored_road
from hics_jax.models import build_model, generalized_loads

h.enable_x64()  # the engine's default precision

N_OUT = len(OUTPUTS)  # 15


# ----------------------------------------------------------------------------- export


def road_length(trace) -> float:
    """The engine's road length for a run of ``trace``: the distance driven plus the road
    spec's margin (:meth:`hics_jax.engine.BatchConfig.for_trace`)."""
    return BatchConfig.for_trace(trace).road_length


# The metrics every contender computes: the RMS and std integrals of the 15 outputs (the
# engine's contact and travel extrema come on top and are not raced).
METRICS = tuple(f"{o}_{k}" for o in OUTPUTS for k in ("rms", "std"))


def bench_setup(setup_name: str):
    """A built-in on the paper's bilateral linear tyres: the model every peer implements (the
    default unilateral tyre's C-infinity law is not in the NumPy/Numba/scipy peers)."""
    import dataclasses

    return dataclasses.replace(h.load_setup(setup_name), tyre=h.Tyre(contact="linear"))


def export_model(setup_name: str, speed: float = 25.0, duration: float = 24.0) -> dict:
    """Model matrices, damper parameters, loads, and the engine's automatic RK4 step."""
    setup = bench_setup(setup_name)
    setup_c, man = prepare(setup, h.ConstantSpeed(speed=speed, duration=duration))
    model = build_model(setup_c)
    veh = setup_c.vehicle
    damp = np.array(
        [
            [
                float(d.rate),
                float(d.asymmetry),
                float(d.knee),
                float(d.high_speed_ratio),
                float(d.smoothing),
                1.0 if d.law == "linear" else 0.0,
            ]
            for d in model.dampers
        ]
    )
    for d in model.dampers:
        if d.law not in ("smooth", "linear") or (
                d.law == "smooth" and float(d.progressivity) != 1.0):
            raise NotImplementedError("the peers implement the smooth λ = 1 damper law and "
                                      "the linear one only")
    loads = np.asarray(generalized_loads(veh, speed, 0.0, 0.0))
    wheelbase = float(veh.wheelbase)
    D, P = np.asarray(model.D), np.asarray(model.P)
    return {
        "name": setup_name,
        "D": D,
        "P": P,
        "PD": P @ D,
        "mass": np.asarray(model.mass),
        "K": np.asarray(model.K),
        "k_tyre": np.asarray(model.k_tyre),
        "c_tyre": np.asarray(model.c_tyre),
        # rows: rate C_D, asymmetry e, knee l, ratio r, smoothing eps, 1 for the linear law
        "damper": damp,
        "loads": loads,
        "wheelbase": wheelbase,
        "speed": float(speed),
        "duration": float(duration),
        "road_length": road_length(man),
        "dt_auto": float(stable_step(model, h.SolverConfig(method="rk4"))),
    }


def export_roads(prob: dict, seeds) -> dict:
    """Heights, slopes (S, 2, N), start states x0 (S, 14) and o_ref (S, 15) of the seeds.

    The equilibrium start is recomputed here in NumPy (``K q0 = Q + Eᵀ k_t y(0)``), not
    taken from the engine.
    """
    seeds = np.asarray(seeds, dtype=np.int64)
    # the road as the engine's fixed-step table holds it (float32 nodes), so that the peers
    # drive the engine's road to rounding
    mk = jax.jit(jax.vmap(
        lambda i: stored_road(iso8608_road(i, length=prob["road_length"], dx=0.05))))
    road = mk(jnp.asarray(seeds))
    heights = np.ascontiguousarray(np.asarray(road.heights))
    slopes = np.ascontiguousarray(np.asarray(road.slopes))
    x0 = np.zeros((len(seeds), 14))
    ref = np.zeros((len(seeds), N_OUT))
    for j in range(len(seeds)):
        y, yr = _excitation_np(prob, heights[j], slopes[j], 0.05, 0.0)
        rhs = prob["loads"].copy()
        rhs[3:] += prob["k_tyre"] * y
        q0 = np.linalg.solve(prob["K"], rhs)
        x0[j, :7] = q0
        ref[j] = _outputs_np(prob, q0, np.zeros(7), y, yr)
    return {"seeds": seeds, "heights": heights, "slopes": slopes, "dx": 0.05, "x0": x0,
            "ref": ref}


def finalize_np(acc: np.ndarray, ref: np.ndarray, duration: float) -> np.ndarray:
    """Same as hics_jax.engine.finalize; returns (..., 30) in METRICS order."""
    mean_dev = acc[..., 0, :] / duration
    msq_dev = acc[..., 1, :] / duration
    rms = np.sqrt(np.maximum(msq_dev + 2.0 * ref * mean_dev + ref * ref, 0.0))
    std = np.sqrt(np.maximum(msq_dev - mean_dev * mean_dev, 0.0))
    return np.stack([rms, std], axis=-1).reshape(*rms.shape[:-1], 2 * rms.shape[-1])


def engine_metrics(res) -> np.ndarray:
    """(S, 30) in METRICS order from an engine Results."""
    return np.stack([np.asarray(res.metrics[k]) for k in METRICS], axis=-1)


RMS_COLS = np.array([i for i, k in enumerate(METRICS) if k.endswith("_rms")])


# ----------------------------------------------------------------------------- NumPy field


def _road_np(hts, slp, dx, s):
    u = s / dx
    cell = math.floor(u)
    tau = u - cell
    n = hts.shape[-1]
    i0 = int(cell) % n
    i1 = (i0 + 1) % n
    h0, h1 = hts[:, i0], hts[:, i1]
    m0, m1 = slp[:, i0] * dx, slp[:, i1] * dx
    t2 = tau * tau
    t3 = t2 * tau
    height = ((2 * t3 - 3 * t2 + 1) * h0 + (t3 - 2 * t2 + tau) * m0 + (3 * t2 - 2 * t3) * h1
              + (t3 - t2) * m1)
    dh = (6 * t2 - 6 * tau) * (h0 - h1) + (3 * t2 - 4 * tau + 1) * m0 + (3 * t2 - 2 * tau) * m1
    return height, dh / dx


def _excitation_np(prob, hts, slp, dx, t):
    s = prob["speed"] * t
    hf, sf = _road_np(hts, slp, dx, s + prob["wheelbase"])
    hr, sr = _road_np(hts, slp, dx, s)
    return np.concatenate([hf, hr]), prob["speed"] * np.concatenate([sf, sr])


def _damper_np(dp, v):
    rate, e, knee, r, eps = dp[:, 0], dp[:, 1], dp[:, 2], dp[:, 3], dp[:, 4]
    e2 = eps * eps
    clip = 0.5 * (np.sqrt((v + knee) ** 2 + e2) - np.sqrt((v - knee) ** 2 + e2))
    psi = v / r + (1.0 - 1.0 / r) * clip
    comp = 0.5 + 0.5 * v / np.sqrt(v * v + e2)
    g = 1.0 - e
    return np.where(dp[:, 5] > 0.5, rate * v, rate * (g * comp + (1.0 - comp) / g) * psi)


def _outputs_np(prob, q, qd, y, yr):
    tl = prob["k_tyre"] * (y - q[3:]) + prob["c_tyre"] * (yr - qd[3:])
    return np.concatenate([q[:3], q[3:] - y, q[3:], tl])


def make_numpy_field(prob: dict, road: dict, j: int):
    """f(t, z) of the 44-state system (14 physical + 30 metric integrals) for seed j."""
    hts, slp, dx = road["heights"][j], road["slopes"][j], road["dx"]
    ref = road["ref"][j]
    PD, K, minv = prob["PD"], prob["K"], 1.0 / prob["mass"]
    kt, ct, loads, dp = prob["k_tyre"], prob["c_tyre"], prob["loads"], prob["damper"]
    PDT = np.ascontiguousarray(PD.T)
    out = np.empty(44)

    def f(t, z):
        q, qd = z[:7], z[7:14]
        y, yr = _excitation_np(prob, hts, slp, dx, t)
        fd = PDT @ _damper_np(dp, PD @ qd)
        force = loads - K @ q - fd
        tl = kt * (y - q[3:]) + ct * (yr - qd[3:])
        force[3:] += kt * y + ct * (yr - qd[3:])
        out[:7] = qd
        out[7:14] = force * minv
        dev = np.concatenate([q[:3], q[3:] - y, q[3:], tl]) - ref
        out[14:29] = dev
        out[29:44] = dev * dev
        return out.copy()

    return f


def scipy_seed(prob, road, j, rtol, atol_scale=1e-3, duration=None, method="RK45"):
    """One seed with scipy solve_ivp; returns (metrics (30,), nfev).

    atol per state: ``rtol * atol_scale`` times a typical magnitude (1 m-ish states are mm,
    so the physical states get ``rtol * 1e-3``; the integrals get ``rtol * 1e-3`` as well,
    relative error dominates for them).
    """
    from scipy.integrate import solve_ivp

    T = prob["duration"] if duration is None else duration
    z0 = np.concatenate([road["x0"][j], np.zeros(30)])
    f = make_numpy_field(prob, road, j)
    sol = solve_ivp(f, (0.0, T), z0, method=method, rtol=rtol, atol=rtol * atol_scale)
    acc = sol.y[14:, -1].reshape(2, N_OUT)
    return finalize_np(acc, road["ref"][j], T), sol.nfev


# ----------------------------------------------------------------------------- Numba


_NUMBA = {}
# Off for the benchmarks, which time the peer's compile; the test suite switches it on
# (conftest.py), so that the test and the smoke run's subprocess compile the kernel once
# between them (30 s each on 2 cores, with parallel=True).
_NUMBA_CACHE = os.environ.get("HICS_NUMBA_CACHE", "0") == "1"
# How the vector field enters the RK4 loop. "always" (the benchmarks): inlined in Numba's IR,
# 1.6x faster than a call (0.119 against 0.190 s for 64 seeds of 24 s at 4 ms), but 27 s to
# compile on 2 cores against 5 s. The test suite asks for "never" (conftest.py): the same
# arithmetic, so its checks against the engine hold alike, for a fifth of the compile.
_NUMBA_INLINE = os.environ.get("HICS_NUMBA_INLINE", "always")


def _field(t, x, dx_out, dacc, hts, slp, dxr, n, ref, PD, K, minv, kt, ct, loads, dp,
           v, wb, ed, fe, full):
    # road: front wheels at s + wb, rear at s (cubic Hermite, both tracks)
    s = v * t
    y0 = y1 = y2 = y3 = 0.0
    r0 = r1 = r2 = r3 = 0.0
    for axle in range(2):
        u = (s + wb if axle == 0 else s) / dxr
        cell = math.floor(u)
        tau = u - cell
        i0 = int(cell) % n
        i1 = (i0 + 1) % n
        t2 = tau * tau
        t3 = t2 * tau
        a0 = 2.0 * t3 - 3.0 * t2 + 1.0
        a1 = t3 - 2.0 * t2 + tau
        a2 = 3.0 * t2 - 2.0 * t3
        a3 = t3 - t2
        b0 = 6.0 * t2 - 6.0 * tau
        b1 = 3.0 * t2 - 4.0 * tau + 1.0
        b2 = 3.0 * t2 - 2.0 * tau
        for tr in range(2):
            h0 = hts[tr, i0]
            h1 = hts[tr, i1]
            m0 = slp[tr, i0] * dxr
            m1 = slp[tr, i1] * dxr
            hh = a0 * h0 + a1 * m0 + a2 * h1 + a3 * m1
            dh = (b0 * (h0 - h1) + b1 * m0 + b2 * m1) / dxr * v
            w = 2 * axle + tr
            if w == 0:
                y0, r0 = hh, dh
            elif w == 1:
                y1, r1 = hh, dh
            elif w == 2:
                y2, r2 = hh, dh
            else:
                y3, r3 = hh, dh
    # dampers at the elements, e' = (P D) q'
    for i in range(4):
        ev = 0.0
        for k in range(7):
            ev += PD[i, k] * x[7 + k]
        rate = dp[i, 0]
        if dp[i, 5] > 0.5:  # the linear law: C_D v
            fe[i] = rate * ev
            continue
        g = 1.0 - dp[i, 1]
        knee = dp[i, 2]
        r = dp[i, 3]
        e2 = dp[i, 4] * dp[i, 4]
        clip = 0.5 * (math.sqrt((ev + knee) ** 2 + e2) - math.sqrt((ev - knee) ** 2 + e2))
        psi = ev / r + (1.0 - 1.0 / r) * clip
        comp = 0.5 + 0.5 * ev / math.sqrt(ev * ev + e2)
        fe[i] = rate * (g * comp + (1.0 - comp) / g) * psi
    for k in range(7):
        f = loads[k]
        for j in range(7):
            f -= K[k, j] * x[j]
        for i in range(4):
            f -= PD[i, k] * fe[i]
        ed[k] = f
    yy = (y0, y1, y2, y3)
    rr = (r0, r1, r2, r3)
    for w in range(4):
        ed[3 + w] += kt[w] * yy[w] + ct[w] * (rr[w] - x[10 + w])
    for k in range(7):
        dx_out[k] = x[7 + k]
        dx_out[7 + k] = ed[k] * minv[k]
    # outputs minus ref, and their squares (full = False: the bounce's alone, at 0 and 1)
    if not full:
        d = x[0] - ref[0]
        dacc[0] = d
        dacc[1] = d * d
        return
    for k in range(3):
        d = x[k] - ref[k]
        dacc[k] = d
        dacc[15 + k] = d * d
    for w in range(4):
        qw = x[3 + w]
        d1 = qw - yy[w] - ref[3 + w]
        d2 = qw - ref[7 + w]
        d3 = kt[w] * (yy[w] - qw) + ct[w] * (rr[w] - x[10 + w]) - ref[11 + w]
        dacc[3 + w] = d1
        dacc[18 + w] = d1 * d1
        dacc[7 + w] = d2
        dacc[22 + w] = d2 * d2
        dacc[11 + w] = d3
        dacc[26 + w] = d3 * d3

def _run(heights, slopes, dxr, x0, refs, PD, K, minv, kt, ct, loads, dp, v, wb, dt, T,
         full):
    ns = heights.shape[0]
    n_acc = 30 if full else 2
    n = heights.shape[2]
    acc_out = np.zeros((ns, 30))
    nsteps = math.ceil(T / dt - 1e-12)
    # diffrax's ConstantStepSize splits [0, T] into nsteps equal steps (T / nsteps <= dt)
    # rather than dt steps and a short last one; do the same, or the two differ by their
    # truncation errors (~1e-7 on the HIS at 24 s) instead of by rounding.
    hstep = T / nsteps
    for sidx in _prange(ns):
        hts = heights[sidx]
        slp = slopes[sidx]
        ref = refs[sidx]
        x = x0[sidx].copy()
        acc = np.zeros(30)
        xs = np.empty(14)
        k1 = np.empty(14)
        k2 = np.empty(14)
        k3 = np.empty(14)
        k4 = np.empty(14)
        a1 = np.empty(30)
        a2 = np.empty(30)
        a3 = np.empty(30)
        a4 = np.empty(30)
        ed = np.empty(7)
        fe = np.empty(4)
        t = 0.0
        for step in range(nsteps):
            half = 0.5 * hstep
            _field_nb(t, x, k1, a1, hts, slp, dxr, n, ref, PD, K, minv, kt, ct, loads, dp,
                      v, wb, ed, fe, full)
            for i in range(14):
                xs[i] = x[i] + half * k1[i]
            _field_nb(t + half, xs, k2, a2, hts, slp, dxr, n, ref, PD, K, minv, kt, ct,
                      loads, dp, v, wb, ed, fe, full)
            for i in range(14):
                xs[i] = x[i] + half * k2[i]
            _field_nb(t + half, xs, k3, a3, hts, slp, dxr, n, ref, PD, K, minv, kt, ct,
                      loads, dp, v, wb, ed, fe, full)
            for i in range(14):
                xs[i] = x[i] + hstep * k3[i]
            _field_nb(t + hstep, xs, k4, a4, hts, slp, dxr, n, ref, PD, K, minv, kt, ct,
                      loads, dp, v, wb, ed, fe, full)
            c = hstep / 6.0
            for i in range(14):
                x[i] += c * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
            for i in range(n_acc):
                acc[i] += c * (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i])
            t = (step + 1) * hstep
        for i in range(30):
            acc_out[sidx, i] = acc[i]
    return acc_out


def numba_kernel():
    """Compile (once) and return the Numba RK4 kernel (module-level functions, so that a
    cached compile is found again by another process)."""
    if "k" in _NUMBA:
        return _NUMBA["k"]
    import numba as nb

    global _field_nb, _prange
    _prange = nb.prange
    _field_nb = nb.njit(inline=_NUMBA_INLINE, fastmath=False, cache=_NUMBA_CACHE)(_field)
    _NUMBA["k"] = nb.njit(parallel=True, fastmath=False, cache=_NUMBA_CACHE)(_run)
    return _NUMBA["k"]


# Globals of _run that Numba resolves when it compiles it (set by numba_kernel, so that
# importing this module does not import numba): the jitted _field, and numba.prange.
_field_nb = None
_prange = range


def numba_run(prob: dict, road: dict, dt: float | None = None, duration: float | None = None,
              idx=None, metrics: str = "all") -> np.ndarray:
    """Metrics (S, 30) of the Numba peer on the exported roads (all, or rows ``idx``).

    ``metrics="bounce"`` integrates the bounce's two integrals alone (a peer that keeps one
    output metric, as the one that issue 14 quotes) and returns ``(S, 2)``: ``bounce_rms``,
    ``bounce_std``.
    """
    if metrics not in ("all", "bounce"):
        raise ValueError(f"metrics: expected 'all' or 'bounce', got {metrics!r}")
    run = numba_kernel()
    T = prob["duration"] if duration is None else duration
    dt = prob["dt_auto"] if dt is None else dt
    sl = slice(None) if idx is None else idx
    full = metrics == "all"
    acc = run(road["heights"][sl], road["slopes"][sl], road["dx"], road["x0"][sl],
              road["ref"][sl], prob["PD"], prob["K"], 1.0 / prob["mass"], prob["k_tyre"],
              prob["c_tyre"], prob["loads"], prob["damper"], prob["speed"],
              prob["wheelbase"], dt, T, full)
    if full:
        return finalize_np(acc.reshape(-1, 2, N_OUT), road["ref"][sl], T)
    ref = road["ref"][sl][:, :1]
    return finalize_np(acc[:, :2].reshape(-1, 2, 1), ref, T).reshape(-1, 2)
