"""The quasi-steady point-mass lap in JAX: differentiable in the grip and downforce it is fed.

The same car, envelope and passes as :func:`hics_jax.inputs.simulate_lap` (the numpy lap the
ride model is driven through), written so that ``jax.grad`` goes through it:

- the cornering limit ``v² |κ| m = G(v²)`` is solved in closed form (``G`` is quadratic in
  ``v²`` with a linear load sensitivity) instead of by bisection;
- the forward (traction) and backward (braking) Heun passes are ``lax.scan`` s;
- the speed is a *soft* minimum of the two passes, ``½(a + b) - ½ sqrt((a - b)² + w²)`` in
  ``v²`` with ``w`` = :data:`SOFTMIN_WIDTH`: at most ``w / 2`` below the hard minimum, where
  the two passes meet (a switch from full throttle to full braking), and C∞ there;
- the jerk-limited speed profile is the numpy one's, on a time grid whose size is fixed
  once from the base lap (so that shapes are static under ``jit``).

Two per-interval inputs carry the ride into the lap: ``grip_change`` (N, added to the car's
tyre force ``μ(N) N``) and ``aero_factor`` (multiplies ``C_L``). With zeros and ones the lap
is the *base lap*: the rigid car on a smooth road.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._concrete import concrete_float
from .._constants import GRAVITY
from .._errors import InputError
from .._setup import Scalar, Vehicle
from .._xla import filter_jit
from ..inputs import POWER_SPEED_FLOOR as _V_EPS
from ..inputs import SPEED_CAP as _V_CAP
from ..inputs import Track, clothoid_curvature, load_track

SOFTMIN_WIDTH = 0.05  # m²/s²: width of the soft minimum of the two passes, in v²
_SMALL = 1e-12


class LapCar(eqx.Module):
    """The point mass of the lap: floats held fixed under differentiation.

    Its values are array leaves (not static), so every car of a mesh shares one compiled
    lap: a sweep over ``pdy2`` compiles once.

    ``load_sensitivity`` is ``-pdy2``: with four equal tyres at ``N / 4`` and ``Fz0 = m g / 4``,
    Pacejka's ``μ0 (1 + pdy2 (Fz - Fz0) / Fz0)`` is the numpy lap's
    ``μ0 (1 - ls (N / (m g) - 1))``.

    Example:
        >>> import hics_jax
        >>> car = LapCar.from_vehicle(hics_jax.load_vehicle("bs19"), pdy2=0.0)
        >>> round(float(car.mass), 1), round(float(car.mu), 4)
        (270.0, 1.2087)
    """

    mass: Scalar
    mu: Scalar
    load_sensitivity: Scalar
    power: Scalar
    rho: Scalar
    area: Scalar
    lift_coefficient: Scalar
    drag_coefficient: Scalar
    rolling_resistance: Scalar
    driven_share: Scalar

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle, pdy2: float | None = None) -> LapCar:
        lap = vehicle.lapsim
        if pdy2 is None:
            pdy2 = 0.0 if vehicle.laptime is None else vehicle.laptime.pdy2

        def val(x, key):  # a 0-d array: a leaf that jit traces rather than keys on
            return np.asarray(concrete_float(x, f"lap-time {key}"))

        return cls(
            mass=val(vehicle.total_mass, "mass"),
            mu=val(lap.mu, "mu"),
            load_sensitivity=-val(pdy2, "pdy2") + 0.0,  # + 0.0: no negative zero
            power=val(lap.power, "power"),
            rho=val(vehicle.rho, "rho"),
            area=val(vehicle.A_f, "A_f"),
            lift_coefficient=val(vehicle.C_L, "C_L"),
            drag_coefficient=val(lap.drag_coefficient, "drag_coefficient"),
            rolling_resistance=val(lap.rolling_resistance, "rolling_resistance"),
            driven_share=val(lap.driven_share, "driven_share"),
        )

    @property
    def weight(self) -> Scalar:
        return self.mass * GRAVITY

    def lift_rate(self, aero):
        """Downforce per unit ``v²``, N s²/m², at aero factor ``aero``."""
        return 0.5 * self.rho * self.area * self.lift_coefficient * aero

    def grip(self, u, aero, dgrip):
        """Tyre force available, ``μ(N) N + dgrip``, N, at ``u = v²``.

        As in the numpy lap, with ``ls > 0`` the load is held at the peak of ``μ(N) N``,
        ``N* = N0 (1 + ls) / (2 ls)``, so that more downforce never costs grip.
        """
        n0, ls = self.weight, self.load_sensitivity
        n = n0 + self.lift_rate(aero) * u
        n = jnp.where(ls > 0, jnp.minimum(n, self._n_star()), n)
        return self.mu * (1.0 - ls * (n / n0 - 1.0)) * n + dgrip

    def _n_star(self):
        """The load at the peak of ``μ(N) N`` (``inf`` without a positive sensitivity)."""
        ls = self.load_sensitivity
        pos = ls > 0
        return jnp.where(pos, self.weight * (1.0 + ls) / (2.0 * jnp.where(pos, ls, 1.0)),
                         jnp.inf)

    def _ellipse(self, g, a_lat):
        r = jnp.abs(a_lat) * self.mass / g
        x = 1.0 - r * r
        pos = x > _SMALL
        # a safe sqrt: its derivative at the cornering limit (x = 0) would be infinite
        return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)

    def resistance(self, u, aero):
        drag = 0.5 * self.rho * self.area * self.drag_coefficient * u
        return drag + self.rolling_resistance * (self.weight + self.lift_rate(aero) * u)

    def accel(self, u, kappa, aero, dgrip):
        """Largest net forward acceleration at ``u = v²`` on curvature ``kappa``, m/s²."""
        g = self.grip(u, aero, dgrip)
        v = jnp.sqrt(jnp.maximum(u, _V_EPS**2))
        drive = jnp.minimum(self.driven_share * g, self.power / v)
        return (drive - self.resistance(u, aero)) / self.mass * self._ellipse(g, u * kappa)

    def brake(self, u, kappa, aero, dgrip):
        """Largest net deceleration (positive) at ``u = v²`` on curvature ``kappa``, m/s²."""
        g = self.grip(u, aero, dgrip)
        return (g + self.resistance(u, aero)) / self.mass * self._ellipse(g, u * kappa)

    def corner_u(self, kappa, aero, dgrip):
        """``v²`` at the cornering limit ``m |κ| v² = G(v²)`` (closed form), m²/s².

        ``G = μ0 (N0 + (1 - ls) k u - ls k² u² / N0) + dgrip`` with ``k`` the lift rate, so
        the limit is the positive root of ``A u² + B u - C = 0``, ``A = μ0 ls k² / N0``,
        ``B = m |κ| - μ0 (1 - ls) k``, ``C = μ0 N0 + dgrip``; above the load cap ``N*``,
        ``G`` is constant and ``u = G* / (m |κ|)``. A corner that downforce alone can take
        gets ``_V_CAP²``, as in the numpy lap.
        """
        n0, ls, mu = self.weight, self.load_sensitivity, self.mu
        k = self.lift_rate(aero)
        kap = jnp.abs(kappa)
        a = mu * ls * k * k / n0
        b = self.mass * kap - mu * (1.0 - ls) * k
        c = mu * n0 + dgrip
        disc = jnp.sqrt(jnp.maximum(b * b + 4.0 * a * c, 0.0))
        # the stable root 2C / (B + sqrt(B² + 4AC)); with A = 0 and B <= 0, no limit
        den = b + disc
        ok = den > _SMALL
        u = jnp.where(ok, 2.0 * c / jnp.where(ok, den, 1.0), _V_CAP**2)
        pos = ls > 0
        n_star = jnp.where(pos, self._n_star(), n0)  # finite stand-in where unused
        g_star = mu * (1.0 - ls * (n_star / n0 - 1.0)) * n_star + dgrip
        over = pos & (n0 + k * u > n_star)
        safe = jnp.where(kap > 0, self.mass * kap, 1.0)
        u = jnp.where(over, jnp.where(kap > 0, g_star / safe, _V_CAP**2), u)
        return jnp.minimum(u, _V_CAP**2)


class LapMesh(eqx.Module):
    """The track's distance mesh and the static sizes of a lap (from the base lap).

    Attributes:
        s: node distances, m, shape ``(M,)``.
        kappa: clothoid curvature of each interval, 1/m, shape ``(M-1,)``.
        kappa_raw: the track's own (stepped) curvature per interval.
        segment_end: distance at the end of each track segment, m.
        segment_names: a label per segment (static).
        n_grid: intervals of the jerk-limiting time grid (0: no jerk limiting).
        n_window: samples of the jerk-limiting window.
        jerk_time: the driver's pedal time, s.
        transition_length: clothoid length, m.
        name: the track's name.
        softmin_width: width of the soft minimum of the two passes, m²/s² (0: hard).
    """

    s: Float[Array, " M"]
    kappa: Float[Array, " Mm1"]
    kappa_raw: Float[Array, " Mm1"]
    segment_end: Float[Array, " G"]
    segment_names: tuple[str, ...] = eqx.field(static=True)
    n_grid: int = eqx.field(static=True)
    n_window: int = eqx.field(static=True)
    jerk_time: float = eqx.field(static=True)
    transition_length: float = eqx.field(static=True)
    name: str = eqx.field(static=True)
    softmin_width: float = eqx.field(static=True, default=SOFTMIN_WIDTH)

    @property
    def n_intervals(self) -> int:
        return int(self.kappa.shape[0])

    @property
    def midpoints(self) -> Array:
        return 0.5 * (self.s[1:] + self.s[:-1])


def _heun_scan(u0, ulim, ds, kappa, aero, dgrip, rate):
    """March ``d(v²)/ds = 2 rate`` over the intervals, capping ``v²`` at ``ulim``."""

    def step(ui, xs):
        h, kap, lim, a, dg = xs
        k1 = 2.0 * rate(ui, kap, a, dg)
        up = jnp.minimum(jnp.maximum(ui + h * k1, 0.0), lim)
        k2 = 2.0 * rate(up, kap, a, dg)
        un = jnp.minimum(jnp.maximum(ui + 0.5 * h * (k1 + k2), 0.0), lim)
        return un, un

    u_first = jnp.minimum(u0, ulim[0])
    _, rest = jax.lax.scan(step, u_first, (ds, kappa, ulim[1:], aero, dgrip))
    return jnp.concatenate([u_first[None], rest])


def soft_min(a, b, width: float = SOFTMIN_WIDTH):
    """``½(a + b) - ½ sqrt((a - b)² + width²)``: C∞, below ``min(a, b)`` by at most ``width/2``.

    Example:
        >>> round(float(soft_min(1.0, 3.0, 0.0)), 6), round(float(soft_min(2.0, 2.0, 0.1)), 6)
        (1.0, 1.95)
    """
    return 0.5 * (a + b) - 0.5 * jnp.sqrt((a - b) ** 2 + width * width)


class RawLap(eqx.Module):
    """The quasi-steady lap on the mesh: ``u = v²`` at the nodes and the node times."""

    u: Array
    t: Array
    u_limit: Array


def raw_lap(car: LapCar, mesh: LapMesh, aero, dgrip) -> RawLap:
    """The quasi-steady lap (standing start, flying finish) for per-interval inputs."""
    s, kappa = mesh.s, mesh.kappa
    h = jnp.diff(s)
    u_int = car.corner_u(kappa, aero, dgrip)
    ulim = jnp.minimum(jnp.concatenate([u_int[:1], u_int]), jnp.concatenate([u_int, u_int[-1:]]))
    u_fwd = _heun_scan(jnp.zeros((), s.dtype), ulim, h, kappa, aero, dgrip, car.accel)
    u_bwd = _heun_scan(ulim[-1], ulim[::-1], h[::-1], kappa[::-1], aero[::-1], dgrip[::-1],
                       car.brake)[::-1]
    # The standing start is u = 0 exactly; elsewhere the soft minimum joins the two passes.
    u = jnp.maximum(soft_min(u_fwd, u_bwd, mesh.softmin_width), 0.0).at[0].set(u_fwd[0])
    v = jnp.sqrt(jnp.maximum(u, 0.0))
    dt_int = 2.0 * h / jnp.maximum(v[:-1] + v[1:], _SMALL)
    t = jnp.concatenate([jnp.zeros(1, s.dtype), jnp.cumsum(dt_int)])
    return RawLap(u=u, t=t, u_limit=ulim)


def _jerk_limited(v, n: int):
    """The numpy lap's jerk-limited speed (non-periodic): erosion, then two causal boxes."""
    half = n // 2
    m = v.shape[0]
    idx = jnp.minimum(jnp.arange(m)[:, None] + jnp.arange(n + 1)[None, :], m - 1)
    e = jnp.min(v[idx], axis=1)
    k = jnp.arange(m)
    lo = jnp.maximum(k - half + 1, 0)
    for _ in range(2):
        c = jnp.concatenate([jnp.zeros(1, v.dtype), jnp.cumsum(e)])
        e = (c[k + 1] - c[lo]) / (k + 1 - lo).astype(v.dtype)
    return jnp.minimum(e, v)


