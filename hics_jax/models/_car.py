"""The 7-DOF car as a pure function: ``CarModel`` (static, precomputed) and its dynamics.

Both models share one form. Suspension elements act on coordinates ``e = P d`` of the
wheel-station deflections ``d = D q``:

- passive: ``P = diag(1/MR)`` (damper strokes); springs and ARBs are wheel-station rates;
- HIS: ``P = T^{-1} diag(1/MR)`` (unit displacements, Eq. 31); springs are unit rates.

The elastic part collapses into one symmetric stiffness ``K`` (7×7, tyres included). The
equations of motion are

    M q'' = -K q - D^T P^T f_D(P D q') - E^T c_t (E q' - y') + E^T k_t y + Q(v, a_lat, a_long)

with ``f_D`` the damper law at each element. A unilateral tyre replaces the tyre terms by
``E^T (g(F0 + k_t (y - E q) + c_t (y' - E q')) - F0)`` with ``g`` its contact law, and
travel stops add ``-D^T f_S(D q)`` (models/_contact.py). ``K`` carries the body weight's
moment in roll and pitch, ``-m g dz_roll`` and ``-m g dz_pitch`` on the diagonal, unless the
setup turns ``body_gravity`` off (the paper's reading). ``build_model`` is differentiable in
the setup, and ``acceleration`` is pure, so the engine may vmap, jit and grad through both.
"""

from __future__ import annotations

from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .._constants import GRAVITY
from .._setup import Damper, HISuspension, PassiveSuspension, Setup, TravelStops, Tyre
from ._contact import contact_force, static_wheel_loads, stop_force
from ._damper import damper_force, low_speed_rate
from ._geometry import deflection_matrix, mass_diagonal, wheel_selector
from ._his import his_unit_map


class CarModel(eqx.Module):
    """Precomputed matrices of one setup; built once per solve by :func:`build_model`.

    Attributes:
        D: deflection matrix, ``d = D q`` (4×7), compression positive.
        P: element map, ``e = P d`` (4×4).
        PD: ``P D``, the elements' deflections from the coordinates, ``e = PD q`` (4×7):
            formed once here, not at every stage (and a gradient then carries one
            cotangent for it, not one for each factor).
        mass: diagonal of ``M`` (7,).
        K: full stiffness matrix (7×7), springs, ARBs and tyres.
        k_tyre, c_tyre: per-wheel tyre rate and damping (4,).
        static_load: ``F0``, each tyre's load at rest, N (4,).
        dampers: the four element dampers (passive: FL FR RL RR; HIS: b p r w).
        tyre: the contact model and law.
        stops: travel stops, or None.
        kind: ``"passive"`` or ``"his"``.

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import build_model
        >>> model = build_model(hics_jax.load_setup("bs19-his"))
        >>> model.kind, model.D.shape, model.P.shape, len(model.dampers)
        ('his', (4, 7), (4, 4), 4)
    """

    D: Float[Array, "4 7"]
    P: Float[Array, "4 4"]
    PD: Float[Array, "4 7"]
    mass: Float[Array, "7"]
    K: Float[Array, "7 7"]
    k_tyre: Float[Array, "4"]
    c_tyre: Float[Array, "4"]
    static_load: Float[Array, "4"]
    dampers: tuple[Damper, Damper, Damper, Damper]
    tyre: Tyre
    stops: TravelStops | None
    kind: Literal["passive", "his"] = eqx.field(static=True)

    @property
    def element_rates(self) -> Float[Array, "4"]:
        """Low-speed (linearised) damper rates at the elements."""
        return jnp.stack([low_speed_rate(d) for d in self.dampers])


