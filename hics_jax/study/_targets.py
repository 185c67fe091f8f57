"""Like-for-like cars: HIS and passive setups derived from modes and design targets.

The paper's two cars are two different tunes (docs/parameters.md, "Like-for-like setups"):
at the wheels the HIS has 2.5× the bounce and about 30× the pitch stiffness of the passive
car. A comparison of architectures needs cars that differ only in architecture. Three
built-ins are derived here, each by a function, never by hand:

- ``bs19-his-matched`` (:func:`his_matched`): an HIS whose linearised bounce, pitch and roll
  body modes have the passive car's undamped frequencies and damping ratios. The six unit
  rates ``k_b k_p k_r c_b c_p c_r`` solve those six equations; the warp unit (free, ``k_w =
  0``), the area ratios and the motion ratios stay the paper's, so only the warp decoupling
  and the interconnection differ from the passive car.
- ``bs19-his-targets`` (:func:`his_targets`): an HIS at the paper's stated design targets
  (§3.1): roll gradient 0.5 deg/g, pitch gradient 0.75 deg/g, bounce mode at 2 Hz; its unit
  dampings are Eq. (30) applied per mode at :data:`ZETA_TARGET`, with the unit's stiffness
  and the body's modal mass referred to the unit.
- ``bs19-passive-targets`` (:func:`passive_targets`): the passive car held to the same
  targets as far as its architecture allows: springs (the paper's front/rear ratio) for a
  2 Hz bounce mode, ARBs (the paper's front/rear ratio) for 0.5 deg/g; the pitch gradient
  then follows from the springs and is reported, not met (a passive car without anti-pitch
  geometry cannot hold 0.75 deg/g and a 2 Hz bounce at once); the wheel dampings are
  Eq. (30) per corner at :data:`ZETA_TARGET`, the paper's own rule for its passive car.

``write_builtins`` regenerates the three TOML files (``hics targets --write``).
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _registry as registry
from .._config import config_dir, damping_from_ratio, load_setup
from .._constants import GRAVITY
from .._errors import InputError
from .._io import atomic_write_text
from .._setup import Setup
from .._xla import jit
from ..models import build_model, generalized_loads, modes, static_equilibrium
from ..optimize import RAD2DEG, roll_gradient

BODY_MODES = ("bounce", "pitch", "roll")
ROLL_TARGET = 0.5  # deg/g, paper §3.1
PITCH_TARGET = 0.75  # deg/g, paper §3.1
BOUNCE_TARGET_HZ = 2.0  # the paper's 1-DOF reference, §3.1


def _passive_front_ratio() -> float:
    """The damping ratio of the paper's passive front corner by Eq. (30): ``c_f`` over
    ``2 sqrt(k_f m)`` with the N/m spring reading and the sprung corner mass (0.635)."""
    s = load_setup("bs19-passive")
    v, p = s.vehicle, s.suspension
    m_corner = float(v.m) * float(v.sprung_front_share) / 2
    return float(p.c_f) / damping_from_ratio(1.0, float(p.k_f), m_corner)


# One ratio for every body mode of the target cars: the paper's own passive front ratio,
# derived (not chosen), which is also the ratio its HIS roll damping implies (docs).
ZETA_TARGET = round(_passive_front_ratio(), 4)
HIS_SOLVED = ("k_b", "k_p", "k_r", "c_b", "c_p", "c_r")
TOLERANCE = 1e-6  # relative residual the solves reach (far inside the 1% asked)


def pitch_gradient(setup: Setup) -> Float[Array, ""]:
    """Body pitch angle per g of steady longitudinal acceleration, deg/g (linear model).

    The counterpart of :func:`~hics_jax.optimize._constraints.roll_gradient`: the static
    equilibrium ``K q = Q`` under the loads of a steady 1 g (Eqs. 3, 6, 9), tyres included.

    Example:
        >>> import hics_jax
        >>> round(float(pitch_gradient(hics_jax.load_setup("bs19-passive"))), 2)
        3.14
    """
    model = build_model(setup)
    dt = model.K.dtype
    loads = generalized_loads(setup.vehicle, jnp.zeros((), dt), jnp.zeros((), dt),
                              jnp.asarray(GRAVITY, dt))
    q = static_equilibrium(model, jnp.zeros(4, dt), loads)
    return jnp.abs(q[2]) * RAD2DEG


def _gradients_eager(setup: Setup) -> tuple[Array, Array]:
    return roll_gradient(setup), pitch_gradient(setup)


# Compiled once per setup structure: the solves evaluate both gradients hundreds of times.
_gradients = jit(_gradients_eager)


def gradients(setup: Setup) -> tuple[float, float]:
    """``(roll, pitch)`` gradients, deg/g (:func:`roll_gradient`, :func:`pitch_gradient`).

    Example:
        >>> import hics_jax
        >>> [round(g, 2) for g in gradients(hics_jax.load_setup("bs19-passive"))]
        [0.6, 3.14]
    """
    r, p = _gradients(setup)
    return float(r), float(p)


def body_modes(setup: Setup) -> dict[str, tuple[float, float]]:
    """``{mode: (undamped frequency Hz, damping ratio)}`` of the bounce, pitch, roll modes.

    Example:
        >>> import hics_jax
        >>> m = body_modes(hics_jax.load_setup("bs19-passive"))
        >>> sorted(m), round(m["bounce"][0], 2)
        (['bounce', 'pitch', 'roll'], 1.85)
    """
    out = {}
    for m in modes(setup):
        if m.label in BODY_MODES and m.label not in out:
            out[m.label] = (m.frequency_hz, m.damping_ratio)
    return out


def design_summary(setup: Setup) -> dict[str, float]:
    """The quantities the like-for-like setups are held to, in one flat dict.

    Example:
        >>> import hics_jax
        >>> d = design_summary(hics_jax.load_setup("bs19-his"))
        >>> round(d["roll_gradient_deg_per_g"], 2), round(d["pitch_gradient_deg_per_g"], 2)
        (1.31, 0.35)
    """
    out = {}
    for k, (f, z) in body_modes(setup).items():
        out[f"{k}_hz"], out[f"{k}_zeta"] = f, z
    out["roll_gradient_deg_per_g"], out["pitch_gradient_deg_per_g"] = gradients(setup)
    return out


def _with(setup: Setup, values: dict[str, float], name: str) -> Setup:
    import dataclasses

    for n, v in values.items():
        setup = registry.set_value(setup, n, jnp.asarray(float(v)))
    return dataclasses.replace(setup, name=name)


def _solve(residual, x0: np.ndarray, what: str) -> np.ndarray:
    """Solve ``residual(exp(y)) = 0`` in log space (positive rates, relative steps)."""
    from scipy.optimize import least_squares

    sol = least_squares(lambda y: residual(np.exp(y)), np.log(x0), xtol=1e-14, ftol=1e-14,
                        gtol=1e-14, x_scale=1.0, diff_step=1e-7)
    if not np.all(np.abs(sol.fun) < TOLERANCE):
        raise InputError(f"{what}: the solve stopped at relative residuals "
                         f"{np.round(sol.fun, 6).tolist()}, not within {TOLERANCE:g}")
    return np.exp(sol.x)


def _mode_residual(setup: Setup, target: dict[str, tuple[float, float]],
                   which: tuple[str, ...], fields: tuple[int, ...]) -> np.ndarray:
    got = body_modes(setup)
    out = []
    for k in which:
        for f in fields:
            # A mode that lost its label mid-solve is far from the target.
            out.append(got[k][f] / target[k][f] - 1.0 if k in got else 10.0)
    return np.array(out)


def _wheel_equivalent(passive: Setup, his: Setup) -> np.ndarray:
    """A start for the matched solve: unit rates that give the passive car's wheel-pattern
    stiffness and damping (bounce, pitch, roll), ignoring the body's front/rear asymmetry."""
    p, v = passive.suspension, passive.vehicle
    mr2 = float(his.suspension.mr_f) ** 2
    k_wheels = 2 * (float(p.k_f) + float(p.k_r))
    k_roll = k_wheels + float(p.arb_f) / float(v.b1) ** 2 + float(p.arb_r) / float(v.b2) ** 2
    c_wheels = 2 * (float(p.c_f) + float(p.c_r))
    return mr2 * np.array([k_wheels, k_wheels, k_roll, c_wheels, c_wheels, c_wheels])