class Lap(eqx.Module):
    """A lap of the JAX simulator: the fine jerk-limited samples and the mesh speed.

    Attributes:
        lap_time: s (a scalar array, differentiable in the inputs).
        s_fine, t_fine, v_fine: the jerk-limited lap on its time grid (distance, own time,
            speed); without jerk limiting, the mesh nodes.
        t_mesh: the time at each mesh node, s.
        raw: the quasi-steady lap before jerk limiting.
    """

    lap_time: Array
    s_fine: Array
    t_fine: Array
    v_fine: Array
    t_mesh: Array
    raw: RawLap


def run_lap(car: LapCar, mesh: LapMesh, aero=None, dgrip=None) -> Lap:
    """The lap for per-interval ``aero`` factors and ``dgrip`` changes (default: base lap).

    Example:
        >>> import hics_jax
        >>> veh = hics_jax.load_vehicle("bs19")
        >>> car = LapCar.from_vehicle(veh, pdy2=0.0)
        >>> lap = run_lap(car, build_mesh(car, "fs-paper"))
        >>> round(float(lap.lap_time), 4)  # the numpy lap's 19.6160 s, plus the soft minimum's
        19.6168
    """
    n_int = mesh.n_intervals
    dtype = mesh.s.dtype
    aero = jnp.ones(n_int, dtype) if aero is None else jnp.asarray(aero, dtype)
    dgrip = jnp.zeros(n_int, dtype) if dgrip is None else jnp.asarray(dgrip, dtype)
    raw = raw_lap(car, mesh, aero, dgrip)
    s = mesh.s
    if mesh.n_grid == 0:
        return Lap(lap_time=raw.t[-1], s_fine=s, t_fine=raw.t, v_fine=jnp.sqrt(raw.u),
                   t_mesh=raw.t, raw=raw)
    # the numpy lap's _sample_lap and _smooth_lap, on a grid of fixed size
    v = jnp.sqrt(raw.u)
    a_int = jnp.diff(raw.u) / (2.0 * jnp.diff(s))
    t_raw = raw.t
    tg = jnp.linspace(0.0, 1.0, mesh.n_grid + 1, dtype=dtype) * t_raw[-1]
    i = jnp.clip(jnp.searchsorted(t_raw, tg, side="right") - 1, 0, a_int.shape[0] - 1)
    tau = tg - t_raw[i]
    vg = jnp.maximum(v[i] + a_int[i] * tau, 0.0)
    sg = jnp.minimum(s[i] + v[i] * tau + 0.5 * a_int[i] * tau * tau, s[-1])
    vf = _jerk_limited(vg, mesh.n_window)
    dt_new = 2.0 * jnp.diff(sg) / jnp.maximum(vf[:-1] + vf[1:], 1e-300)
    t_new = jnp.concatenate([jnp.zeros(1, dtype), jnp.cumsum(dt_new)])
    return Lap(lap_time=t_new[-1], s_fine=sg, t_fine=t_new, v_fine=vf,
               t_mesh=jnp.interp(s, sg, t_new), raw=raw)