def suspension_stiffness(setup: Setup) -> Float[Array, "4 4"]:
    """Suspension stiffness at the wheel stations, ``K_d`` with ``V = ½ dᵀ K_d d``.

    Passive: ``diag(k_f, k_f, k_r, k_r)`` plus each ARB's ``K_arb / (4 b²) [[1, -1], [-1, 1]]``,
    from the ARB potential ``½ K_arb ((d_L - d_R) / (2b))²``. HIS: ``Pᵀ diag(k_unit) P``.

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import suspension_stiffness
        >>> kd = suspension_stiffness(hics_jax.load_setup("bs19-passive"))
        >>> bool((kd == kd.T).all()), bool(kd[0, 1] < 0)  # the front ARB couples FL and FR
        (True, True)
    """
    s, v = setup.suspension, setup.vehicle
    if isinstance(s, PassiveSuspension):
        kd = jnp.diag(jnp.stack([s.k_f, s.k_f, s.k_r, s.k_r]))
        pair = jnp.array([[1.0, -1.0], [-1.0, 1.0]], dtype=kd.dtype)
        kd = kd.at[:2, :2].add(s.arb_f / (4 * v.b1**2) * pair)
        kd = kd.at[2:, 2:].add(s.arb_r / (4 * v.b2**2) * pair)
        return kd
    if isinstance(s, HISuspension):
        p = his_unit_map(s)
        return p.T @ (s.unit_stiffness()[:, None] * p)
    raise TypeError(f"unknown suspension {type(s).__name__}")


def element_map(setup: Setup) -> Float[Array, "4 4"]:
    s = setup.suspension
    if isinstance(s, PassiveSuspension):
        return jnp.diag(1.0 / jnp.stack([s.mr_f, s.mr_f, s.mr_r, s.mr_r]))
    return his_unit_map(s)


def build_model(setup: Setup) -> CarModel:
    """Precompute the matrices of ``setup`` (differentiable in every float leaf).

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import build_model
        >>> model = build_model(hics_jax.load_setup("bs19-passive"))
        >>> model.K.shape, bool((abs(model.K - model.K.T) < 1e-9).all())
        ((7, 7), True)
    """
    v, s = setup.vehicle, setup.suspension
    dmat = deflection_matrix(v)
    e = wheel_selector(dmat.dtype)
    kt = v.tyre_rates()
    k = dmat.T @ suspension_stiffness(setup) @ dmat + e.T @ (kt[:, None] * e)
    k = k - jnp.diag(gravity_stiffness(setup))
    if isinstance(s, PassiveSuspension):
        dampers = (s.damper_f, s.damper_f, s.damper_r, s.damper_r)
    else:
        dampers = s.unit_dampers()
    pmat = element_map(setup)
    return CarModel(
        D=dmat,
        P=pmat,
        PD=pmat @ dmat,
        mass=mass_diagonal(v),
        K=0.5 * (k + k.T),
        k_tyre=kt,
        c_tyre=v.tyre_damping(),
        static_load=static_wheel_loads(v),
        dampers=dampers,
        tyre=setup.tyre,
        stops=setup.stops,
        kind=setup.model,
    )


def gravity_stiffness(setup: Setup) -> Float[Array, "7"]:
    """The body weight's destabilising rates, ``m g dz_roll`` and ``m g dz_pitch``, N m/rad.

    Rolled by ``φ`` about the roll axis, the sprung CG moves ``dz_roll φ`` sideways and its
    weight adds the moment ``m g dz_roll φ`` in the direction of the roll: a negative roll
    stiffness (and the same in pitch). Returned as the 7 diagonal entries subtracted from
    ``K``; zeros when ``setup.body_gravity`` is off (the paper's reading).

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import gravity_stiffness
        >>> g = gravity_stiffness(hics_jax.load_setup("bs19-passive"))
        >>> round(float(g[1]), 1), round(float(g[2]), 1), float(g[0])  # roll, pitch, bounce
        (659.6, 887.7, 0.0)
    """
    v = setup.vehicle
    zero = jnp.zeros_like(v.m)
    if not setup.body_gravity:
        return jnp.stack([zero] * 7)
    w = v.m * GRAVITY
    return jnp.stack([zero, w * v.dz_roll, w * v.dz_pitch, zero, zero, zero, zero])


def _lift(v: Array, like: Array) -> Array:
    """Give ``v`` trailing unit axes so it broadcasts against ``like``'s batch axes.

    The dynamics accept states of shape ``(7,)`` or batch-last ``(7, B)`` (the engine's fixed
    step layout, where every elementwise op runs over a contiguous row of seeds); the
    configuration and the loads, shared by the batch, are lifted explicitly because the
    tests forbid implicit rank promotion.
    """
    return v.reshape(v.shape + (1,) * (like.ndim - v.ndim))