WARP_SOLVED = ("c_w",)


def _wheel_part(shape) -> np.ndarray:
    return np.real(np.asarray(shape, complex))[3:]


def _shape_mac(a: np.ndarray, b: np.ndarray, weight: np.ndarray | None = None) -> float:
    """Modal assurance criterion of two real shapes, ``weight``-weighted (mass: the MAC of
    kinetic energies), 1 for the same shape and 0 for orthogonal ones."""
    w = np.ones_like(a) if weight is None else weight
    return float((a @ (w * b)) ** 2 / ((a @ (w * a)) * (b @ (w * b))))


def wheel_mode_targets(passive: Setup, his: Setup) -> dict[str, dict[str, float]]:
    """Each HIS wheel mode's damping ratio against the passive car's, mode by mode.

    A HIS wheel mode rarely has one passive counterpart: the warp mode (front and rear wheels
    in anti-phase, diagonally) is half front tramp and half rear tramp. So its target is the
    passive wheel modes' damping ratios weighted by the MAC of the wheel shapes (the
    wheels' part of each mode): ``ζ* = Σ MAC_j ζ_j / Σ MAC_j``.

    Returns:
        ``{label: {"zeta", "target_zeta", "rel_diff", "frequency_hz"}}``.

    Example:
        >>> import hics_jax
        >>> t = wheel_mode_targets(hics_jax.load_setup("bs19-passive"),
        ...                        hics_jax.load_setup("bs19-his-matched"))
        >>> abs(t["wheel_warp"]["rel_diff"]) < 0.01  # c_w matches it (his_matched)
        True
    """
    pw = [(_wheel_part(m.shape), m.damping_ratio) for m in modes(passive)
          if m.label.startswith("wheel")]
    out = {}
    for m in modes(his):
        if not m.label.startswith("wheel") or m.label in out:
            continue
        w = _wheel_part(m.shape)
        macs = np.array([_shape_mac(w, x) for x, _ in pw])
        target = float(macs @ np.array([z for _, z in pw]) / macs.sum())
        out[m.label] = {"zeta": m.damping_ratio, "target_zeta": target,
                        "rel_diff": m.damping_ratio / target - 1, "frequency_hz":
                        m.frequency_hz}
    return out


