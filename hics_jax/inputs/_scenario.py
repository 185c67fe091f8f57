"""Scenarios: what the car does while it drives over the road.

A scenario becomes a :class:`Manoeuvre`, a uniform time table of ``s, v, a_long, a_lat`` that
the vector field reads by direct indexing. ``v``, ``a_long`` and ``a_lat`` are linear between
nodes and ``s`` is their exact integral (piecewise quadratic), so the distance is always
consistent with the speed and the rear wheels see the front road ``wheelbase / v`` later.
"""

from __future__ import annotations

import math
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._errors import InputError
from .._setup import Vehicle


class Manoeuvre(eqx.Module):
    """Speed and accelerations on a uniform time grid (node ``k`` at ``t = k dt``).

    Attributes:
        s, v, a_long, a_lat: distance (m), speed (m/s), longitudinal acceleration (m/s²,
            positive accelerating) and lateral acceleration (m/s², positive to the left).
        dt: grid step, s (static).
    """

    s: Float[Array, " N"]
    v: Float[Array, " N"]
    a_long: Float[Array, " N"]
    a_lat: Float[Array, " N"]
    dt: float = eqx.field(static=True)

    @property
    def duration(self) -> float:
        return (self.v.shape[0] - 1) * self.dt

    @property
    def distance(self) -> float:
        return float(self.s[-1])

    def astype(self, dtype) -> Manoeuvre:
        c = lambda x: jnp.asarray(x, dtype)  # noqa: E731
        return Manoeuvre(c(self.s), c(self.v), c(self.a_long), c(self.a_lat), self.dt)


def manoeuvre_from_samples(t, v, a_long, a_lat, dt: float = 0.005) -> Manoeuvre:
    """Resample a trace (``t`` increasing, from 0) to a uniform grid; ``s`` integrates ``v``."""
    t = np.asarray(t, float)
    t = t - t[0]
    n = max(int(math.floor(t[-1] / dt + 1e-9)) + 1, 2)
    tg = dt * np.arange(n)
    vg = np.interp(tg, t, np.asarray(v, float))
    al = np.interp(tg, t, np.asarray(a_long, float))
    at = np.interp(tg, t, np.asarray(a_lat, float))
    s = np.concatenate([[0.0], np.cumsum(0.5 * (vg[1:] + vg[:-1]) * dt)])
    f = jnp.asarray
    return Manoeuvre(s=f(s), v=f(vg), a_long=f(al), a_lat=f(at), dt=float(dt))


def manoeuvre_eval(
    man: Manoeuvre, t: Float[ArrayLike, ""]
) -> tuple[Array, Array, Array, Array]:
    """``(s, v, a_long, a_lat)`` at time ``t``: linear in v and a, quadratic in s.

    Example:
        >>> m = ConstantSpeed(speed=20.0, duration=2.0).manoeuvre()
        >>> [round(float(x), 9) for x in manoeuvre_eval(m, 1.2345)]
        [24.69, 20.0, 0.0, 0.0]
    """
    n = man.v.shape[0]
    u = jnp.asarray(t, man.v.dtype) / man.dt
    k = jnp.clip(jnp.floor(u), 0, n - 2)
    tau = u - k
    i = k.astype(jnp.int32)
    v0, v1 = man.v[i], man.v[i + 1]
    lerp = lambda a: a[i] + tau * (a[i + 1] - a[i])  # noqa: E731
    s = man.s[i] + man.dt * (v0 * tau + 0.5 * (v1 - v0) * tau * tau)
    return s, v0 + tau * (v1 - v0), lerp(man.a_long), lerp(man.a_lat)


class ConstantSpeed(eqx.Module):
    """Straight-line running at constant speed; the road is the only excitation.

    The paper's case is the default: 25 m/s for 24 s.
    """

    speed: float = 25.0
    duration: float = 24.0

    def __check_init__(self):
        for key in ("speed", "duration"):
            val = getattr(self, key)
            if not (isinstance(val, int | float) and math.isfinite(val) and val > 0):
                raise InputError(f"{key}: must be a finite number > 0, got {val!r}")

    name = "constant"

    def manoeuvre(self, vehicle: Vehicle | None = None) -> Manoeuvre:
        n = 2
        t = jnp.asarray([0.0, self.duration])
        v = jnp.full(n, float(self.speed))
        z = jnp.zeros(n)
        return Manoeuvre(s=float(self.speed) * t, v=v, a_long=z, a_lat=z, dt=float(self.duration))

    def describe(self) -> dict:
        return {"type": "constant", "speed_mps": self.speed, "duration_s": self.duration}


class Lap(eqx.Module):
    """A lap: from the built-in quasi-steady lap simulator on a track, or from a CSV trace.

    Args:
        track: ``"fs-paper"``, a track TOML path, or a CSV trace path (``t, v, a_long,
            a_lat``).
        dt: time step of the manoeuvre table, s.
    """

    track: str = "fs-paper"
    dt: float = 0.005

    name = "lap"

    def trace(self, vehicle: Vehicle):
        """The lap trace (``t, s, v, a_long, a_lat``) for this vehicle."""
        from . import load_trace, simulate_lap

        if str(self.track).lower().endswith(".csv"):
            return load_trace(Path(self.track))
        return simulate_lap(vehicle, self.track)

    def manoeuvre(self, vehicle: Vehicle) -> Manoeuvre:
        tr = self.trace(vehicle)
        return manoeuvre_from_samples(tr.t, tr.v, tr.a_long, tr.a_lat, self.dt)

    def describe(self) -> dict:
        return {"type": "lap", "track": str(self.track)}