@filter_jit
def _lap_time_jit(car: LapCar, mesh: LapMesh):
    return run_lap(car, mesh).lap_time


def build_mesh(
    car: LapCar,
    track: Track | str,
    *,
    ds: float = 0.25,
    transition_length: float = 4.0,
    jerk_time: float = 0.2,
    softmin_width: float = SOFTMIN_WIDTH,
) -> LapMesh:
    """The mesh of ``track`` and the static sizes of its laps, fixed from ``car``'s base lap.

    The jerk-limiting grid has the numpy lap's size for the base lap (``ceil(T / 5 ms)``
    intervals); every other lap of this mesh keeps that size, so its step is ``T / n``.
    With ``softmin_width = 0`` the base lap is the numpy lap's to rounding.

    Example:
        >>> import hics_jax
        >>> from hics_jax.inputs import simulate_lap
        >>> veh = hics_jax.load_vehicle("bs19")
        >>> car = LapCar.from_vehicle(veh, pdy2=0.0)
        >>> hard = run_lap(car, build_mesh(car, "fs-paper", softmin_width=0.0)).lap_time
        >>> # tests/test_laptime.py runs this (a second compile of the lap, 10 s)
        >>> abs(float(hard) - simulate_lap(veh, "fs-paper").lap_time) < 1e-9  # doctest: +SKIP
        True
    """
    if not isinstance(track, Track):
        track = load_track(track)
    if track.start != "standing":
        raise InputError(f"track start: the lap-time tool runs standing-start laps, got "
                         f"{track.start!r}")
    for key, val in (("transition_length", transition_length), ("jerk_time", jerk_time)):
        if not (math.isfinite(val) and val >= 0):
            raise InputError(f"{key}: must be >= 0, got {val!r}")
    s, k_raw = track.mesh(ds)
    kappa = clothoid_curvature(s, k_raw, transition_length, periodic=False)
    ends = np.cumsum([seg.length for seg in track.segments])
    names = tuple(seg.name or f"{i + 1}: {seg.kind}"
                  + ("" if seg.kind == "straight" else f" R{seg.radius:g} {seg.direction}")
                  for i, seg in enumerate(track.segments))
    mesh = LapMesh(s=jnp.asarray(s), kappa=jnp.asarray(kappa), kappa_raw=jnp.asarray(k_raw),
                   segment_end=jnp.asarray(ends), segment_names=names, n_grid=0, n_window=0,
                   jerk_time=float(jerk_time), transition_length=float(transition_length),
                   name=track.name, softmin_width=float(softmin_width))
    if jerk_time <= 0:
        return mesh
    t_raw = float(_lap_time_jit(car, mesh))
    step = min(0.005, jerk_time / 8)
    n = max(math.ceil(t_raw / step), 2)
    n_window = max(round(jerk_time / (t_raw / n)), 2)
    return dataclasses.replace(mesh, n_grid=n, n_window=n_window)