def body_mode_mac(a: Setup, b: Setup) -> dict[str, float]:
    """The mass-weighted MAC of each body mode's shape (all seven coordinates) between two
    cars on one vehicle: 1 when ``b`` moves as ``a`` does in that mode.

    Example:
        >>> import hics_jax
        >>> p = hics_jax.load_setup("bs19-passive")
        >>> body_mode_mac(p, p)
        {'pitch': 1.0, 'bounce': 1.0, 'roll': 1.0}
    """
    mass = np.asarray(build_model(a).mass, float)
    sa = {m.label: np.real(np.asarray(m.shape, complex)) for m in reversed(modes(a))}
    sb = {m.label: np.real(np.asarray(m.shape, complex)) for m in reversed(modes(b))}
    return {k: round(_shape_mac(sa[k], sb[k], mass), 12) for k in
            [m.label for m in modes(a) if m.label in BODY_MODES] if k in sb}


def like_for_like(passive: Setup, his: Setup) -> dict:
    """What a HIS matched to a passive car matches, and by how much it misses the rest: the
    body modes (frequency, ζ), the body mode shapes' mass-weighted MAC, the wheel modes' ζ
    (:func:`wheel_mode_targets`) and the static gradients.

    Example:
        >>> import hics_jax
        >>> r = like_for_like(hics_jax.load_setup("bs19-passive"),
        ...                   hics_jax.load_setup("bs19-his-matched"))
        >>> sorted(r)
        ['body_modes', 'gradients', 'mode_shape_mac', 'wheel_modes']
    """
    a, b = body_modes(passive), body_modes(his)
    ga, gb = gradients(passive), gradients(his)
    return {
        "body_modes": {k: {"passive": list(a[k]), "his": list(b[k]),
                           "rel_diff": [b[k][i] / a[k][i] - 1 for i in (0, 1)]}
                       for k in a if k in b},
        "mode_shape_mac": body_mode_mac(passive, his),
        "wheel_modes": wheel_mode_targets(passive, his),
        "gradients": {"roll_deg_per_g": {"passive": ga[0], "his": gb[0]},
                      "pitch_deg_per_g": {"passive": ga[1], "his": gb[1]}},
    }


def _warp_residual(passive_wheels: list, setup: Setup) -> float:
    for m in modes(setup):
        if m.label == "wheel_warp":
            w = _wheel_part(m.shape)
            macs = np.array([_shape_mac(w, x) for x, _ in passive_wheels])
            target = macs @ np.array([z for _, z in passive_wheels]) / macs.sum()
            return m.damping_ratio / target - 1.0
    return 10.0  # the warp mode lost its label mid-solve: far from the target


