"""Quasi-steady-state point-mass lap simulation: the open equivalent of OptimumLap.

The car is a point of mass ``m`` (the whole car, sprung plus unsprung). Its g-g-v envelope
is built from the tyre friction, the aero loads, the power and the rolling resistance:

    N(v)      = m g + ½ ρ A C_L v²                    normal load (weight + downforce)
    μ(N)      = μ0 (1 - ls (N / (m g) - 1))             optional load sensitivity
    F_grip(v) = μ(N) N                                   total tyre force available
    D(v)      = ½ ρ A C_D v²,  R(v) = C_rr N(v)          drag, rolling resistance
    a_y,max(v)        = F_grip / m
    a_x,acc,max(v)    = (min(share · F_grip, P / v) - D - R) / m    traction or power limited
    a_x,brk,max(v)    = (F_grip + D + R) / m                          all four wheels brake

and the friction ellipse joins them: at lateral acceleration ``a_y`` the longitudinal limits
are scaled by ``sqrt(1 - (a_y / a_y,max)²)``. The limits are on the *net* accelerations, as in
OptimumLap's g-g-v diagram, so at the cornering limit the car holds its speed.

The lap is solved on a distance mesh: the cornering limit ``v² |κ| = a_y,max(v)`` caps the
speed at every node, a forward pass accelerates as hard as the envelope allows, a backward
pass brakes as late as it allows, and the speed is the smaller of the two. Both passes
integrate ``d(v²)/ds = 2 a_x`` with Heun's method; each interval then has a constant
acceleration ``(v²_{i+1} - v²_i) / (2 Δs)``, which gives its time ``2 Δs / (v_i + v_{i+1})``
exactly and lets the lap be resampled exactly on a uniform time grid.

Two smoothings keep the manoeuvre physical (docs/inputs.md, "Smooth manoeuvres"): a track of
straights and arcs has curvature steps, and the quasi-steady speed profile switches from full
throttle to full braking and from braking to cornering in no time, so the raw trace has
steps in ``a_lat`` and ``a_long`` (jerk in the thousands of m/s³) that ring the car's modes.

- **Clothoid transitions.** The curvature is averaged over ``transition_length`` centred on
  each junction, which turns every curvature step into a linear ramp in distance: a clothoid
  (Euler spiral), as road and track designers use. The cornering limit is taken on this
  curvature, so the car's speed follows the transition.
- **A jerk-limited speed profile.** The longitudinal acceleration on the time grid is
  averaged twice over ``jerk_time`` (a triangular kernel): a driver's finite pedal rate. A
  step ``Δa`` becomes an S-curve whose jerk is at most ``Δa / jerk_time``; the speed is its
  integral and the distance that of the speed, so ``v' = a_long`` and ``s' = v`` still hold.

``a_lat`` is then ``v² κ(s)`` of the smoothed speed on the clothoid curvature. With both
lengths 0 the raw quasi-steady lap is returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .._concrete import concrete_float
from .._constants import GRAVITY
from .._errors import InputError
from .._setup import Vehicle
from ._trace import LapTrace
from ._track import Track, load_track

_V_CAP = 150.0  # m/s: "no cornering limit" (a corner that downforce alone can take)
_V_EPS = 1e-3  # m/s: the power limit P/v is taken at v >= this
SPEED_CAP, POWER_SPEED_FLOOR = _V_CAP, _V_EPS  # the same, for the lap-time tool's lap


@dataclass(frozen=True)
class PointMass:
    """The lap simulator's car: a point mass with tyres, aero, power and rolling resistance.

    Build it with :meth:`from_vehicle`. All methods take speeds in m/s (scalars or numpy
    arrays) and return SI values.

    Example:
        >>> from hics_jax import load_vehicle
        >>> car = PointMass.from_vehicle(load_vehicle("bs19"))
        >>> round(car.mass, 1), round(float(car.lateral_limit(0.0)) / GRAVITY, 3)
        (270.0, 1.209)
    """

    mass: float
    mu: float
    load_sensitivity: float
    power: float
    rho: float
    area: float
    lift_coefficient: float  # C_L, downforce positive
    drag_coefficient: float
    rolling_resistance: float
    driven_share: float

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle) -> PointMass:
        """The point mass of a vehicle. Its values are held fixed under ``jax.grad``: the lap
        is the manoeuvre the ride model is driven through, not a function being differentiated.
        """
        lap = vehicle.lapsim

        def val(x, key):
            return concrete_float(x, f"lap simulator {key}")

        return cls(
            mass=val(vehicle.total_mass, "mass"),
            mu=val(lap.mu, "mu"),
            load_sensitivity=val(lap.load_sensitivity, "load_sensitivity"),
            power=val(lap.power, "power"),
            rho=val(vehicle.rho, "rho"),
            area=val(vehicle.A_f, "A_f"),
            lift_coefficient=val(vehicle.C_L, "C_L"),
            drag_coefficient=val(lap.drag_coefficient, "drag_coefficient"),
            rolling_resistance=val(lap.rolling_resistance, "rolling_resistance"),
            driven_share=val(lap.driven_share, "driven_share"),
        )

    def downforce(self, v):
        return 0.5 * self.rho * self.area * self.lift_coefficient * np.square(v)

    def drag(self, v):
        return 0.5 * self.rho * self.area * self.drag_coefficient * np.square(v)

    def normal_load(self, v):
        return self.mass * GRAVITY + self.downforce(v)

    def rolling(self, v):
        return self.rolling_resistance * self.normal_load(v)

    def grip(self, v):
        """Total tyre force available, ``μ(N) N``, N.

        With load sensitivity, ``μ(N) N`` peaks at ``N* = N0 (1 + ls) / (2 ls)``; above it the
        load is held at ``N*`` so that more downforce never costs grip.
        """
        n = self.normal_load(v)
        n0 = self.mass * GRAVITY
        ls = self.load_sensitivity
        if ls > 0:
            n = np.minimum(n, n0 * (1.0 + ls) / (2.0 * ls))
        return self.mu * (1.0 - ls * (n / n0 - 1.0)) * n

    def lateral_limit(self, v):
        """``a_y,max(v)``, m/s²."""
        return self.grip(v) / self.mass

    def _ellipse(self, v, a_lat):
        r = np.abs(a_lat) / self.lateral_limit(v)
        return np.sqrt(np.clip(1.0 - r * r, 0.0, 1.0))

    def accel_limit(self, v, a_lat=0.0):
        """Largest net forward acceleration at speed ``v`` and lateral acceleration ``a_lat``."""
        v = np.asarray(v, dtype=float)
        drive = np.minimum(self.driven_share * self.grip(v), self.power / np.maximum(v, _V_EPS))
        a0 = (drive - self.drag(v) - self.rolling(v)) / self.mass
        return a0 * self._ellipse(v, a_lat)

    def brake_limit(self, v, a_lat=0.0):
        """Largest net deceleration (a positive number) at ``v`` and ``a_lat``."""
        v = np.asarray(v, dtype=float)
        a0 = (self.grip(v) + self.drag(v) + self.rolling(v)) / self.mass
        return a0 * self._ellipse(v, a_lat)

    def corner_speed(self, curvature) -> np.ndarray:
        """Cornering limit: the largest ``v`` with ``v² |κ| <= a_y,max(v)``, m/s.

        ``a_y,max - |κ| v²`` is concave in ``v²``, so its one positive root is found by
        bisection on ``v²``; a corner that downforce alone can take gets ``_V_CAP``.

        Example:
            >>> from hics_jax import load_vehicle
            >>> car = PointMass.from_vehicle(load_vehicle("bs19"))
            >>> round(float(car.corner_speed(1 / 20.0)), 3)  # m/s on a 20 m radius
            16.634
        """
        k = np.abs(np.asarray(curvature, dtype=float))
        lo = np.zeros_like(k)
        hi = np.full_like(k, _V_CAP**2)
        free = self.lateral_limit(_V_CAP) - k * _V_CAP**2 >= 0
        for _ in range(80):  # 2^-80 of 150² m²/s²: well below float64 resolution
            mid = 0.5 * (lo + hi)
            ok = self.lateral_limit(np.sqrt(mid)) - k * mid >= 0
            lo = np.where(ok, mid, lo)
            hi = np.where(ok, hi, mid)
        return np.where(free, _V_CAP, np.sqrt(lo))

    def top_speed(self) -> float:
        """Speed at which the drive force equals drag plus rolling resistance, m/s."""
        lo, hi = 0.0, _V_CAP
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if self.accel_limit(mid) > 0:
                lo = mid
            else:
                hi = mid
        return lo


@dataclass(frozen=True)
class LapSimResult:
    """A simulated lap on its distance mesh, plus the same lap on a uniform time grid.

    Attributes:
        s, t, v: node distance (m), time (s) and speed (m/s), shape ``(M,)``.
        a_long: net longitudinal acceleration at the nodes, m/s² (the constant acceleration
            of the interval that starts there; the last node repeats the last interval).
        a_lat: lateral acceleration ``v² κ`` at the nodes, m/s², positive to the left.
        curvature: signed curvature of each interval, 1/m, shape ``(M-1,)``.
        v_limit: the cornering speed limit at the nodes, m/s.
        trace: the lap resampled on a uniform time grid (what the engine consumes).
        track: the track, or None for a lap read from a CSV trace.
        vehicle: the vehicle's name.

    Example:
        >>> from hics_jax import load_vehicle
        >>> lap = simulate_lap(load_vehicle("bs19"), "fs-paper")
        >>> round(lap.lap_time, 3), lap.distance, lap.trace.name
        (19.616, 259.5, 'fs-paper (BS19)')
    """

    s: np.ndarray
    t: np.ndarray
    v: np.ndarray
    a_long: np.ndarray
    a_lat: np.ndarray
    curvature: np.ndarray
    v_limit: np.ndarray
    trace: LapTrace
    track: Track | None
    vehicle: str = "vehicle"

    @property
    def lap_time(self) -> float:
        return float(self.t[-1])

    @property
    def distance(self) -> float:
        return float(self.s[-1])


def _heun(u0, ulim, ds, kappa, rate):
    """March ``d(v²)/ds = 2 rate(v, a_lat)`` over the intervals, capping ``v²`` at ``ulim``."""
    u = np.empty(ulim.size)
    u[0] = min(u0, ulim[0])
    for i in range(ds.size):
        ui = u[i]
        k1 = 2.0 * rate(math.sqrt(ui), ui * kappa[i])
        up = min(max(ui + ds[i] * k1, 0.0), ulim[i + 1])
        k2 = 2.0 * rate(math.sqrt(up), up * kappa[i])
        u[i + 1] = min(max(ui + 0.5 * ds[i] * (k1 + k2), 0.0), ulim[i + 1])
    return u


def _scalar(f):
    """A scalar fast path: the envelope methods are numpy-vectorised but called per node."""
    return lambda v, a: float(f(v, a))


def simulate_lap(
    vehicle: Vehicle | PointMass,
    track: Track | str | Path = "fs-paper",
    *,
    ds: float = 0.25,
    dt: float = 0.01,
    transition_length: float = 4.0,
    jerk_time: float = 0.2,
) -> LapSimResult:
    """Run the quasi-steady-state lap simulation of ``vehicle`` on ``track``.

    Args:
        vehicle: a :class:`~hics_jax.Vehicle` (its ``lapsim`` parameters, aero and total
            mass) or a :class:`PointMass`.
        track: a :class:`Track`, a built-in name (``"fs-paper"``) or a track TOML path.
            ``start = "standing"`` starts from rest at ``s = 0``;
            ``"flying"`` treats the track as a closed circuit: the lap starts at the speed
            the car carries over the line from the previous lap and ends braking for the
            next one. A standing-start lap has a flying finish: no braking for the line.
        ds: mesh step, m (each segment is split into equal intervals no longer than this).
        dt: step of the uniform time grid, s; it is shrunk slightly so that the grid ends
            exactly at the lap time.
        transition_length: length of the clothoid between segments, m (0: curvature steps).
        jerk_time: the driver's pedal time, s: the time over which ``a_long`` may change by
            its full step (0: the raw quasi-steady profile).

    Returns:
        A :class:`LapSimResult`.

    Example:
        >>> from hics_jax import load_vehicle
        >>> lap = simulate_lap(load_vehicle("bs19"), "fs-paper", ds=1.0)
        >>> round(lap.lap_time, 1), lap.trace.v.shape == lap.trace.t.shape
        (19.6, True)
    """
    car = vehicle if isinstance(vehicle, PointMass) else PointMass.from_vehicle(vehicle)
    name = getattr(vehicle, "name", "vehicle")
    if not isinstance(track, Track):
        track = load_track(track)
    if not (math.isfinite(dt) and dt > 0):
        raise InputError(f"dt: time step must be > 0 s, got {dt!r}")
    for key, val in (("transition_length", transition_length), ("jerk_time", jerk_time)):
        if not (math.isfinite(val) and val >= 0):
            raise InputError(f"{key}: must be >= 0, got {val!r}")
    s, kappa = track.mesh(ds)
    kappa = clothoid_curvature(s, kappa, transition_length, periodic=track.start == "flying")
    n_laps = 3 if track.start == "flying" else 1
    # A flying lap is the middle one of three in a row: it starts at the speed the previous
    # lap ends with, and it ends braking for the next lap's first corner, so that the lap is
    # periodic (one lap is enough for the passes to forget where they started).
    s_run = np.concatenate([s[:-1] + j * s[-1] for j in range(n_laps)] + [[n_laps * s[-1]]])
    k_run = np.tile(kappa, n_laps)
    h = np.diff(s_run)
    v_int = car.corner_speed(k_run)  # per interval
    ulim = np.square(np.minimum(np.concatenate([v_int[:1], v_int]), np.append(v_int, v_int[-1])))
    u_fwd = _heun(0.0 if track.start == "standing" else ulim[0], ulim, h, k_run,
                  _scalar(car.accel_limit))
    u_bwd = _heun(ulim[-1], ulim[::-1], h[::-1], k_run[::-1], _scalar(car.brake_limit))[::-1]
    u = np.minimum(u_fwd, u_bwd)
    first = (n_laps // 2) * (s.size - 1)
    u = u[first : first + s.size]
    v = np.sqrt(u)
    a_int = np.diff(u) / (2.0 * np.diff(s))  # constant acceleration of each interval
    dt_int = 2.0 * np.diff(s) / (v[:-1] + v[1:])
    t = np.concatenate([[0.0], np.cumsum(dt_int)])
    k_node = np.append(kappa, kappa[-1])
    label = f"{track.name} ({name})"
    if jerk_time > 0:
        sg, tg, vg = _smooth_lap(s, t, v, a_int, jerk_time, periodic=track.start == "flying")
        t = np.interp(s, sg, tg)
        v = np.minimum(np.interp(s, sg, vg), v)  # the min only removes interpolation error
        u = v * v
        a_int = np.diff(u) / (2.0 * np.diff(s))
        trace = _resample_smooth(sg, tg, vg, s, kappa, dt, name=label)
    else:
        trace = _resample(s, t, v, a_int, kappa, dt, name=label)
    return LapSimResult(
        s=s,
        t=t,
        v=v,
        a_long=np.append(a_int, a_int[-1]),
        a_lat=u * k_node,
        curvature=kappa,
        v_limit=np.sqrt(ulim[first : first + s.size]),
        trace=trace,
        track=track,
        vehicle=name,
    )


def clothoid_curvature(
    s: np.ndarray, kappa: np.ndarray, length: float, periodic: bool = False
) -> np.ndarray:
    """Curvature per mesh interval with a clothoid of ``length`` m centred on each step.

    A moving average over ``length`` of a piecewise-constant curvature is piecewise linear
    in distance: each step becomes a ramp, i.e. an Euler spiral between the two arcs. The
    arcs keep their curvature where they are longer than ``length``, and the total turning
    angle ``∫ κ ds`` is unchanged. ``periodic`` wraps the average around a closed circuit;
    otherwise the ends hold their curvature.

    Example:
        >>> import numpy as np
        >>> s = np.arange(0.0, 10.5, 1.0)
        >>> k = np.where(s[:-1] < 5, 0.0, 0.1)  # straight, then a 10 m radius
        >>> [round(float(x), 3) for x in clothoid_curvature(s, k, 4.0)]
        [0.0, 0.0, 0.0, 0.013, 0.038, 0.062, 0.088, 0.1, 0.1, 0.1]
    """
    h = np.diff(s)
    n = round(length / float(np.median(h))) if length > 0 else 0
    if n < 2:
        return kappa
    # a box of n intervals, its two end intervals at half weight (trapezoid: exact ramps)
    w = np.ones(n + 1)
    w[0] = w[-1] = 0.5
    w /= w.sum()
    half = n // 2
    pad = np.concatenate([kappa[-half:], kappa, kappa[:half]]) if periodic else np.pad(
        kappa, half, mode="edge")
    return np.convolve(pad, w, mode="valid")[: kappa.size]


def jerk_limited_speed(
    v: np.ndarray, step: float, jerk_time: float, periodic: bool = False
) -> np.ndarray:
    """A speed sampled every ``step`` seconds, made jerk-limited without exceeding it.

    With ``n = jerk_time / step`` samples:

    1. ``e(t) = min v over [t, t + jerk_time]``: brake for what lies ahead, a little
       earlier;
    2. the result is ``e`` averaged twice over ``jerk_time / 2`` behind: a triangular
       weight on ``[t - jerk_time, t]``.

    Every ``e`` averaged into the result at ``t`` is a minimum over a window that holds
    ``t``, so the result never exceeds ``v``: the car stays inside its g-g-v envelope and
    gives up a little time instead of overshooting a corner. A raw step ``Δa`` (full
    throttle to full braking, braking to cornering) becomes an S-curve ``jerk_time`` long
    whose jerk is at most ``2 Δa / jerk_time``. Windows wrap when ``periodic`` (the first and
    last samples are the same instant) and are cut at the ends otherwise.

    Example:
        >>> import numpy as np
        >>> t = np.linspace(0.0, 2.0, 401)
        >>> v = np.where(t < 1.0, 20.0, 20.0 - 15.0 * (t - 1.0))  # a sudden 15 m/s² brake
        >>> vf = jerk_limited_speed(v, 0.005, 0.2)
        >>> a = np.gradient(vf, 0.005)
        >>> jerk = np.abs(np.diff(a)).max() / 0.005
        >>> bool(np.all(vf <= v)), round(float(a.min()), 3), bool(jerk <= 2 * 15 / 0.2 + 1e-6)
        (True, -15.0, True)
    """
    n = max(round(jerk_time / step), 2)
    if jerk_time <= 0:
        return v
    half = n // 2  # two boxes of half the window: a triangle as long as the erosion window
    window = np.lib.stride_tricks.sliding_window_view
    box = np.ones(half) / half
    if periodic:
        core = v[:-1]
        e = window(np.concatenate([core, np.resize(core, n)]), n + 1).min(axis=1)
        for _ in range(2):
            behind = np.concatenate([np.resize(e[::-1], half - 1)[::-1], e]) if half > 1 else e
            e = np.convolve(behind, box, mode="valid")[: core.size]
        return np.minimum(np.append(e, e[0]), v)
    e = window(np.pad(v, (0, n), mode="edge"), n + 1).min(axis=1)
    k = np.arange(e.size)
    lo = np.maximum(k - half + 1, 0)
    for _ in range(2):  # causal box means, renormalised where they meet the start
        c = np.concatenate([[0.0], np.cumsum(e)])
        e = (c[k + 1] - c[lo]) / (k + 1 - lo)
    return np.minimum(e, v)  # removes rounding only


def _sample_lap(s, t, v, a_int, tg):
    """The raw (piecewise-constant-acceleration) lap at times ``tg``: exact ``s`` and ``v``."""
    i = np.clip(np.searchsorted(t, tg, side="right") - 1, 0, a_int.size - 1)
    tau = tg - t[i]
    vg = np.maximum(v[i] + a_int[i] * tau, 0.0)
    sg = np.minimum(s[i] + v[i] * tau + 0.5 * a_int[i] * tau * tau, s[-1])
    return sg, vg


def _smooth_lap(s, t, v, a_int, jerk_time, periodic):
    """The jerk-limited lap on a fine grid of the raw lap's time: ``(s, t_new, v_new)``.

    The smoothed speed is a function of the distance (each fine sample keeps its raw
    position), so the car still drives the whole track; its own time follows from
    ``dt = ds / v``. At a standing start both speeds vanish together (the smoothed one as a
    quarter of the raw one), so that integral is finite and does not depend on the mesh.
    """
    step = min(0.005, jerk_time / 8)
    n = max(math.ceil(t[-1] / step), 2)
    tg = np.linspace(0.0, t[-1], n + 1)
    sg, vg = _sample_lap(s, t, v, a_int, tg)
    vf = jerk_limited_speed(vg, float(tg[1] - tg[0]), jerk_time, periodic)
    dt_new = 2.0 * np.diff(sg) / np.maximum(vf[:-1] + vf[1:], 1e-300)
    return sg, np.concatenate([[0.0], np.cumsum(dt_new)]), vf


def _resample_smooth(sg, tg, vg, s, kappa, dt, name) -> LapTrace:
    """The smoothed lap (fine samples ``sg, tg, vg``) on a uniform grid of its own time.

    ``v`` is interpolated, ``s`` is its trapezoid integral (as :func:`trace_eval` reads it),
    ``a_long = dv/dt`` (central differences) and ``a_lat = v² κ(s)``.
    """
    n_steps = max(math.ceil(tg[-1] / dt - 1e-9), 1)
    t_u = np.linspace(0.0, tg[-1], n_steps + 1)
    v_u = np.interp(t_u, tg, vg)
    s_u = np.concatenate([[0.0], np.cumsum(0.5 * (v_u[1:] + v_u[:-1]) * np.diff(t_u))])
    a_long = np.gradient(v_u, t_u)
    # κ linear between interval midpoints: the clothoid's ramps without per-interval steps
    mid = 0.5 * (s[1:] + s[:-1])
    k_u = np.interp(np.interp(t_u, tg, sg), mid, kappa)
    return LapTrace(
        t=jnp.asarray(t_u), s=jnp.asarray(s_u), v=jnp.asarray(v_u), a_long=jnp.asarray(a_long),
        a_lat=jnp.asarray(v_u * v_u * k_u), dt=float(t_u[1] - t_u[0]), name=name,
    )


def _resample(s, t, v, a_int, kappa, dt, name) -> LapTrace:
    """Sample the piecewise-constant-acceleration lap exactly on a uniform time grid."""
    n_steps = max(math.ceil(t[-1] / dt - 1e-9), 1)
    tg = np.linspace(0.0, t[-1], n_steps + 1)
    i = np.clip(np.searchsorted(t, tg, side="right") - 1, 0, a_int.size - 1)
    tau = tg - t[i]
    vg = np.maximum(v[i] + a_int[i] * tau, 0.0)
    ag = a_int[i]
    step = float(tg[1] - tg[0])
    # s on the time grid is the trapezoid integral of v there, so that trace_eval's s(t) is
    # exactly ∫ v dt of the interpolated speed; it differs from the exact s by < 1 mm a lap.
    sg = np.concatenate([[0.0], np.cumsum(0.5 * (vg[1:] + vg[:-1]) * np.diff(tg))])
    a_lat = vg * vg * kappa[i]
    return LapTrace(
        t=jnp.asarray(tg),
        s=jnp.asarray(sg),
        v=jnp.asarray(vg),
        a_long=jnp.asarray(ag),
        a_lat=jnp.asarray(a_lat),
        dt=step,
        name=name,
    )
