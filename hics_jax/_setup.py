"""Immutable parameter pytrees: Vehicle, Damper, PassiveSuspension, HISuspension and Setup.

Every float is a JAX scalar leaf, so ``jax.grad`` reaches it; names, model kind and damper law
are static fields. All values are SI (m, kg, s, N, rad). Derived quantities are properties,
so they stay differentiable functions of the leaves.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._errors import InputError

# Leaves are NumPy float64 as loaded (full precision whatever JAX's x64 mode), JAX arrays once
# cast for a run, or tracers under a transformation.
Leaf = Array | np.ndarray | np.floating
Scalar = Float[ArrayLike, ""]  # also a Python or NumPy number, as a user writes one
DamperLaw = Literal["smooth", "exact", "linear"]
ContactModel = Literal["linear", "unilateral"]
ContactLaw = Literal["exact", "smooth"]


def _check(module: eqx.Module, positive=(), nonnegative=(), unit_interval=()) -> None:
    """Refuse impossible values of a module built from Python, as the TOML loader does.

    Only concrete values are checked: under ``jax.grad``, ``jit`` or ``vmap`` the leaves are
    tracers without values (and modules rebuilt by tree operations skip ``__init__``).
    """
    name = type(module).__name__
    for keys, ok, rule in ((positive, lambda a: a > 0, "> 0"),
                           (nonnegative, lambda a: a >= 0, ">= 0"),
                           (unit_interval, lambda a: (a >= 0) & (a <= 1), "in [0, 1]")):
        for key in keys:
            value = getattr(module, key)
            if isinstance(value, jax.core.Tracer):
                continue
            a = np.asarray(value)
            if not np.all(np.isfinite(a)):
                raise InputError(f"{name} {key}: must be finite, got {value!r}")
            if not np.all(ok(a)):
                raise InputError(f"{name} {key}: must be {rule}, got {a.tolist()!r}")


class LapSimParams(eqx.Module):
    """Point-mass lap-simulation inputs that the paper does not give (FS-typical values).

    Attributes:
        mu: peak tyre friction coefficient at the nominal load.
        load_sensitivity: fractional drop of mu per unit of relative load increase
            (``mu = mu0 * (1 - load_sensitivity * (Fz/Fz0 - 1))``); 0 disables it.
        power: engine power at the wheels, W.
        drag_coefficient: drag coefficient referred to the frontal area ``A_f``.
        rolling_resistance: rolling-resistance coefficient.
        driven_share: share of the tyre load on the driven (rear) axle, for the traction
            limit when accelerating.

    Example:
        >>> import hics_jax
        >>> p = hics_jax.load_vehicle("bs19").lapsim
        >>> round(float(p.mu), 3), 0 < float(p.driven_share) <= 1  # mu: calibrated to the lap
        (1.209, True)
    """

    mu: Scalar
    load_sensitivity: Scalar
    power: Scalar
    drag_coefficient: Scalar
    rolling_resistance: Scalar
    driven_share: Scalar

    def __check_init__(self):
        _check(self, positive=("mu", "power"),
               nonnegative=("load_sensitivity", "drag_coefficient", "rolling_resistance"),
               unit_interval=("driven_share",))


class LapTimeParams(eqx.Module):
    """How the ride feeds back into the lap: tyre load sensitivity and the aero map.

    Read by :func:`hics_jax.lap_time` only (docs/laptime.md); the ride model and the
    point-mass lap of :func:`~hics_jax.inputs.simulate_lap` do not use them. All zero is the
    rigid car: the lap time is then the base lap exactly.

    Attributes:
        pdy2: Pacejka's load sensitivity of the friction coefficient,
            ``mu(Fz) = mu0 (1 + pdy2 (Fz - Fz0) / Fz0)``, with ``Fz0`` the car's mean static
            wheel load ``m g / 4`` (so ``mu0`` stays the calibrated ``lapsim.mu``).
        aero_heave: relative change of ``C_L`` per metre of ride-height rise, 1/m.
        aero_pitch: relative change of ``C_L`` per radian of pitch (nose down positive).
        aero_pitch_loss: share of ``C_L`` lost at a pitch change of ``aero_pitch_angle``
            (either sign), as ``(1 - loss) ** ((θ / angle)²)``: the paper's IndyCar figure is
            0.5 at 1.3 deg.
        aero_pitch_angle: the pitch change of ``aero_pitch_loss``, rad.
        aero_balance_pitch: change of the downforce front share per radian of pitch.
        axle_mu: ``μ0`` of the axle-limited lap (:func:`hics_jax.laptime.axle_lap_time`),
            calibrated so that its base lap is the paper's; ``None``: ``lapsim.mu``, the
            point-mass lap's calibration. The point-mass lap does not read it.

    Example:
        >>> import hics_jax
        >>> p = hics_jax.load_vehicle("bs19").laptime
        >>> round(float(p.pdy2), 2), round(float(p.aero_pitch_loss), 2)
        (-0.2, 0.05)
    """

    pdy2: Scalar
    aero_heave: Scalar
    aero_pitch: Scalar
    aero_pitch_loss: Scalar
    aero_pitch_angle: Scalar
    aero_balance_pitch: Scalar
    axle_mu: Scalar | None = None

    def __check_init__(self):
        positive = ("aero_pitch_angle",) + (() if self.axle_mu is None else ("axle_mu",))
        _check(self, positive=positive, nonnegative=("aero_pitch_loss",))


class Vehicle(eqx.Module):
    """Mass, geometry, tyre and aero data of the car (paper Table A1).

    Distances ``a1``/``a2`` run from the front/rear axle to the sprung-mass CG, ``b1``/``b2``
    are the front/rear half tracks. ``dz_roll``/``dz_pitch`` are the distances from the sprung
    CG down to the roll and pitch axes (Eq. 1). Tyre rates are per wheel.

    Example:
        >>> import hics_jax
        >>> veh = hics_jax.load_vehicle("bs19")
        >>> round(float(veh.wheelbase), 3) == round(float(veh.a1 + veh.a2), 3), float(veh.m) > 0
        (True, True)
    """

    m: Scalar  # sprung mass
    m_f: Scalar  # unsprung mass per front wheel
    m_r: Scalar  # unsprung mass per rear wheel
    I_xx: Scalar  # sprung roll inertia about its CG
    I_yy: Scalar  # sprung pitch inertia about its CG
    a1: Scalar
    a2: Scalar
    b1: Scalar
    b2: Scalar
    h_cg: Scalar  # whole-car CG height
    h_smcg: Scalar  # sprung-mass CG height
    dz_roll: Scalar
    dz_pitch: Scalar
    h_rc_f: Scalar  # front roll-centre height
    h_rc_r: Scalar
    h_nsm_f: Scalar  # front unsprung CG height
    h_nsm_r: Scalar
    k_tf: Scalar
    k_tr: Scalar
    c_tf: Scalar
    c_tr: Scalar
    rho: Scalar  # air density
    A_f: Scalar  # frontal area
    C_L: Scalar  # downforce coefficient
    aero_front_share: Scalar  # share of downforce on the front axle
    lapsim: LapSimParams
    laptime: LapTimeParams | None = None  # None: the rigid car (all sensitivities 0)
    name: str = eqx.field(static=True, default="vehicle")

    def __check_init__(self):
        _check(self, positive=("m", "m_f", "m_r", "I_xx", "I_yy", "a1", "a2", "b1", "b2",
                               "h_cg", "h_smcg", "k_tf", "k_tr", "rho", "A_f"),
               nonnegative=("h_nsm_f", "h_nsm_r", "c_tf", "c_tr", "C_L"),
               unit_interval=("aero_front_share",))

    @property
    def wheelbase(self) -> Scalar:
        return self.a1 + self.a2

    @property
    def I_r(self) -> Scalar:
        """Roll inertia about the roll axis, ``Ixx + m dz_roll^2`` (Eq. 1, Huygens–Steiner)."""
        return self.I_xx + self.m * self.dz_roll**2

    @property
    def I_p(self) -> Scalar:
        """Pitch inertia about the pitch axis, ``Iyy + m dz_pitch^2`` (Eq. 1)."""
        return self.I_yy + self.m * self.dz_pitch**2

    @property
    def unsprung_mass(self) -> Scalar:
        return 2.0 * (self.m_f + self.m_r)

    @property
    def total_mass(self) -> Scalar:
        return self.m + self.unsprung_mass

    @property
    def sprung_front_share(self) -> Scalar:
        """WD_SM / 100: the sprung weight on the front axle, ``a2 / (a1 + a2)``."""
        return self.a2 / (self.a1 + self.a2)

    @property
    def h_pc(self) -> Scalar:
        """Pitch-centre height ``h_smcg - dz_pitch`` (docs/parameters.md)."""
        return self.h_smcg - self.dz_pitch

    @property
    def h_nsm_t(self) -> Scalar:
        """Height of the whole unsprung mass CG (mass-weighted)."""
        return (self.m_f * self.h_nsm_f + self.m_r * self.h_nsm_r) / (self.m_f + self.m_r)

    def corner_masses(self) -> Float[Array, "4"]:
        """Unsprung mass per wheel, in the order FL, FR, RL, RR."""
        return jnp.stack([self.m_f, self.m_f, self.m_r, self.m_r])

    def tyre_rates(self) -> Float[Array, "4"]:
        return jnp.stack([self.k_tf, self.k_tf, self.k_tr, self.k_tr])

    def tyre_damping(self) -> Float[Array, "4"]:
        return jnp.stack([self.c_tf, self.c_tf, self.c_tr, self.c_tr])


class Tyre(eqx.Module):
    """How the tyre meets the road: its contact model and, for a unilateral tyre, its law.

    The tyre's rates and damping are the vehicle's (``k_tf``/``k_tr``, ``c_tf``/``c_tr``);
    this module only says how the total load ``F = F0 + k_t (y - x) + c_t (y' - x')`` becomes
    the force on the wheel (docs/models.md, "Tyre contact"):

    - ``contact="linear"`` (the paper's reading): the force is ``F``, tension included;
    - ``contact="unilateral"``: it pushes and never pulls, ``max(0, F)`` with
      ``law="exact"``, or the C-infinity ``½ (F + sqrt(F² + w²))`` with ``law="smooth"``,
      which is at most ``w / 2`` above ``max(0, F)`` (at ``F = 0``) and never below it.

    Attributes:
        width: ``w`` of the smooth law, N.
        contact: ``"linear"`` or ``"unilateral"``.
        law: ``"exact"`` or ``"smooth"`` (read only when unilateral).

    Example:
        >>> import hics_jax
        >>> t = hics_jax.Tyre(contact="unilateral", law="smooth")
        >>> t.contact, t.law, float(t.width)
        ('unilateral', 'smooth', 10.0)
    """

    width: Scalar = eqx.field(default_factory=lambda: np.asarray(10.0, dtype=np.float64))
    contact: ContactModel = eqx.field(static=True, default="linear")
    law: ContactLaw = eqx.field(static=True, default="smooth")

    def __check_init__(self):
        if self.contact not in ("linear", "unilateral"):
            raise InputError(
                f"Tyre contact: expected 'linear' or 'unilateral', got {self.contact!r}")
        if self.law not in ("exact", "smooth"):
            raise InputError(f"Tyre law: expected 'exact' or 'smooth', got {self.law!r}")
        _check(self, positive=("width",))


class TravelStops(eqx.Module):
    """Optional progressive bump and droop stops per axle, at the wheel station.

    A stop engages when the wheel-station compression ``d`` (from the static ride height at
    rest) passes its gap: bump at ``d > gap_bump``, droop at ``-d > gap_droop``. With the
    stop's own compression ``δ`` its force is

        F(δ) = rate δ² / (δ + ramp),   δ >= 0,

    zero with zero slope at contact, stiffening to ``rate`` over a few ``ramp``: the
    progressive rise of a rubber or foam bump stop, and C¹ so the fixed-step solver meets
    no kink. It is elastic (a potential force), so it stores and returns energy.

    Attributes:
        gap_bump_f, gap_bump_r: free bump travel before the stop, m (> 0).
        rate_bump_f, rate_bump_r: the bump stop's asymptotic rate at the wheel, N/m.
        gap_droop_f, gap_droop_r: free droop travel, m (> 0).
        rate_droop_f, rate_droop_r: the droop stop's (top-out) rate, N/m.
        ramp: the progressive length, m.

    Example:
        >>> import hics_jax
        >>> stops = hics_jax.TravelStops.symmetric(gap_bump=0.025, rate_bump=1e5)
        >>> float(stops.gap_bump_f), float(stops.rate_droop_r)  # no droop stop unless given
        (0.025, 0.0)
    """

    gap_bump_f: Scalar
    gap_bump_r: Scalar
    rate_bump_f: Scalar
    rate_bump_r: Scalar
    gap_droop_f: Scalar
    gap_droop_r: Scalar
    rate_droop_f: Scalar
    rate_droop_r: Scalar
    ramp: Scalar

    @classmethod
    def symmetric(
        cls,
        gap_bump: float = 0.025,
        rate_bump: float = 0.0,
        gap_droop: float = 0.025,
        rate_droop: float = 0.0,
        ramp: float = 0.005,
    ) -> TravelStops:
        """The same stops on both axles."""
        def f(x):
            return np.asarray(x, dtype=np.float64)

        return cls(f(gap_bump), f(gap_bump), f(rate_bump), f(rate_bump), f(gap_droop),
                   f(gap_droop), f(rate_droop), f(rate_droop), f(ramp))

    def __check_init__(self):
        _check(self, positive=("gap_bump_f", "gap_bump_r", "gap_droop_f", "gap_droop_r",
                               "ramp"),
               nonnegative=("rate_bump_f", "rate_bump_r", "rate_droop_f", "rate_droop_r"))

    def per_wheel(self) -> tuple[Array, Array, Array, Array]:
        """``(gap_bump, rate_bump, gap_droop, rate_droop)``, each (4,) in FL FR RL RR order."""
        def four(f, r):
            return jnp.stack([f, f, r, r])

        return (four(self.gap_bump_f, self.gap_bump_r), four(self.rate_bump_f, self.rate_bump_r),
                four(self.gap_droop_f, self.gap_droop_r),
                four(self.rate_droop_f, self.rate_droop_r))


class Damper(eqx.Module):
    """One damper of Eq. (29), acting on its own piston (stroke) velocity.

    Attributes:
        rate: ``C_D``, the symmetric (geometric-mean) low-speed rate at the piston, N s/m. The
            compression rate is ``C_D (1 - e_D)`` and the rebound rate ``C_D / (1 - e_D)``.
        asymmetry: ``e_D``; ``rebound/compression = 1 / (1 - e_D)^2``.
        knee: knee velocity ``l`` at the piston, m/s.
        progressivity: ``λ`` (0 Coulomb, 1 viscous, 2 quadratic): a static choice of law
            shape, so each value compiles to its cheapest form.
        high_speed_ratio: ``r``, low-speed over high-speed damping.
        smoothing: width ``ε`` of the smooth form, m/s.
        law: ``"smooth"`` (C-infinity, default), ``"exact"`` (piecewise Eq. 29) or
            ``"linear"`` (``F = C_D v`` exactly).

    Example:
        >>> import equinox as eqx, hics_jax
        >>> d = hics_jax.load_setup("bs19-his").suspension.damper_r
        >>> d.law, float(d.rate) > 0
        ('smooth', True)
        >>> stiffer = eqx.tree_at(lambda x: x.rate, d, 2.0 * d.rate)  # modules are immutable
        >>> bool(stiffer.rate == 2.0 * d.rate), bool(d.rate < stiffer.rate)
        (True, True)
    """

    rate: Scalar
    asymmetry: Scalar
    knee: Scalar
    progressivity: float = eqx.field(static=True)
    high_speed_ratio: Scalar
    smoothing: Scalar
    law: DamperLaw = eqx.field(static=True, default="smooth")

    def __check_init__(self):
        if self.law not in ("smooth", "exact", "linear"):
            raise InputError(f"Damper law: expected smooth, exact or linear, got {self.law!r}")
        if not self.progressivity >= 0:
            raise InputError(f"Damper progressivity: must be >= 0, got {self.progressivity!r}")
        _check(self, positive=("knee", "high_speed_ratio", "smoothing"),
               nonnegative=("rate",))
        a = self.asymmetry
        if not isinstance(a, jax.core.Tracer) and not np.all(np.asarray(a) < 1):
            raise InputError(f"Damper asymmetry: must be < 1, got {np.asarray(a).tolist()!r}")


class PassiveSuspension(eqx.Module):
    """Conventional suspension: corner springs and dampers plus front and rear ARBs.

    ``k_f``/``k_r`` are wheel rates; ``arb_f``/``arb_r`` are roll stiffnesses at the wheels
    (N m/rad). The dampers act on the piston, whose stroke is wheel travel over the motion
    ratio, so a damper's wheel-level rate is ``rate / MR^2``.

    Example:
        >>> import hics_jax
        >>> s = hics_jax.load_setup("bs19-passive").suspension
        >>> round(float(s.c_f), 1), round(float(s.c_r), 1)  # wheel-level damping, N s/m
        (794.0, 1022.0)
    """

    k_f: Scalar
    k_r: Scalar
    arb_f: Scalar
    arb_r: Scalar
    mr_f: Scalar
    mr_r: Scalar
    damper_f: Damper
    damper_r: Damper

    def __check_init__(self):
        _check(self, positive=("k_f", "k_r", "mr_f", "mr_r"), nonnegative=("arb_f", "arb_r"))

    @property
    def c_f(self) -> Scalar:
        """Front damping at the wheel (linear regime), N s/m."""
        return self.damper_f.rate / self.mr_f**2

    @property
    def c_r(self) -> Scalar:
        return self.damper_r.rate / self.mr_r**2


class HISuspension(eqx.Module):
    """Smith–Walker modal hydraulic suspension: bounce, pitch, roll and warp units.

    Unit order everywhere: bounce (1), pitch (2), roll (3), warp (4). Stiffnesses and dampers
    act on the unit's own displacement ``u = T^{-1} (d / MR)``.

    Attributes:
        k_b, k_p, k_r, k_w: unit stiffnesses, N/m.
        damper_b, damper_p, damper_r, damper_w: unit dampers.
        area_ratios: ``|T[i, j]|``, the area of unit j's chamber in wheel i's circuit over the
            wheel-cylinder area; shape (4, 4), rows FL FR RL RR.
        mr_f, mr_r: wheel travel per cylinder travel.

    Example:
        >>> import hics_jax
        >>> s = hics_jax.load_setup("bs19-his").suspension
        >>> s.unit_stiffness().shape, s.area_ratios.shape, len(s.unit_dampers())
        ((4,), (4, 4), 4)
    """

    k_b: Scalar
    k_p: Scalar
    k_r: Scalar
    k_w: Scalar
    damper_b: Damper
    damper_p: Damper
    damper_r: Damper
    damper_w: Damper
    area_ratios: Float[Leaf, "4 4"]
    mr_f: Scalar
    mr_r: Scalar

    def __check_init__(self):
        _check(self, positive=("k_b", "k_p", "k_r", "mr_f", "mr_r", "area_ratios"),
               nonnegative=("k_w",))

    def unit_stiffness(self) -> Float[Array, "4"]:
        return jnp.stack([self.k_b, self.k_p, self.k_r, self.k_w])

    def unit_dampers(self) -> tuple[Damper, Damper, Damper, Damper]:
        return (self.damper_b, self.damper_p, self.damper_r, self.damper_w)


Suspension = PassiveSuspension | HISuspension


class Setup(eqx.Module):
    """A complete car: the vehicle, one suspension, the tyre contact and optional stops.

    The top-level parameter pytree. ``tyre`` defaults to the paper's linear (bilateral)
    tyre, ``stops`` to none, and ``body_gravity`` to True: the sprung weight's destabilising
    moment in roll and pitch (docs/models.md, "Gravity in roll and pitch").

    Example:
        >>> import hics_jax
        >>> setup = hics_jax.load_setup("bs19-his")
        >>> setup.model, float(setup.suspension.k_b)
        ('his', 324000.0)
    """

    vehicle: Vehicle
    suspension: PassiveSuspension | HISuspension
    name: str = eqx.field(static=True, default="setup")
    tyre: Tyre = eqx.field(default_factory=Tyre)
    stops: TravelStops | None = None
    # The weight's moment through the CG height above the roll and pitch axes
    # (``-m g dz φ``, ``-m g dz θ`` in the stiffness); False is the paper's reading.
    body_gravity: bool = eqx.field(static=True, default=True)

    @property
    def model(self) -> Literal["passive", "his"]:
        return "his" if isinstance(self.suspension, HISuspension) else "passive"

    def nameless(self) -> Setup:
        """The same setup under the default names. Names are static fields, so they would key
        a compiled program, and the physics never reads them: two setups equal but for their
        names share one program this way.

        Example:
            >>> import hics_jax
            >>> s = hics_jax.load_setup("bs19-passive").nameless()
            >>> s.name, s.vehicle.name
            ('setup', 'vehicle')
        """
        vehicle = dataclasses.replace(self.vehicle, name="vehicle")
        return dataclasses.replace(self, vehicle=vehicle, name="setup")

    def astype(self, dtype) -> Setup:
        """The same setup with every float leaf cast to ``dtype`` (e.g. ``jnp.float32``)."""
        return jax.tree_util.tree_map(
            lambda x: jnp.asarray(x, dtype) if eqx.is_inexact_array(x) else x, self
        )