def his_matched(passive: Setup | None = None, his: Setup | None = None, *,
                name: str = "bs19-his-matched", warp: bool = True) -> Setup:
    """The HIS whose bounce, pitch and roll modes are the passive car's (frequency and ζ),
    and whose warp wheel mode has the passive wheel modes' ζ.

    Seven rates solve seven equations together: ``k_b k_p k_r c_b c_p`` for the body modes'
    frequencies and the bounce and pitch ζ, ``c_w`` for the warp mode's damping ratio
    against its MAC-weighted passive counterpart (:func:`wheel_mode_targets`; the warp mode
    is half front, half rear tramp), and ``c_r`` for the roll pair: the one roll damper sets
    both the body roll mode's ζ and the wheels' roll mode's, which cannot both match, so
    their relative misses are made equal and opposite (about ±10% on BS19).
    Without the warp damper the paper's ``c_w`` = 500 N s/m leaves the warp mode at ζ 0.016
    against the passive car's 0.23-0.31 in tramp. ``warp=False`` keeps the HIS's ``c_w``.

    Args:
        passive: the car to match (default ``bs19-passive``).
        his: the HIS whose warp stiffness, area ratios, motion ratios, dampers' shapes and
            tyres are kept (default ``bs19-his``).

    Example:
        >>> import hics_jax
        >>> p, h = hics_jax.load_setup("bs19-passive"), his_matched()
        >>> a, b = body_modes(p), body_modes(h)  # the built-in bs19-his-matched is h
        >>> all(abs(b[k][0] / a[k][0] - 1) < 1e-6 for k in a)  # frequencies
        True
        >>> [round(b[k][1] / a[k][1] - 1, 3) + 0.0 for k in ("bounce", "pitch", "roll")]  # ζ
        [0.0, 0.0, -0.098]
    """
    passive = load_setup("bs19-passive") if passive is None else passive
    his = load_setup("bs19-his") if his is None else his
    target = body_modes(passive)
    pw = [(_wheel_part(m.shape), m.damping_ratio) for m in modes(passive)
          if m.label.startswith("wheel")]
    names = HIS_SOLVED + (WARP_SOLVED if warp else ())

    def residual(x):
        s = _with(his, dict(zip(names, x, strict=True)), name)
        r = _mode_residual(s, target, BODY_MODES, (0, 1))
        if not warp:
            return r
        # c_r damps the body roll mode (on the tyres) and the wheels' roll mode at once and
        # cannot give both the passive car's ratio: split the miss evenly, in log.
        wr = wheel_mode_targets(passive, s).get("wheel_roll")
        if wr is not None and r[5] > -1:
            r[5] = math.log1p(r[5]) + math.log1p(wr["rel_diff"])
        return np.append(r, _warp_residual(pw, s))

    x0 = _wheel_equivalent(passive, his)
    if warp:  # start from the front tramp's ζ on the wheels' own mass and the tyres
        m_w, k_t = float(passive.vehicle.m_f), float(passive.vehicle.k_tf)
        x0 = np.append(x0, float(his.suspension.mr_f) ** 2 * 4 *
                       damping_from_ratio(0.27, k_t, m_w))
    x = _solve(residual, x0, name)
    return _with(his, dict(zip(names, x, strict=True)), name)


def warp_matched(passive: Setup, his: Setup) -> Setup:
    """The HIS with only its warp damper ``c_w`` solved, so that its warp wheel mode has the
    passive car's MAC-weighted wheel-mode ζ (:func:`wheel_mode_targets`); every other rate
    is kept (``hics sensitivity``'s ``warp_damping = matched`` on any HIS).

    Example:
        >>> import hics_jax
        >>> p, h = hics_jax.load_setup("bs19-passive"), hics_jax.load_setup("bs19-his")
        >>> t = wheel_mode_targets(p, warp_matched(p, h))["wheel_warp"]
        >>> abs(t["rel_diff"]) < 1e-6
        True
    """
    pw = [(_wheel_part(m.shape), m.damping_ratio) for m in modes(passive)
          if m.label.startswith("wheel")]

    def residual(x):
        return np.array([_warp_residual(pw, _with(his, {"c_w": x[0]}, his.name))])

    m_w, k_t = float(passive.vehicle.m_f), float(passive.vehicle.k_tf)
    x0 = float(his.suspension.mr_f) ** 2 * 4 * damping_from_ratio(0.27, k_t, m_w)
    c_w = _solve(residual, np.array([x0]), f"{his.name} warp damping")
    return _with(his, {"c_w": c_w[0]}, his.name)


# Body coordinate (x, phi, theta) of each HIS unit's own mode, and the unit's index.
_UNIT_OF_MODE = {"bounce": (0, 0), "roll": (1, 2), "pitch": (2, 1)}


def unit_modal_mass(setup: Setup, mode: str) -> float:
    """The body's modal mass of a bounce, roll or pitch mode, referred to its HIS unit.

    The body moving in its own coordinate (wheels held) strokes unit ``j`` by ``∂u_j/∂q``;
    the mass (or inertia) seen at the unit is ``M_q / (∂u_j/∂q)²``: ``m MR²`` in bounce.

    Example:
        >>> import hics_jax
        >>> round(unit_modal_mass(hics_jax.load_setup("bs19-his"), "bounce"), 6)  # 228 × 2²
        912.0
    """
    model = build_model(setup)
    q, j = _UNIT_OF_MODE[mode]
    du = float(np.asarray(model.PD)[j, q])
    return float(np.asarray(model.mass)[q]) / du**2


def eq30_unit_dampings(setup: Setup, zeta: float = ZETA_TARGET) -> dict[str, float]:
    """Eq. (30) per mode: ``c_j = ζ 2 sqrt(k_j m_j)`` with the unit's stiffness ``k_j`` and
    the body's modal mass referred to the unit (:func:`unit_modal_mass`).

    This is the damping ratio of each suspension mode on rigid tyres; with the tyres'
    compliance the linearised body mode is damped less (the roll mode most: at 0.5 deg/g the
    suspension is stiffer than the tyres in roll, and no unit damper reaches ζ there).

    Example:
        >>> import hics_jax
        >>> c = eq30_unit_dampings(hics_jax.load_setup("bs19-his"), 0.5)
        >>> round(c["c_b"], 1) == round(0.5 * 2 * (324000.0 * 912.0) ** 0.5, 1)
        True
    """
    out = {}
    for mode, unit in (("bounce", "b"), ("pitch", "p"), ("roll", "r")):
        k = float(registry.get_value(setup, f"k_{unit}"))
        out[f"c_{unit}"] = damping_from_ratio(zeta, k, unit_modal_mass(setup, mode))
    return out


