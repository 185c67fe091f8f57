"""The quasi-steady one-track lap in JAX: axle-limited, power-limited, differentiable
(the successor of :mod:`._lapsim`'s point mass; docs/laptime.md, "The axle-limited lap").

An open quasi-steady-state (QSS) lap simulator's scheme, as in OpenLAP (M. Halkiopoulos,
github.com/mc12027/OpenLAP-Lap-Time-Simulator) and TUM's laptime-simulation
(github.com/TUMFTM/laptime-simulation): the cornering limit at every mesh interval, then a
forward (traction) and a backward (braking) pass, the speed the lesser of the two. The car
(:class:`LapCar`) has two axles, each limited by its own load-sensitive tyres' grip; written
so that ``jax.grad`` goes through it:

- each axle's cornering limit is solved in closed form (its grip less its lateral force is
  a quadratic in ``v²``); the car's is a soft minimum of the two;
- the traction and braking limits carry the longitudinal load transfer implicitly, solved
  by a fixed number of substitutions (:data:`TRACTION_ITERATIONS`) of a contraction
  (:func:`_transferred`: the transferred grip added to the friction circle at zero
  longitudinal acceleration);
- the forward and backward Heun passes are ``lax.scan`` s;
- the speed is a *soft* minimum of the two passes, ``½(a + b) - ½ sqrt((a - b)² + w²)`` in
  ``v²`` with ``w`` = :data:`SOFTMIN_WIDTH`: at most ``w / 2`` below the hard minimum, where
  the two passes meet (a switch from full throttle to full braking), and C∞ there;
- the jerk-limited speed profile is the numpy lap's (:func:`hics_jax.inputs.simulate_lap`),
  on a time grid whose size is fixed once from the base lap (static shapes under ``jit``).

Two per-interval inputs carry the ride into the lap: ``dgrip`` (N, per axle, added to the
axle's grip) and ``aero`` (multiplies ``C_L``). With zeros and ones the lap is the *base
lap*: the rigid car, with its quasi-steady load transfer, on a smooth road.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._constants import GRAVITY
from .._errors import InputError
from .._setup import Scalar, Setup
from .._xla import filter_jit
from ..inputs import POWER_SPEED_FLOOR as _V_EPS
from ..inputs import SPEED_CAP as _V_CAP
from ..inputs import Track, clothoid_curvature, load_track

SOFTMIN_WIDTH = 0.05  # m²/s²: width of the soft minimum of the two passes, in v²
_SMALL = 1e-12


TRACTION_ITERATIONS = 12  # fixed count: the implicit longitudinal transfer (a contraction)
AXLE_SOFTMIN = 0.01  # relative width of the soft minimum of the two axles' cornering limits
LIFT_SOFTMIN = 20.0  # N: width of the soft clip of an axle's lateral transfer at half its load
POWER_MAX = 1.0e6  # W: the most power at the wheels a lap-time car is allowed
# μ0 at which bs19-passive's axle-limited base lap on fs-paper is the paper's 19.62 s
# (calibrate_mu, tol 1e-5; pdy2 = -0.2, 60 kW; docs/laptime.md, "The axle-limited lap")
BS19_MU = 1.2727


def steady_transfer(setup: Setup) -> tuple[Array, Array]:
    """Each tyre's steady load change per unit lateral and per unit longitudinal
    acceleration, N s²/m, FL FR RL RR: the ride model's own static response.

    ``K q = Q(a)``, with ``Q`` the model's generalised loads of weight transfer (the roll
    moment about the roll axis, the geometric transfer through the roll and pitch centres,
    the unsprung masses' transfer: the paper's Eqs. (2)–(9)) and ``K`` its stiffness
    (springs, ARBs or the HIS units, tyres in series); the tyre loads change by
    ``-k_t q_wheel``. So the lateral load transfer splits between the axles by the setup's
    roll-stiffness distribution, as the ride model's does at rest: the lateral load transfer
    distribution (LLTD) of Milliken and Milliken, *Race Car Vehicle Dynamics* (SAE, 1995),
    Ch. 18, for a passive car, and the roll unit's share for the HIS. Differentiable in the
    setup. A positive lateral acceleration turns left (the right tyres load up); a positive
    longitudinal one accelerates (the rear tyres load up).

    Example:
        >>> import hics_jax
        >>> lat, lon = steady_transfer(hics_jax.load_setup("bs19-passive"))
        >>> abs(float(lat.sum())) < 1e-9, abs(float(lon.sum())) < 1e-9  # it moves load only
        (True, True)
    """
    from ..models import build_model, generalized_loads

    model = build_model(setup)
    dtype = model.K.dtype
    zero, one = jnp.zeros((), dtype), jnp.ones((), dtype)

    def response(a_lat, a_long):
        q = jnp.linalg.solve(model.K, generalized_loads(setup.vehicle, zero, a_lat, a_long))
        return -model.k_tyre * q[3:]

    return response(one, zero), response(zero, one)


def check_static_stability(setup: Setup, name: str | None = None) -> None:
    """Refuse a setup with no static equilibrium: its stiffness matrix (springs, ARBs or HIS
    units, tyres, and the sprung weight's destabilising moment in roll and pitch) must be
    positive definite, or the steady transfer :func:`steady_transfer` solves for is a
    saddle's, with any sign (a HIS roll unit at 1% of bs19-his's ``k_r`` puts the lateral
    transfer on the inside tyres). Names the body mode that has lost its stiffness, and the
    setup (``name``, default its own).

    Example:
        >>> import dataclasses, numpy as np, hics_jax
        >>> s = hics_jax.load_setup("bs19-his")
        >>> check_static_stability(s)  # as built: stable
        >>> soft = dataclasses.replace(s, suspension=dataclasses.replace(
        ...     s.suspension, k_r=np.asarray(0.01 * float(s.suspension.k_r))))
        >>> check_static_stability(soft)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        hics_jax._errors.InputError: bs19-his: no static equilibrium in roll: ...
    """
    from ..models import COORDINATES, build_model

    k = np.asarray(build_model(setup).K, float)
    w, v = np.linalg.eigh(0.5 * (k + k.T))
    if w[0] > 0:
        return
    mode = COORDINATES[int(np.argmax(np.abs(v[:, 0])))]
    keys = {"roll": "the roll stiffness (ARBs, springs; a HIS's k_r)",
            "pitch": "the pitch stiffness (springs; a HIS's k_p)"}
    what = keys.get(mode, f"the {mode} stiffness")
    raise InputError(
        f"{name or setup.name}: no static equilibrium in {mode}: its stiffness is {w[0]:.3g} "
        f"(negative; the sprung weight's moment exceeds {what}); stiffen it or set "
        "body_gravity = false")


class LapCar(eqx.Module):
    """The one-track car of the lap: two axles, each with its own grip limit.

    Each axle's two tyre loads come from the static axle load, its share of the downforce,
    the longitudinal load transfer and its share of the lateral load transfer (the setup's
    LLTD, :func:`steady_transfer`). Each tyre's friction falls with its load, Pacejka's
    ``μ(F) = μ0 (1 + pdy2 (F - Fz0) / Fz0)`` with ``Fz0 = m g / 4``, so an axle's grip is
    ``Σ μ(F) F = μ0 (1 - pdy2) N + μ0 pdy2 / Fz0 (N² / 2 + 2 ΔF²)`` for axle load ``N`` and
    lateral transfer ``ΔF``. The lateral force each axle must carry is its static share of
    ``m a_y`` (steady yaw). The cornering speed is the first axle's to saturate; traction is
    the lesser of the power ``P / v`` and the rear (driven) axle's grip left by its lateral
    force (a friction ellipse per axle, here a circle), with the rear's load rising with
    the acceleration; braking uses both axles' grip (an ideal brake balance). Every value
    is an array leaf: the car is differentiable in the setup, and one compiled lap serves
    every car.

    Attributes:
        mass: total mass, kg.
        mu: ``μ0``, the friction coefficient at ``Fz0``.
        pdy2: the friction's load sensitivity (0: none).
        power: power at the wheels, W.
        rho, area, lift_coefficient, drag_coefficient, rolling_resistance: as named.
        axle_load: static axle loads ``(front, rear)``, N.
        aero_front_share: the downforce's front share.
        lateral_transfer: ``ΔF`` per axle per unit lateral force ``m a_y``, ``(front, rear)``
            (half the right-minus-left load change).
        longitudinal_transfer: the rear axle's load gain per unit ``m a_x`` (``h / L`` of a
            rigid car).
    """

    mass: Scalar
    mu: Scalar
    pdy2: Scalar
    power: Scalar
    rho: Scalar
    area: Scalar
    lift_coefficient: Scalar
    drag_coefficient: Scalar
    rolling_resistance: Scalar
    axle_load: Array
    aero_front_share: Scalar
    lateral_transfer: Array
    longitudinal_transfer: Scalar

    @classmethod
    def from_setup(cls, setup: Setup, params=None, *, transfer: bool = True) -> LapCar:
        """The car of ``setup``, with the lap-time sensitivities ``params`` (default the
        vehicle's ``[laptime]`` table; its ``axle_mu`` if set, else ``[lapsim] mu``).

        Traceable: built from a setup being differentiated, the car carries its tracers.
        ``transfer=False`` drops the load transfer (the breakdown's rigid reference).
        """
        from ..models import static_wheel_loads

        veh = setup.vehicle
        lap = veh.lapsim
        p = params if params is not None else veh.laptime
        pdy2 = 0.0 if p is None else p.pdy2
        mu = lap.mu if p is None or p.axle_mu is None else p.axle_mu
        f0 = static_wheel_loads(veh)
        lat, lon = steady_transfer(setup)
        m = veh.total_mass
        k = 1.0 if transfer else 0.0
        as_arr = jnp.asarray
        return cls(
            mass=as_arr(m), mu=as_arr(mu), pdy2=as_arr(pdy2) + 0.0, power=as_arr(lap.power),
            rho=as_arr(veh.rho), area=as_arr(veh.A_f), lift_coefficient=as_arr(veh.C_L),
            drag_coefficient=as_arr(lap.drag_coefficient),
            rolling_resistance=as_arr(lap.rolling_resistance),
            axle_load=jnp.stack([f0[0] + f0[1], f0[2] + f0[3]]),
            aero_front_share=as_arr(veh.aero_front_share),
            lateral_transfer=k * 0.5 * jnp.stack([lat[1] - lat[0], lat[3] - lat[2]]) / m,
            longitudinal_transfer=k * (lon[2] + lon[3]) / m,
        )

    @property
    def weight(self) -> Scalar:
        return self.mass * GRAVITY

    @property
    def fz0(self) -> Scalar:
        return self.weight / 4.0

    def lift_rate(self, aero):
        """Downforce per unit ``v²``, N s²/m², at aero factor ``aero``."""
        return 0.5 * self.rho * self.area * self.lift_coefficient * aero

    def wheel_grip(self, f):
        """``μ(F) F`` of one tyre at load ``f``, N."""
        return self.mu * (1.0 + self.pdy2 * (f / self.fz0 - 1.0)) * f

    def axle_grip(self, n, d):
        """``Σ μ(F) F`` of an axle of load ``n`` with lateral transfer ``d`` (the inner tyre
        at 0 at most: ``d`` is softly clipped at ``n / 2``), N."""
        d = soft_min(jnp.abs(d), 0.5 * n, LIFT_SOFTMIN)
        q = self.mu * self.pdy2 / self.fz0
        return self.mu * (1.0 - self.pdy2) * n + q * (0.5 * n * n + 2.0 * d * d)

    def axle_loads(self, u, aero, a_long):
        """``(N_front, N_rear)`` at ``u = v²`` and longitudinal acceleration ``a_long``."""
        down = self.lift_rate(aero) * u
        shift = self.longitudinal_transfer * self.mass * a_long
        return (self.axle_load[0] + self.aero_front_share * down - shift,
                self.axle_load[1] + (1.0 - self.aero_front_share) * down + shift)

    def _grips(self, u, kappa, aero, dgrip, a_long):
        """Each axle's grip and the lateral force it carries, N."""
        f_lat = self.mass * u * jnp.abs(kappa)
        n_f, n_r = self.axle_loads(u, aero, a_long)
        g_f = self.axle_grip(n_f, self.lateral_transfer[0] * f_lat) + dgrip[0]
        g_r = self.axle_grip(n_r, self.lateral_transfer[1] * f_lat) + dgrip[1]
        share_f = self.axle_load[0] / self.weight
        return g_f, g_r, share_f * f_lat, (1.0 - share_f) * f_lat

    def resistance(self, u, aero):
        drag = 0.5 * self.rho * self.area * self.drag_coefficient * u
        return drag + self.rolling_resistance * (self.weight + self.lift_rate(aero) * u)

    def accel(self, u, kappa, aero, dgrip):
        """Largest net forward acceleration at ``u = v²`` on curvature ``kappa``, m/s²:
        power or the rear axle's grip left by its lateral force, whichever is less.

        The rear's longitudinal force is its friction circle at the loads of zero
        longitudinal acceleration plus the grip the longitudinal transfer adds
        (:func:`_transferred`): a contraction, so the fixed substitutions converge."""
        v = jnp.sqrt(jnp.maximum(u, _V_EPS**2))
        drag = self.resistance(u, aero)
        _, g0, _, y_r = self._grips(u, kappa, aero, dgrip, 0.0)
        e0 = _ellipse(g0, y_r)

        def step(_, a):
            _, g_r, _, _ = self._grips(u, kappa, aero, dgrip, a)
            drive = jnp.minimum(self.power / v, _transferred(e0, g_r, g0))
            return (drive - drag) / self.mass

        return jax.lax.fori_loop(0, TRACTION_ITERATIONS, step, jnp.zeros_like(u))

    def brake(self, u, kappa, aero, dgrip):
        """Largest net deceleration (positive) at ``u = v²`` on curvature ``kappa``, m/s²:
        both axles' grip left by their lateral forces, with the load moving forward (each
        axle's friction circle at zero longitudinal acceleration plus the grip the transfer
        adds or takes, :func:`_transferred`)."""
        drag = self.resistance(u, aero)
        gf0, gr0, y_f, y_r = self._grips(u, kappa, aero, dgrip, 0.0)
        ef0, er0 = _ellipse(gf0, y_f), _ellipse(gr0, y_r)

        def step(_, b):
            g_f, g_r, _, _ = self._grips(u, kappa, aero, dgrip, -b)
            return (_transferred(ef0, g_f, gf0) + _transferred(er0, g_r, gr0) + drag) / self.mass

        return jax.lax.fori_loop(0, TRACTION_ITERATIONS, step, jnp.zeros_like(u))

    def _axle_corner_u(self, kappa, aero, dgrip, axle: int):
        """``v²`` at which axle ``axle`` saturates on curvature ``kappa`` (closed form).

        With ``a_x = 0`` and the transfer unclipped, grip minus demand is a quadratic in
        ``u``: ``A u² + B u + C`` with ``A = q (k²/2 + 2 χ² m² κ²)``,
        ``B = μ0 (1 - pdy2) k + q W k - s m |κ|``, ``C = μ0 (1 - pdy2) W + q W²/2 + dgrip``
        (``q = μ0 pdy2 / Fz0``, ``k`` the axle's lift rate, ``W`` its static load, ``χ`` its
        transfer, ``s`` its lateral share); the limit is its positive root. A corner that
        the downforce alone can take gets ``_V_CAP²``.
        """
        share = self.aero_front_share if axle == 0 else 1.0 - self.aero_front_share
        k = self.lift_rate(aero) * share
        w = self.axle_load[axle]
        chi = self.lateral_transfer[axle]
        s = (self.axle_load[0] if axle == 0 else self.axle_load[1]) / self.weight
        kap = jnp.abs(kappa)
        q = self.mu * self.pdy2 / self.fz0
        lin = self.mu * (1.0 - self.pdy2)
        a = q * (0.5 * k * k + 2.0 * (chi * self.mass * kap) ** 2)
        b = lin * k + q * w * k - s * self.mass * kap
        c = lin * w + 0.5 * q * w * w + dgrip
        disc = jnp.sqrt(jnp.maximum(b * b - 4.0 * a * c, 0.0))
        den = disc - b  # the stable root 2C / (-B + sqrt(B² - 4AC))
        ok = den > _SMALL
        u = jnp.where(ok, 2.0 * c / jnp.where(ok, den, 1.0), _V_CAP**2)
        return jnp.minimum(u, _V_CAP**2)

    def corner_u(self, kappa, aero, dgrip):
        """``v²`` at the cornering limit: the first axle to saturate (a soft minimum of
        relative width :data:`AXLE_SOFTMIN`), m²/s²."""
        u_f = self._axle_corner_u(kappa, aero, dgrip[0], 0)
        u_r = self._axle_corner_u(kappa, aero, dgrip[1], 1)
        return soft_min(u_f, u_r, AXLE_SOFTMIN * 0.5 * (u_f + u_r))

    def limiting_axle(self, kappa, aero=1.0, dgrip=(0.0, 0.0)):
        """``u_front / u_rear`` at the cornering limit: below 1 the front saturates first."""
        return (self._axle_corner_u(kappa, aero, dgrip[0], 0)
                / self._axle_corner_u(kappa, aero, dgrip[1], 1))


def safe_sqrt(u):
    """``sqrt(max(u, 0))`` with a zero (not an infinite) derivative at 0: the standing
    start's ``v = 0`` would otherwise send ``inf · 0 = nan`` into every gradient."""
    pos = u > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, u, 1.0)), 0.0)