def element_forces(model: CarModel, e_dot: Float[Array, "4 ..."]) -> Float[Array, "4 ..."]:
    """Damper force of each element at its own velocity (trailing batch axes allowed).

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.models import build_model, element_forces
        >>> model = build_model(hics_jax.load_setup("bs19-passive-linear"))
        >>> f = element_forces(model, jnp.array([0.1, 0.1, 0.0, -0.1]))
        >>> bool(f[0] > 0), float(f[2]), bool(f[3] < 0)
        (True, 0.0, True)
    """
    first = model.dampers[0]
    same = all((d.law, d.progressivity) == (first.law, first.progressivity)
               for d in model.dampers)
    if not same:
        return jnp.stack([damper_force(d, e_dot[i]) for i, d in enumerate(model.dampers)])
    # One law, so one evaluation over all four rows with the parameters stacked as a column:
    # the same arithmetic per element as four separate calls, a quarter of the program
    # (each call is traced at every stage of every step, and gradients trace it again).
    stacked = jax.tree_util.tree_map(
        lambda *xs: _lift(jnp.stack(xs), e_dot), *model.dampers)
    return damper_force(stacked, e_dot)


def acceleration(
    model: CarModel,
    q: Float[Array, "7 ..."],
    qd: Float[Array, "7 ..."],
    road: Float[Array, "4 ..."],
    road_rate: Float[Array, "4 ..."],
    loads: Float[Array, "7 ..."],
) -> Float[Array, "7 ..."]:
    """``q''`` from the equations of motion.

    Args:
        model: from :func:`build_model`.
        q, qd: coordinates and velocities, ``(7,)`` or batch-last ``(7, B)``.
        road, road_rate: road height under each wheel and its time derivative.
        loads: generalised loads from :func:`~hics_jax.models.generalized_loads`, ``(7,)``
            when the whole batch shares them.

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.models import acceleration, build_model, static_equilibrium
        >>> model = build_model(hics_jax.load_setup("bs19-passive"))
        >>> road, loads = jnp.zeros(4), jnp.zeros(7).at[0].set(-1000.0)
        >>> q0 = static_equilibrium(model, road, loads)
        >>> bool(jnp.max(jnp.abs(acceleration(model, q0, jnp.zeros(7), road, road, loads))) < 1e-9)
        True
    """
    e_dot = model.PD @ qd
    f_damp = model.PD.T @ element_forces(model, e_dot)
    wheel_v = qd[3:]
    if model.tyre.contact == "linear":
        f_tyre = _lift(model.k_tyre, road) * road + _lift(model.c_tyre, road) * (
            road_rate - wheel_v
        )
    else:
        # K q holds k_t x on the wheel rows; add it back and apply the contact law to the
        # total load, minus the static share that gravity's balance already holds.
        f0 = _lift(model.static_load, road)
        total = f0 + tyre_loads_linear(model, q, qd, road, road_rate)
        f_tyre = contact_force(model.tyre, total) - f0 + _lift(model.k_tyre, road) * q[3:]
    body = jnp.zeros((3, *q.shape[1:]), q.dtype)
    force = -model.K @ q - f_damp + _lift(loads, q) + jnp.concatenate([body, f_tyre])
    if model.stops is not None:
        force = force - model.D.T @ stop_force(model.stops, model.D @ q)
    return force / _lift(model.mass, q)


def dissipated_power(model: CarModel, qd: Float[Array, "7"]) -> Float[Array, ""]:
    """Power taken out by the dampers (>= 0 for any passive damper law) with the road at rest.

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.models import build_model, dissipated_power
        >>> model = build_model(hics_jax.load_setup("bs19-his"))
        >>> qd = jnp.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2, 0.0])
        >>> bool(dissipated_power(model, qd) > 0)
        True
    """
    e_dot = model.PD @ qd
    return e_dot @ element_forces(model, e_dot) + qd[3:] @ (model.c_tyre * qd[3:])