def his_targets(his: Setup | None = None) -> Setup:
    """The HIS at the paper's design targets, its unit dampings from Eq. (30) per mode.

    Stiffnesses first (``k_r`` for 0.5 deg/g, ``k_p`` for 0.75 deg/g, ``k_b`` for a 2 Hz
    bounce mode, solved together since the modes couple through the body's front/rear
    asymmetry), then the three unit dampings by :func:`eq30_unit_dampings` at
    :data:`ZETA_TARGET`.

    Example:
        The built-in ``bs19-his-targets`` is this function's result (``tests/test_targets.py``
        derives it again and compares):

        >>> import hics_jax
        >>> t = design_summary(hics_jax.load_setup("bs19-his-targets"))
        >>> round(t["roll_gradient_deg_per_g"], 4), round(t["pitch_gradient_deg_per_g"], 4)
        (0.5, 0.75)
        >>> round(t["bounce_hz"], 4)
        2.0
    """
    his = load_setup("bs19-his") if his is None else his
    name = "bs19-his-targets"

    def k_residual(x):
        s = _with(his, dict(zip(("k_b", "k_p", "k_r"), x, strict=True)), name)
        f = body_modes(s).get("bounce", (0.0, 0.0))[0]
        roll, pitch = gradients(s)
        return np.array([roll / ROLL_TARGET - 1, pitch / PITCH_TARGET - 1,
                         f / BOUNCE_TARGET_HZ - 1 if f else 10.0])

    h = his.suspension
    k = _solve(k_residual, np.array([float(h.k_b), float(h.k_p), float(h.k_r)]), name)
    stiff = _with(his, dict(zip(("k_b", "k_p", "k_r"), k, strict=True)), name)
    return _with(stiff, eq30_unit_dampings(stiff), name)


def passive_targets(passive: Setup | None = None) -> Setup:
    """The passive car at the targets its architecture can meet (bounce 2 Hz, roll 0.5 deg/g).

    Springs keep the paper's front/rear ratio and ARBs theirs; the pitch gradient follows
    and is reported by :func:`design_summary`. The wheel dampings follow Eq. (30) per
    corner, as the paper's own passive dampings do: ``c = ζ 2 sqrt(k m_corner)`` with the
    wheel rate, the sprung corner mass and :data:`ZETA_TARGET`.

    Example:
        The built-in ``bs19-passive-targets`` is this function's result:

        >>> import hics_jax
        >>> t = design_summary(hics_jax.load_setup("bs19-passive-targets"))
        >>> round(t["bounce_hz"], 4), round(t["roll_gradient_deg_per_g"], 4)
        (2.0, 0.5)
        >>> t["pitch_gradient_deg_per_g"] > 0.75  # missed: springs alone cannot hold it
        True
    """
    passive = load_setup("bs19-passive") if passive is None else passive
    name = "bs19-passive-targets"
    p = passive.suspension
    base = np.array([float(p.k_f), float(p.k_r), float(p.arb_f), float(p.arb_r)])

    def k_residual(x):
        sk, sa = x
        s = _with(passive, dict(zip(("k_f", "k_r", "arb_f", "arb_r"),
                                    base * [sk, sk, sa, sa], strict=True)), name)
        f = body_modes(s).get("bounce", (0.0, 0.0))[0]
        return np.array([f / BOUNCE_TARGET_HZ - 1 if f else 10.0,
                         gradients(s)[0] / ROLL_TARGET - 1])

    sk, sa = _solve(k_residual, np.array([1.0, 1.0]), name)
    stiff = _with(passive, dict(zip(("k_f", "k_r", "arb_f", "arb_r"),
                                    base * [sk, sk, sa, sa], strict=True)), name)
    v = passive.vehicle
    share = float(v.sprung_front_share)
    m_corner = {"f": float(v.m) * share / 2, "r": float(v.m) * (1 - share) / 2}
    c = {f"c_{a}": damping_from_ratio(ZETA_TARGET, float(registry.get_value(stiff, f"k_{a}")),
                                      m_corner[a]) for a in "fr"}
    return _with(stiff, c, name)