def safe_interp(x, xp, fp):
    """``jnp.interp`` whose derivative in ``xp`` stays finite where ``xp`` repeats (the
    jerk-limited grid's last samples, clamped at the finish, have zero length)."""
    n = xp.shape[0]
    i = jnp.clip(jnp.searchsorted(xp, x, side="right"), 1, n - 1)
    x0, x1 = xp[i - 1], xp[i]
    dx = x1 - x0
    pos = dx > 0
    w = jnp.where(pos, (x - x0) / jnp.where(pos, dx, 1.0), 1.0)
    w = jnp.clip(w, 0.0, 1.0)
    return fp[i - 1] + w * (fp[i] - fp[i - 1])


def _ellipse(g, f_lat):
    """The longitudinal force left on an axle of grip ``g`` carrying ``f_lat`` (a friction
    circle: ``sqrt(g² - f_lat²)``, 0 beyond it), N."""
    x = g * g - f_lat * f_lat
    pos = x > _SMALL
    # a safe sqrt: its derivative at the cornering limit (x = 0) would be infinite
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def _transferred(e0, g, g0):
    """An axle's longitudinal force with the longitudinal load transfer: ``e0`` (its
    friction circle's longitudinal force at the loads of zero longitudinal acceleration,
    grip ``g0``) plus the grip ``g - g0`` the transfer adds (or takes), at least 0, N.

    Why not the friction circle at the transferred load, ``sqrt(g² - f_lat²)``: its slope
    in ``g``, ``g / sqrt(g² - f_lat²)``, is infinite at the cornering limit, so there the
    implicit transfer ``a = F(a)`` has a fold (two solutions, a slow car and one that
    accelerates because its own acceleration loads the rear), and fixed substitutions land
    on either: a lap that jumps by microseconds as the setup moves, with a ``jax.grad``
    that is 4× the central differences (bs19-passive, ``arb_f``). With this form
    ``dF/da = (dg/dN) (h/L)`` (about 0.3): one solution, reached by the substitutions, and
    smooth in the setup. On a straight (``f_lat = 0``) it is the circle exactly. In a
    corner it gives the transferred grip wholly to the longitudinal force: for an axle that
    gains load (the rear under power, the front under braking) that is the conservative
    side, ``sqrt(g² - f_lat²) ≥ e0 + (g - g0)`` for ``g ≥ g0 ≥ f_lat`` (the cornering cap
    keeps ``g0 ≥ f_lat``); for the axle that loses load under braking (the rear) it is the
    optimistic side, by the same inequality.
    """
    return jnp.maximum(e0 + g - g0, 0.0)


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
    _, rest = jax.lax.scan(step, u_first, (ds, kappa, ulim[1:], aero, dgrip.T))
    return jnp.concatenate([u_first[None], rest])