def mechanical_energy(model: CarModel, q: Float[Array, "7"], qd: Float[Array, "7"]) -> Array:
    """``½ q'ᵀ M q' + ½ qᵀ K q``, the energy about equilibrium with the road flat.

    With a unilateral tyre the tyres' part is the potential of the contact law, and travel
    stops add theirs, so that ``d/dt`` of this energy along the motion is minus the power
    the dampers and the tyre damping take out (tests/test_contact.py checks it).

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.models import build_model, mechanical_energy
        >>> model = build_model(hics_jax.load_setup("bs19-passive"))
        >>> q = jnp.zeros(7).at[0].set(0.01)
        >>> e_pot = float(mechanical_energy(model, q, jnp.zeros(7)))
        >>> e_kin = float(mechanical_energy(model, jnp.zeros(7), jnp.zeros(7).at[0].set(1.0)))
        >>> e_pot > 0, round(e_kin, 6) == round(0.5 * float(model.mass[0]), 6)
        (True, True)
    """
    energy = 0.5 * qd @ (model.mass * qd) + 0.5 * q @ (model.K @ q)
    if model.tyre.contact != "linear":
        # Swap the tyres' quadratic potential for that of the contact law g:
        # U(x) = F0 x + (G(F0 - k x) - G(F0)) / k with G' = g, so that -U'(x) = g(..) - F0.
        x, k, f0 = q[3:], model.k_tyre, model.static_load
        big_g = _contact_potential(model.tyre)
        u = f0 * x + (big_g(f0 - k * x) - big_g(f0)) / k
        energy = energy - 0.5 * x @ (k * x) + jnp.sum(u)
    if model.stops is not None:
        energy = energy + jnp.sum(_stop_potential(model.stops, model.D @ q))
    return energy


def _contact_potential(tyre: Tyre):
    """``G`` with ``G' = g``, the contact law's antiderivative in the load."""
    if tyre.law == "exact":
        return lambda f: 0.5 * jnp.maximum(f, 0.0) ** 2

    def smooth(f):
        w = tyre.width.astype(f.dtype)
        r = jnp.sqrt(f * f + w * w)
        return 0.25 * f * f + 0.25 * (f * r + w * w * jnp.arcsinh(f / w))

    return smooth


def _stop_potential(stops: TravelStops, d: Array) -> Array:
    """``∫ rate δ²/(δ + ramp) dδ = rate (δ²/2 - ramp δ + ramp² ln(1 + δ/ramp))`` per stop."""
    gb, kb, gd, kd = (x.astype(d.dtype) for x in stops.per_wheel())
    r = stops.ramp.astype(d.dtype)

    def v(delta, rate):
        return rate * (0.5 * delta**2 - r * delta + r * r * jnp.log1p(delta / r))

    return v(jnp.maximum(d - gb, 0.0), kb) + v(jnp.maximum(-d - gd, 0.0), kd)


def tyre_loads(
    model: CarModel,
    q: Float[Array, "7 ..."],
    qd: Float[Array, "7 ..."],
    road: Float[Array, "4 ..."],
    road_rate: Float[Array, "4 ..."],
) -> Float[Array, "4 ..."]:
    """Dynamic tyre force at each wheel (positive = more load than static), N.

    The force the tyre's contact law puts on the wheel minus its static share ``F0``: for a
    linear tyre ``k_t (y - x) + c_t (y' - x')``; a unilateral tyre never goes below ``-F0``.

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.models import build_model, tyre_loads
        >>> model = build_model(hics_jax.load_setup("bs19-passive-linear"))
        >>> bump = jnp.array([0.01, 0.0, 0.0, 0.0])  # 10 mm under the front-left tyre
        >>> f = tyre_loads(model, jnp.zeros(7), jnp.zeros(7), bump, jnp.zeros(4))
        >>> bool(f[0] > 0), [float(x) for x in f[1:]]
        (True, [0.0, 0.0, 0.0])
    """
    dyn = tyre_loads_linear(model, q, qd, road, road_rate)
    if model.tyre.contact == "linear":
        return dyn
    f0 = _lift(model.static_load, road)
    return contact_force(model.tyre, f0 + dyn) - f0


def tyre_loads_linear(
    model: CarModel,
    q: Float[Array, "7 ..."],
    qd: Float[Array, "7 ..."],
    road: Float[Array, "4 ..."],
    road_rate: Float[Array, "4 ..."],
) -> Float[Array, "4 ..."]:
    """``k_t (y - x) + c_t (y' - x')``: the tyre's dynamic load before any contact law, N."""
    return _lift(model.k_tyre, road) * (road - q[3:]) + _lift(model.c_tyre, road) * (
        road_rate - qd[3:]
    )