# --- a car that could be built: fs-realistic-passive and fs-realistic-his -------------------
#
# BS19's masses, inertias, wheelbase, tracks, CG and roll-centre heights, tyres and aero,
# with a suspension laid out by FS design rules (docs/parameters.md, "A car that could be
# built"), not by the paper's tables.
REALISTIC_RIDE_HZ = {"f": 3.0, "r": 3.3}  # corner ride frequencies: FS 3-5 Hz; rear +10%
REALISTIC_MR = 1.0  # wheel travel per damper (cylinder) travel
STOP_GAP = 0.025  # m of free bump and droop travel from the static ride height
STOP_RAMP = 0.005  # m: the stop's progressive length, so travel ends near 30 mm
# The stop's asymptotic rate at the wheel: 10x the stiffer (rear) wheel rate, so that at
# one ramp of compression (F = rate ramp / 2) a stop carries 900 N more, about the whole
# downforce of 25 m/s on one wheel or a 1.6 g stop's load transfer; tests/test_targets.py
# checks that no wheel passes its stops by more than the ramp on the fs-paper lap.
STOP_RATE_PER_WHEEL_RATE = 10.0
REALISTIC_VEHICLE = "fs-realistic"


def ride_to_wheel_rate(f_hz: float, m_corner: float, k_tyre: float) -> float:
    """The wheel rate whose series combination with the tyre gives a ride frequency.

    Ride rate ``k_ride = (2π f)² m`` (the corner on spring and tyre in series); the wheel
    rate ``k = k_ride k_t / (k_t - k_ride)`` (Milliken & Milliken, *Race Car Vehicle
    Dynamics*, 1995, §16.2).

    Example:
        >>> round(ride_to_wheel_rate(3.0, 54.72, 85000.0))
        25208
    """
    k_ride = (2 * math.pi * f_hz) ** 2 * m_corner
    if not k_ride < k_tyre:
        raise InputError(f"ride frequency {f_hz} Hz: needs a ride rate {k_ride:.0f} N/m "
                         f"above the tyre's {k_tyre:.0f} N/m")
    return k_ride * k_tyre / (k_tyre - k_ride)


def realistic_stops(k_wheel_max: float):
    """Symmetric bump and droop stops, ``STOP_GAP`` free travel each way (see above)."""
    from .._setup import TravelStops

    rate = STOP_RATE_PER_WHEEL_RATE * k_wheel_max
    return TravelStops.symmetric(gap_bump=STOP_GAP, rate_bump=rate, gap_droop=STOP_GAP,
                                 rate_droop=rate, ramp=STOP_RAMP)


def realistic_passive(passive: Setup | None = None) -> Setup:
    """``fs-realistic-passive``: BS19 with an FS suspension by design rules.

    - Springs: wheel rates for corner ride frequencies of 3.0 Hz front and 3.3 Hz rear
      (:func:`ride_to_wheel_rate`, the sprung corner masses, the tyres in series);
    - motion ratio 1 (the dampers' rates are at the wheel);
    - ARBs (the paper's front/rear ratio) for a roll gradient of 0.5 deg/g, and the pitch
      centre's height (anti-dive and anti-squat geometry, the sprung CG to pitch-axis
      distance ``dz_pitch``) for 0.75 deg/g, solved together (the paper's targets, §3.1);
    - dampers by Eq. (30) per corner at :data:`ZETA_TARGET`, as the paper's passive car;
    - stops at ±25 mm with a 5 mm ramp (:func:`realistic_stops`).

    Example:
        >>> import hics_jax
        >>> s = hics_jax.load_setup("fs-realistic-passive")
        >>> [round(g, 3) for g in gradients(s)], float(s.vehicle.h_pc) > 0
        ([0.5, 0.75], True)
    """
    import dataclasses

    passive = load_setup("bs19-passive") if passive is None else passive
    name = "fs-realistic-passive"
    v = passive.vehicle
    share = float(v.sprung_front_share)
    m_corner = {"f": float(v.m) * share / 2, "r": float(v.m) * (1 - share) / 2}
    k_t = {"f": float(v.k_tf), "r": float(v.k_tr)}
    k = {a: ride_to_wheel_rate(REALISTIC_RIDE_HZ[a], m_corner[a], k_t[a]) for a in "fr"}
    base = _with(passive, {"k_f": k["f"], "k_r": k["r"], "mr_f": REALISTIC_MR,
                           "mr_r": REALISTIC_MR}, name)
    arb = np.array([float(base.suspension.arb_f), float(base.suspension.arb_r)])

    def build(x):
        sa, dz = x
        s = _with(base, {"arb_f": arb[0] * sa, "arb_r": arb[1] * sa}, name)
        veh = dataclasses.replace(s.vehicle, dz_pitch=np.asarray(dz, np.float64),
                                  name="FS realistic")
        return dataclasses.replace(s, vehicle=veh)

    def residual(x):
        roll, pitch = gradients(build(x))
        return np.array([roll / ROLL_TARGET - 1, pitch / PITCH_TARGET - 1])

    stiff = build(_solve(residual, np.array([1.0, float(v.dz_pitch) * 0.7]), name))
    c = {f"c_{a}": damping_from_ratio(ZETA_TARGET, k[a], m_corner[a]) for a in "fr"}
    out = _with(stiff, c, name)
    return dataclasses.replace(out, stops=realistic_stops(max(k.values())))