def soft_min(a, b, width=SOFTMIN_WIDTH):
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
    u_bwd = _heun_scan(ulim[-1], ulim[::-1], h[::-1], kappa[::-1], aero[::-1],
                       dgrip[:, ::-1], car.brake)[::-1]
    # The standing start is u = 0 exactly; elsewhere the soft minimum joins the two passes.
    u = jnp.maximum(soft_min(u_fwd, u_bwd, mesh.softmin_width), 0.0).at[0].set(u_fwd[0])
    v = safe_sqrt(u)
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
        >>> car = LapCar.from_setup(hics_jax.load_setup("bs19-passive"))
        >>> car = dataclasses.replace(car, mu=jnp.asarray(BS19_MU))
        >>> lap = run_lap(car, build_mesh(car, "fs-paper"))  # doctest: +SKIP
        >>> round(float(lap.lap_time), 2)  # doctest: +SKIP
        19.62
    """
    n_int = mesh.n_intervals
    dtype = mesh.s.dtype
    aero = jnp.ones(n_int, dtype) if aero is None else jnp.asarray(aero, dtype)
    dgrip = jnp.zeros((2, n_int), dtype) if dgrip is None else jnp.asarray(dgrip, dtype)
    raw = raw_lap(car, mesh, aero, dgrip)
    s = mesh.s
    if mesh.n_grid == 0:
        return Lap(lap_time=raw.t[-1], s_fine=s, t_fine=raw.t, v_fine=safe_sqrt(raw.u),
                   t_mesh=raw.t, raw=raw)
    # the numpy lap's _sample_lap and _smooth_lap, on a grid of fixed size
    v = safe_sqrt(raw.u)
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
               t_mesh=safe_interp(s, sg, t_new), raw=raw)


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
        >>> car = LapCar.from_setup(hics_jax.load_setup("bs19-passive"))
        >>> mesh = build_mesh(car, "fs-paper")  # doctest: +SKIP
        >>> mesh.n_intervals, mesh.n_grid > 0  # doctest: +SKIP
        (1038, True)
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


AxleCar = LapCar  # the public name: the axle-limited car (the point mass is _lapsim.LapCar)


def calibrate_mu(setup: Setup, track: Track | str = "fs-paper", target: float = 19.62, *,
                 tol: float = 1e-6, params=None) -> float:
    """The ``μ0`` at which the axle-limited base lap of ``setup`` (rigid car, smooth road,
    quasi-steady load transfer, the vehicle's ``pdy2``) takes ``target`` seconds.

    The base lap falls monotonically as ``μ0`` rises; bisection in ``[0.5, 3]``, each step
    a lap on its own mesh (the jerk grid is sized from the lap itself).

    Example:
        >>> import hics_jax
        >>> mu = calibrate_mu(hics_jax.load_setup("bs19-passive"))  # doctest: +SKIP
    """
    car0 = LapCar.from_setup(setup, params)

    def lap(mu):
        car = dataclasses.replace(car0, mu=jnp.asarray(mu, car0.mass.dtype))
        return float(run_lap(car, build_mesh(car, track)).lap_time)

    lo, hi = 0.5, 3.0
    if not lap(hi) < target < lap(lo):
        raise InputError(f"calibrate_mu target: {target:g} s is outside the laps of "
                         f"mu in [{lo:g}, {hi:g}]")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if lap(mid) > target else (lo, mid)
    return 0.5 * (lo + hi)


def lltd_curve(setup: Setup, param: str | Callable[[Setup, float], Setup], scales,
               track: Track | str = "fs-paper", *, mu: float | None = None,
               keep_total: str | None = None) -> list[dict]:
    """The axle-limited base lap of ``setup`` as one roll-stiffness parameter is scaled:
    the lateral load transfer distribution (LLTD) curve.

    Args:
        setup: any setup (passive or HIS; e.g. ``fs-realistic-passive``).
        param: a suspension field, e.g. ``"arb_f"`` (passive) or ``"k_r"`` (the HIS roll
            unit); or ``vary(setup, scale) -> setup`` for a change that is not one field's
            scale (the HIS roll unit's front/rear area split).
        scales: factors applied to ``param`` (passed to ``vary``).
        track: the track.
        mu: ``μ0`` to use (default the vehicle's ``[laptime] axle_mu``, else
            ``[lapsim] mu``).
        keep_total: another field (e.g. ``"arb_r"``) moved so that ``param + keep_total``
            stays at its baseline sum: a front/rear split at a constant total.

    Returns:
        Per scale ``{"scale", "lltd_front", "lap_time_s", "front_limited_share"}``, the last
        the share of mesh intervals in corners where the front axle saturates first.

    Every scale runs on one mesh, ``setup``'s own (:func:`build_mesh` sizes its
    jerk-limiting grid from the base lap, and a lap on it keeps that grid's size, so its
    jerk window is ``jerk_time`` times its lap over the base lap): the baseline's lap is the
    one its own mesh gives, the calibrated 19.620 s for bs19-passive.
    """
    out = []
    if callable(param):
        if keep_total is not None:
            raise InputError("lltd_curve keep_total: only with a field's name as param")
        vary = param
    else:
        base_val = float(getattr(setup.suspension, param))
        total = None if keep_total is None else base_val + float(getattr(setup.suspension,
                                                                         keep_total))

        def vary(setup, sc):
            vals = {param: np.asarray(base_val * float(sc))}
            if total is not None:
                other = total - base_val * float(sc)
                if not other > 0:
                    raise InputError(f"lltd_curve {keep_total}: the split leaves it at "
                                     f"{other:g}")
                vals[keep_total] = np.asarray(other)
            return dataclasses.replace(setup, suspension=dataclasses.replace(setup.suspension,
                                                                             **vals))

    def with_mu(car):
        return car if mu is None else dataclasses.replace(car, mu=jnp.asarray(mu,
                                                                            car.mass.dtype))
    # the baseline's mesh, not the first scale's: a held grid sized for a lap 0.7 s slower
    # shortened every other lap's jerk window by 3.5% (30 ms on bs19-passive's baseline)
    check_static_stability(setup)
    mesh = build_mesh(with_mu(LapCar.from_setup(setup)), track)
    for sc in scales:
        s = vary(setup, float(sc))
        check_static_stability(s)
        car = with_mu(LapCar.from_setup(s))
        t = float(run_lap(car, mesh).lap_time)
        chi = np.asarray(car.lateral_transfer)
        b1, b2 = float(s.vehicle.b1), float(s.vehicle.b2)
        lltd = chi[0] * 2 * b1 / (chi[0] * 2 * b1 + chi[1] * 2 * b2)
        kap = np.asarray(mesh.kappa)
        ratio = np.asarray(car.limiting_axle(mesh.kappa))
        corner = np.abs(kap) > 1e-3
        out.append({"scale": float(sc), "lltd_front": float(lltd), "lap_time_s": t,
                    "front_limited_share": float(np.mean(ratio[corner] < 1.0))})
    return out
