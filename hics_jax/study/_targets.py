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
from ..optimize._constraints import RAD2DEG, roll_gradient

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


def his_matched(passive: Setup | None = None, his: Setup | None = None) -> Setup:
    """The HIS whose bounce, pitch and roll modes are the passive car's (frequency and ζ).

    Args:
        passive: the car to match (default ``bs19-passive``).
        his: the HIS whose warp unit, area ratios, motion ratios, dampers' shapes and tyres
            are kept (default ``bs19-his``).

    Example:
        >>> import hics_jax
        >>> p, h = hics_jax.load_setup("bs19-passive"), his_matched()
        >>> a, b = body_modes(p), body_modes(h)  # the built-in bs19-his-matched is h
        >>> all(abs(b[k][i] / a[k][i] - 1) < 0.01 for k in a for i in (0, 1))
        True
    """
    passive = load_setup("bs19-passive") if passive is None else passive
    his = load_setup("bs19-his") if his is None else his
    target = body_modes(passive)

    def residual(x):
        s = _with(his, dict(zip(HIS_SOLVED, x, strict=True)), "bs19-his-matched")
        return _mode_residual(s, target, BODY_MODES, (0, 1))

    x = _solve(residual, _wheel_equivalent(passive, his), "bs19-his-matched")
    return _with(his, dict(zip(HIS_SOLVED, x, strict=True)), "bs19-his-matched")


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


DERIVED = {
    "bs19-his-matched": ("bs19-his", his_matched, HIS_SOLVED,
                         "bs19-his with the passive car's bounce, pitch and roll modes "
                         "(frequency and damping ratio)"),
    "bs19-his-targets": ("bs19-his", his_targets, HIS_SOLVED,
                         "bs19-his at the paper's targets: roll 0.5 deg/g, pitch 0.75 deg/g, "
                         "bounce 2 Hz, unit dampings by Eq. (30) per mode at zeta = "
                         f"{ZETA_TARGET}"),
    "bs19-passive-targets": ("bs19-passive", passive_targets,
                             ("k_f", "k_r", "c_f", "c_r", "arb_f", "arb_r"),
                             "bs19-passive at bounce 2 Hz and roll 0.5 deg/g (pitch follows), "
                             f"dampings by Eq. (30) per corner at zeta = {ZETA_TARGET}"),
}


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
              f'name = "{name}"', f'extends = "{base}"', "", f"[{model}]"]
    for k in keys:
        p = registry.lookup(k, model)[model]
        lines.append(f'{p.toml_key} = "{float(p.get(setup))!r} {p.unit}"')
    d = design_summary(setup)
    lines += ["", "# Linearised result (hics modes):"]
    lines += [f"#   {k} = {v:.6g}" for k, v in d.items()]
    return "\n".join(lines) + "\n"


def write_builtins(folder: str | Path | None = None) -> list[Path]:
    """Write the three derived built-ins' TOML files (default: the package's configs)."""
    folder = config_dir() if folder is None else Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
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
    "body_modes",
    "derived_toml",
    "design_summary",
    "eq30_unit_dampings",
    "his_matched",
    "his_reading",
    "his_targets",
    "passive_targets",
    "pitch_gradient",
    "stiffness_reading_table",
    "unit_modal_mass",
    "write_builtins",
]