def realistic_his(passive: Setup | None = None, his: Setup | None = None) -> Setup:
    """``fs-realistic-his``: the HIS matched to ``fs-realistic-passive`` in all its modes.

    The paper's HIS layout (warp free, area ratios 1) on the realistic vehicle at motion
    ratio 1 with the same stops, its seven unit rates from :func:`his_matched`: the body
    modes, the warp mode's damping and the roll pair.

    Example:
        >>> import hics_jax
        >>> s = hics_jax.load_setup("fs-realistic-his")
        >>> float(s.suspension.k_w), float(s.suspension.mr_f)
        (0.0, 1.0)
    """
    import dataclasses

    passive = realistic_passive() if passive is None else passive
    his = load_setup("bs19-his") if his is None else his
    his = _with(his, {"mr_f": REALISTIC_MR, "mr_r": REALISTIC_MR}, "fs-realistic-his")
    his = dataclasses.replace(his, vehicle=passive.vehicle, stops=passive.stops)
    return his_matched(passive, his, name="fs-realistic-his")


def realistic_vehicle_toml(passive: Setup | None = None) -> str:
    """``configs/vehicles/fs-realistic.toml``: BS19's file with the derived pitch axis."""
    import re

    passive = realistic_passive() if passive is None else passive
    text = (config_dir() / "vehicles" / "bs19.toml").read_text()
    dz = float(passive.vehicle.dz_pitch)
    h_pc = float(passive.vehicle.h_pc)
    text, n = re.subn(r'(?m)^dz_pitch = .*$',
                      f'dz_pitch = "{dz!r} m"  # derived: 0.75 deg/g; pitch centre '
                      f'{1e3 * h_pc:.1f} mm above ground', text)
    text, m = re.subn(r'(?m)^name = .*$', 'name = "FS realistic"', text)
    if n != 1 or m != 1:
        raise InputError("vehicles/bs19.toml: no single dz_pitch or name line to derive from")
    head = ("# BS19's masses, geometry, tyres and aero with the pitch axis of a buildable FS\n"
            "# car (docs/parameters.md, \"A car that could be built\"). Derived by\n"
            "# hics_jax.study._targets (hics targets --write). Do not edit by hand.\n")
    return head + "\n".join(ln for ln in text.splitlines()
                            if not ln.startswith("# BlueStreamline") and
                            not ln.startswith("# docs/parameters.md says")) + "\n"


DERIVED = {
    "bs19-his-matched": ("bs19-his", his_matched, HIS_SOLVED + WARP_SOLVED,
                         "bs19-his with the passive car's bounce, pitch and roll modes "
                         "(frequency and damping ratio) and its wheel modes' damping "
                         "through the warp unit (c_w)"),
    "bs19-his-targets": ("bs19-his", his_targets, HIS_SOLVED,
                         "bs19-his at the paper's targets: roll 0.5 deg/g, pitch 0.75 deg/g, "
                         "bounce 2 Hz, unit dampings by Eq. (30) per mode at zeta = "
                         f"{ZETA_TARGET}"),
    "bs19-passive-targets": ("bs19-passive", passive_targets,
                             ("k_f", "k_r", "c_f", "c_r", "arb_f", "arb_r"),
                             "bs19-passive at bounce 2 Hz and roll 0.5 deg/g (pitch follows), "
                             f"dampings by Eq. (30) per corner at zeta = {ZETA_TARGET}"),
    "fs-realistic-passive": ("bs19-passive", realistic_passive,
                             ("k_f", "k_r", "c_f", "c_r", "arb_f", "arb_r", "mr_f", "mr_r"),
                             "A buildable FS car: BS19's masses and geometry, ride 3.0/3.3 "
                             "Hz, motion ratio 1, roll 0.5 deg/g and pitch 0.75 deg/g (the "
                             "pitch centre above ground), Eq. (30) dampers, +-25 mm stops"),
    "fs-realistic-his": ("bs19-his", realistic_his, HIS_SOLVED + WARP_SOLVED + ("mr_f", "mr_r"),
                         "The HIS matched to fs-realistic-passive in its body modes and its "
                         "wheel modes' damping, on the same vehicle and stops"),
}
REALISTIC = ("fs-realistic-passive", "fs-realistic-his")