def total_tyre_loads(
    model: CarModel,
    q: Float[Array, "7 ..."],
    qd: Float[Array, "7 ..."],
    road: Float[Array, "4 ..."],
    road_rate: Float[Array, "4 ..."],
) -> Float[Array, "4 ..."]:
    """The total vertical load on each tyre, ``F0 + dynamic``, N: what the road carries.

    Negative only for a linear tyre (tension, where that model is invalid).

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.models import build_model, total_tyre_loads
        >>> model = build_model(hics_jax.load_setup("bs19-passive-linear"))  # linear tyres
        >>> q = jnp.zeros(7).at[3].set(0.02)  # FL wheel 20 mm up into the air, road flat
        >>> f = total_tyre_loads(model, q, jnp.zeros(7), jnp.zeros(4), jnp.zeros(4))
        >>> round(float(f[0]), 1), round(float(f[1]), 1)  # 1700 N of tension on a linear tyre
        (-1065.3, 634.7)
        >>> uni = build_model(hics_jax.load_setup("bs19-passive"))  # unilateral, smooth
        >>> round(float(total_tyre_loads(uni, q, jnp.zeros(7), jnp.zeros(4), jnp.zeros(4))[0]), 3)
        0.023
    """
    return _lift(model.static_load, road) + tyre_loads(model, q, qd, road, road_rate)


def static_equilibrium(
    model: CarModel, road: Float[ArrayLike, "4"], loads: Float[ArrayLike, "7"]
) -> Float[Array, "7"]:
    """Coordinates at rest under ``loads`` with the wheels on ``road``: ``K q = Q + Eᵀ k_t y``.

    The dampers carry no force at zero velocity, so only springs and tyres matter.

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.models import build_model, static_equilibrium
        >>> model = build_model(hics_jax.load_setup("bs19-passive-linear"))
        >>> q = static_equilibrium(model, jnp.full(4, 0.02), jnp.zeros(7))  # road 20 mm higher
        >>> bool(jnp.allclose(q, jnp.array([0.02, 0, 0, 0.02, 0.02, 0.02, 0.02]), atol=1e-12))
        True
    """
    rhs = loads + jnp.concatenate([jnp.zeros(3, road.dtype), model.k_tyre * road])
    q = solve_stiffness(model.K, rhs)
    if model.stops is None and model.tyre.contact == "linear":
        return q
    # With travel stops the rest position may sit on a stop (the squat under downforce), and
    # the smooth contact law sits w²/(4F) off the linear tyre: Newton on the static force
    # balance from the linear solution. Both are C¹ and monotone, so a few steps reach
    # machine precision.
    zero_q, zero_y = jnp.zeros_like(q), jnp.zeros_like(road)

    def force(x):
        return acceleration(model, x, zero_q, road, zero_y, loads) * model.mass

    def newton(_, x):
        return x + solve_stiffness(-jax.jacfwd(force)(x), force(x))

    # A loop, not eight written-out steps: each holds a Jacobian of the whole model, and
    # unrolled they were 40% of a solve's compiled program.
    return jax.lax.fori_loop(0, 8, newton, q)


def solve_stiffness(a: Float[Array, "n n"], b: Float[Array, " n"]) -> Float[Array, " n"]:
    """``a⁻¹ b`` for a small stiffness matrix, by Gauss–Jordan elimination in a loop.

    Not ``jnp.linalg.solve``: vmapped over thousands of seeds, that becomes a batched LAPACK
    ``getrf``, which splits its batch over the CPU's thread pool and waits for it. With
    several CPU devices, each device's program holds a thread of that same pool while it
    waits, and on two cores the run deadlocks (seen at 2,048 seeds per device). Here the
    elimination is elementwise work over the batch, in a ``fori_loop`` so that it adds little
    to the compiled program. A stiffness matrix (springs, tyres and stops at rest: symmetric
    positive definite) needs no pivoting.

    Example:
        >>> import jax.numpy as jnp
        >>> a = jnp.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]])
        >>> b = jnp.array([1.0, 2.0, 3.0])
        >>> bool(jnp.allclose(a @ solve_stiffness(a, b), b, rtol=1e-14))
        True
    """
    n = a.shape[-1]
    rows = jnp.arange(n)

    def eliminate(k, m):  # clear column k from every other row
        pivot = m[k]
        factors = jnp.where(rows == k, 0.0, m[:, k] / pivot[k])
        return m - factors[:, None] * pivot[None, :]

    m = jax.lax.fori_loop(0, n, eliminate, jnp.concatenate([a, b[:, None]], axis=1))
    return m[:, n] / jnp.diagonal(m)
