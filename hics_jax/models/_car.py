"""The 7-DOF car as a pure function: ``CarModel`` (static, precomputed) and its dynamics.

Both models share one form. Suspension elements act on coordinates ``e = P d`` of the
wheel-station deflections ``d = D q``:

- passive: ``P = diag(1/MR)`` (damper strokes); springs and ARBs are wheel-station rates;
- HIS: ``P = T^{-1} diag(1/MR)`` (unit displacements, Eq. 31); springs are unit rates.

The elastic part collapses into one symmetric stiffness ``K`` (7×7, tyres included). The
equations of motion are

    M q'' = -K q - D^T P^T f_D(P D q') - E^T c_t (E q' - y') + E^T k_t y + Q(v, a_lat, a_long)

with ``f_D`` the damper law at each element. ``build_model`` is differentiable in the setup,
and ``acceleration`` is pure, so the engine may vmap, jit and grad through both.
"""

from __future__ import annotations

from typing import Literal

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._setup import Damper, HISuspension, PassiveSuspension, Setup
from ._damper import damper_force, low_speed_rate
from ._geometry import deflection_matrix, mass_diagonal, wheel_selector
from ._his import his_unit_map


class CarModel(eqx.Module):
    """Precomputed matrices of one setup; built once per solve by :func:`build_model`.

    Attributes:
        D: deflection matrix, ``d = D q`` (4×7), compression positive.
        P: element map, ``e = P d`` (4×4).
        mass: diagonal of ``M`` (7,).
        K: full stiffness matrix (7×7), springs, ARBs and tyres.
        k_tyre, c_tyre: per-wheel tyre rate and damping (4,).
        dampers: the four element dampers (passive: FL FR RL RR; HIS: b p r w).
        kind: ``"passive"`` or ``"his"``.
    """

    D: Float[Array, "4 7"]
    P: Float[Array, "4 4"]
    mass: Float[Array, "7"]
    K: Float[Array, "7 7"]
    k_tyre: Float[Array, "4"]
    c_tyre: Float[Array, "4"]
    dampers: tuple[Damper, Damper, Damper, Damper]
    kind: Literal["passive", "his"] = eqx.field(static=True)

    @property
    def element_rates(self) -> Float[Array, "4"]:
        """Low-speed (linearised) damper rates at the elements."""
        return jnp.stack([low_speed_rate(d) for d in self.dampers])


def suspension_stiffness(setup: Setup) -> Float[Array, "4 4"]:
    """Suspension stiffness at the wheel stations, ``K_d`` with ``V = ½ dᵀ K_d d``.

    Passive: ``diag(k_f, k_f, k_r, k_r)`` plus each ARB's ``K_arb / (4 b²) [[1, -1], [-1, 1]]``,
    from the ARB potential ``½ K_arb ((d_L - d_R) / (2b))²``. HIS: ``Pᵀ diag(k_unit) P``.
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
    if isinstance(s, PassiveSuspension):
        dampers = (s.damper_f, s.damper_f, s.damper_r, s.damper_r)
    else:
        dampers = s.unit_dampers()
    return CarModel(
        D=dmat,
        P=element_map(setup),
        mass=mass_diagonal(v),
        K=0.5 * (k + k.T),
        k_tyre=kt,
        c_tyre=v.tyre_damping(),
        dampers=dampers,
        kind=setup.model,
    )


def element_forces(model: CarModel, e_dot: Float[Array, "4"]) -> Float[Array, "4"]:
    """Damper force of each element at its own velocity."""
    return jnp.stack([damper_force(d, e_dot[i]) for i, d in enumerate(model.dampers)])


def acceleration(
    model: CarModel,
    q: Float[Array, "7"],
    qd: Float[Array, "7"],
    road: Float[Array, "4"],
    road_rate: Float[Array, "4"],
    loads: Float[Array, "7"],
) -> Float[Array, "7"]:
    """``q''`` from the equations of motion.

    Args:
        model: from :func:`build_model`.
        q, qd: coordinates and velocities.
        road, road_rate: road height under each wheel and its time derivative.
        loads: generalised loads from :func:`~hics_jax.models.generalized_loads`.
    """
    e_dot = model.P @ (model.D @ qd)
    f_damp = model.D.T @ (model.P.T @ element_forces(model, e_dot))
    wheel_v = qd[3:]
    f_tyre = model.k_tyre * road + model.c_tyre * (road_rate - wheel_v)
    force = -model.K @ q - f_damp + loads + jnp.concatenate([jnp.zeros(3, q.dtype), f_tyre])
    return force / model.mass


def dissipated_power(model: CarModel, qd: Float[Array, "7"]) -> Float[Array, ""]:
    """Power taken out by the dampers (>= 0 for any passive damper law) with the road at rest."""
    e_dot = model.P @ (model.D @ qd)
    return e_dot @ element_forces(model, e_dot) + qd[3:] @ (model.c_tyre * qd[3:])


def mechanical_energy(model: CarModel, q: Float[Array, "7"], qd: Float[Array, "7"]) -> Array:
    """``½ q'ᵀ M q' + ½ qᵀ K q``, the energy about equilibrium with the road flat."""
    return 0.5 * qd @ (model.mass * qd) + 0.5 * q @ (model.K @ q)


def tyre_loads(
    model: CarModel,
    q: Float[Array, "7"],
    qd: Float[Array, "7"],
    road: Float[Array, "4"],
    road_rate: Float[Array, "4"],
) -> Float[Array, "4"]:
    """Dynamic tyre force at each wheel (positive = more load than static), N."""
    return model.k_tyre * (road - q[3:]) + model.c_tyre * (road_rate - qd[3:])


def static_equilibrium(
    model: CarModel, road: Float[Array, "4"], loads: Float[Array, "7"]
) -> Float[Array, "7"]:
    """Coordinates at rest under ``loads`` with the wheels on ``road``: ``K q = Q + Eᵀ k_t y``.

    The dampers carry no force at zero velocity, so only springs and tyres matter.
    """
    rhs = loads + jnp.concatenate([jnp.zeros(3, road.dtype), model.k_tyre * road])
    return jnp.linalg.solve(model.K, rhs)