def derived_toml(name: str) -> str:
    """The TOML text of one derived built-in: ``extends`` its base, with the solved rates.

    Example:
        >>> text = derived_toml("bs19-his-matched")
        >>> [ln for ln in text.splitlines() if ln.startswith(("name", "extends"))]
        ['name = "bs19-his-matched"', 'extends = "bs19-his"']
    """
    if name not in DERIVED:
        raise InputError(f"derived setup {name!r}: unknown (allowed: {', '.join(DERIVED)})")
    base, fn, keys, what = DERIVED[name]
    setup = fn()
    model = setup.model
    lines = [f"# {t}" for t in textwrap.wrap(what + ".", 90)]
    lines += ["# Derived by hics_jax.study._targets; regenerate with `hics targets --write`",
              "# (docs/parameters.md, \"Like-for-like setups\"). Do not edit by hand.",
              "",
              f'name = "{name}"', f'extends = "{base}"']
    if name in REALISTIC:
        lines.append(f'vehicle = "vehicles/{REALISTIC_VEHICLE}.toml"')
    lines += ["", f"[{model}]"]
    for k in keys:
        p = registry.lookup(k, model)[model]
        x = float(p.get(setup))
        lines.append(f'{p.toml_key} = "{x!r} {p.unit}"' if p.unit else f"{p.toml_key} = {x!r}")
    if setup.stops is not None:
        st = setup.stops
        lines += ["", "[stops]  # at the wheel station, from the static ride height"]
        for k in ("gap_bump", "rate_bump", "gap_droop", "rate_droop"):
            for ax in "fr":
                unit = "m" if k.startswith("gap") else "N/m"
                lines.append(f'{k}_{ax} = "{float(getattr(st, f"{k}_{ax}"))!r} {unit}"')
        lines.append(f'ramp = "{float(st.ramp)!r} m"')
    d = design_summary(setup)
    lines += ["", "# Linearised result (hics modes):"]
    lines += [f"#   {k} = {v:.6g}" for k, v in d.items()]
    return "\n".join(lines) + "\n"


def write_builtins(folder: str | Path | None = None) -> list[Path]:
    """Write the derived built-ins' TOML files and the realistic vehicle file (default: the
    package's configs folder)."""
    folder = config_dir() if folder is None else Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    vehicle = folder / "vehicles" / f"{REALISTIC_VEHICLE}.toml"
    vehicle.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(vehicle, realistic_vehicle_toml())
    out.append(vehicle)
    for name in DERIVED:
        path = folder / f"{name}.toml"
        atomic_write_text(path, derived_toml(name))
        out.append(path)
    return out


def stiffness_reading_table() -> list[dict]:
    """Eq. (30) against the paper's HIS dampings under both readings of its stiffness unit.

    For each unit: the damping ratio ``c / (2 sqrt(k m))`` with ``m`` the sprung mass (the
    paper's "sprung mass acting on the damper"), reading Table A3's ``k`` as N/m and as
    N/mm. Only ``c_r`` lands on the passive car's ratio, and only under N/mm.

    Example:
        >>> rows = {r["unit"]: r for r in stiffness_reading_table()}
        >>> round(rows["roll"]["zeta_n_per_mm"], 3), round(rows["roll"]["zeta_n_per_m"], 2)
        (0.628, 19.86)
    """
    s = load_setup("bs19-his")
    m = float(s.vehicle.m)
    rows = []
    for unit, k_name, c_name in (("bounce", "k_b", "c_b"), ("pitch", "k_p", "c_p"),
                                 ("roll", "k_r", "c_r")):
        k = float(registry.get_value(s, k_name))
        c = float(registry.get_value(s, c_name))
        rows.append({"unit": unit, "k_table": k, "c": c,
                     "zeta_n_per_m": c / damping_from_ratio(1.0, k, m),
                     "zeta_n_per_mm": c / damping_from_ratio(1.0, 1e3 * k, m),
                     "eq30_c_n_per_mm_at_zeta_target":
                         damping_from_ratio(ZETA_TARGET, 1e3 * k, m)})
    return rows


def his_reading(setup: Setup, reading: str) -> Setup:
    """The HIS with Table A3's stiffnesses read as ``"N/m"`` (as shipped) or ``"N/mm"``.

    Under ``"N/mm"`` the unit stiffnesses are 1000× and every unit damping √1000×, so that
    each unit keeps its Eq. (30) damping ratio (the dampings that follow from the reading).

    Example:
        >>> import hics_jax
        >>> s = his_reading(hics_jax.load_setup("bs19-his"), "N/mm")
        >>> float(s.suspension.k_b), round(float(s.suspension.damper_r.rate) / 459740.0, 3)
        (324000000.0, 31.623)
    """
    if reading == "N/m":
        return setup
    if reading != "N/mm":
        raise InputError(f"reading: expected 'N/m' or 'N/mm', got {reading!r}")
    vals = {}
    for u in "bprw":
        vals[f"k_{u}"] = 1e3 * float(registry.get_value(setup, f"k_{u}"))
        vals[f"c_{u}"] = math.sqrt(1e3) * float(registry.get_value(setup, f"c_{u}"))
    return _with(setup, vals, setup.name)


__all__ = [
    "BODY_MODES",
    "DERIVED",
    "ZETA_TARGET",
    "body_mode_mac",
    "body_modes",
    "derived_toml",
    "design_summary",
    "eq30_unit_dampings",
    "his_matched",
    "his_reading",
    "his_targets",
    "like_for_like",
    "passive_targets",
    "pitch_gradient",
    "realistic_his",
    "realistic_passive",
    "stiffness_reading_table",
    "unit_modal_mass",
    "warp_matched",
    "wheel_mode_targets",
    "write_builtins",
]
