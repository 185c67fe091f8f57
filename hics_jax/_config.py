"""TOML configs → validated, SI, immutable :class:`~hics_jax.Setup` pytrees.

A setup file names its model (``passive`` or ``his``), its vehicle (a built-in name, a path
relative to the file, or an inline ``[vehicle]`` table) and one suspension table. It may
``extends`` another setup file or built-in and override single keys. Every value may carry a
unit string, which pint converts to SI. Anything unknown, missing, of the wrong dimension,
non-finite or physically impossible raises :class:`ConfigError` with a one-line message that
names the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import equinox as eqx
import numpy as np

from ._errors import ConfigError
from ._registry import Parameter, parameters
from ._setup import (
    Damper,
    HISuspension,
    LapSimParams,
    LapTimeParams,
    PassiveSuspension,
    Setup,
    TravelStops,
    Tyre,
    Vehicle,
)
from ._units import SI_UNITS, parse_quantity

BUILTIN_SETUPS = ("bs19-passive", "bs19-his", "bs19-passive-linear", "bs19-his-linear",
                  # like-for-like cars, derived by hics_jax.study._targets (hics targets)
                  "bs19-his-matched", "bs19-his-targets", "bs19-passive-targets",
                  # a car that could be built (docs/parameters.md), derived the same way
                  "fs-realistic-passive", "fs-realistic-his")
BUILTIN_VEHICLES = ("bs19",)


@dataclass(frozen=True)
class Field:
    """One config key: its physical kind (see ``SI_UNITS``) and the range it must lie in.

    ``param``, for a key of the parameter registry, adds its physical range (refused
    outside) and typical range (a warning outside); any other key's magnitude is bounded by
    :data:`PHYSICAL_MAX` of its kind.
    """

    kind: str
    check: str = "any"  # "any" | "positive" | "nonnegative" | "unit_interval"
    param: Parameter | None = None


# The largest magnitude, SI, a config value of each kind may have: far beyond any car or
# run (docs/limits.md), small enough that the model's arithmetic stays finite. Registry
# parameters have their own, narrower ranges.
PHYSICAL_MAX: dict[str, float] = {
    "dimensionless": 1e6, "length": 1e6, "mass": 1e6, "inertia": 1e7, "time": 1e8,
    "velocity": 1e3, "acceleration": 1e4, "stiffness": 1e14, "damping": 1e12,
    "roll_stiffness": 1e14, "density": 1e5, "area": 1e3, "power": 1e9, "force": 1e9,
    "angle": 10.0, "inverse_length": 1e6,
}


def _checked(value: Any, field: Field, where: str) -> float:
    x = parse_quantity(value, field.kind, where)
    if field.check == "positive" and not x > 0:
        raise ConfigError(f"{where}: must be > 0, got {value!r}")
    if field.check == "nonnegative" and not x >= 0:
        raise ConfigError(f"{where}: must be >= 0, got {value!r}")
    if field.check == "unit_interval" and not 0 <= x <= 1:
        raise ConfigError(f"{where}: must lie in [0, 1], got {value!r}")
    if field.param is not None:
        field.param.check_range(x, where)
    elif abs(x) > PHYSICAL_MAX.get(field.kind, math.inf):
        unit = SI_UNITS[field.kind].replace("dimensionless", "").strip()
        raise ConfigError(f"{where}: {x:.6g} {unit} is outside the physical range "
                          f"(magnitude at most {PHYSICAL_MAX[field.kind]:g} {unit})".replace(
                              "  ", " ").replace(" )", ")"))
    return x


def parse_table(
    table: Any, schema: dict[str, Field], where: str, optional: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Validate one TOML table against a schema and return its values in SI.

    Args:
        table: the parsed TOML table (a dict).
        schema: required keys and their :class:`Field`.
        where: the table's name for messages, e.g. ``"bs19.toml [mass]"``.
        optional: keys that may be left out, with their defaults (already SI).

    Raises:
        ConfigError: a key is unknown or missing, or a value is invalid.
    """
    optional = optional or {}
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table, got {type(table).__name__}")
    unknown = sorted(set(table) - set(schema))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(sorted(schema))})"
        )
    out: dict[str, float] = {}
    for key, field in schema.items():
        if key in table:
            out[key] = _checked(table[key], field, f"{where} {key}")
        elif key in optional:
            out[key] = optional[key]
        else:
            raise ConfigError(f"{where}: missing key {key!r}")
    return out


_POS = Field
VEHICLE_SCHEMA: dict[str, dict[str, Field]] = {
    "mass": {
        "m": _POS("mass", "positive"),
        "m_f": _POS("mass", "positive"),
        "m_r": _POS("mass", "positive"),
        "I_xx": _POS("inertia", "positive"),
        "I_yy": _POS("inertia", "positive"),
    },
    "geometry": {
        "a1": _POS("length", "positive"),
        "a2": _POS("length", "positive"),
        "b1": _POS("length", "positive"),
        "b2": _POS("length", "positive"),
        "h_cg": _POS("length", "positive"),
        "h_smcg": _POS("length", "positive"),
        "dz_roll": _POS("length"),
        "dz_pitch": _POS("length"),
        "h_rc_f": _POS("length"),
        "h_rc_r": _POS("length"),
        "h_nsm_f": _POS("length", "nonnegative"),
        "h_nsm_r": _POS("length", "nonnegative"),
    },
    "tyres": {
        "k_tf": _POS("stiffness", "positive"),
        "k_tr": _POS("stiffness", "positive"),
        "c_tf": _POS("damping", "nonnegative"),
        "c_tr": _POS("damping", "nonnegative"),
    },
    "aero": {
        "rho": _POS("density", "positive"),
        "A_f": _POS("area", "positive"),
        "C_L": _POS("dimensionless", "nonnegative"),
        "front_share": _POS("dimensionless", "unit_interval"),
    },
}
# Owned by the lap simulator (inputs/lapsim); kept here so one loader validates a vehicle.
LAPSIM_SCHEMA: dict[str, Field] = {
    "mu": _POS("dimensionless", "positive"),
    "load_sensitivity": _POS("dimensionless", "nonnegative"),
    "power": _POS("power", "positive"),
    "drag_coefficient": _POS("dimensionless", "nonnegative"),
    "rolling_resistance": _POS("dimensionless", "nonnegative"),
    "driven_share": _POS("dimensionless", "unit_interval"),
}
# Owned by the lap-time tool (hics_jax/laptime); optional in a vehicle file, 0 by default.
LAPTIME_SCHEMA: dict[str, Field] = {
    "pdy2": _POS("dimensionless"),
    "aero_heave": _POS("inverse_length"),
    "aero_pitch": _POS("dimensionless"),
    "aero_pitch_loss": _POS("dimensionless", "nonnegative"),
    "aero_pitch_angle": _POS("angle", "positive"),
    "aero_balance_pitch": _POS("dimensionless"),
    "axle_mu": _POS("dimensionless", "positive"),
}
LAPTIME_DEFAULTS: dict[str, float | None] = {
    "pdy2": 0.0, "aero_heave": 0.0, "aero_pitch": 0.0, "aero_pitch_loss": 0.0,
    "aero_pitch_angle": 0.022689280275926284, "aero_balance_pitch": 0.0,  # 1.3 deg
    "axle_mu": None,  # None: the axle-limited lap takes [lapsim] mu
}
DAMPER_SCHEMA: dict[str, Field] = {
    "knee_velocity": _POS("velocity", "positive"),
    "rebound_ratio": _POS("dimensionless", "positive"),
    "high_speed_ratio": _POS("dimensionless", "positive"),
    "progressivity": _POS("dimensionless", "nonnegative"),
    "smoothing": _POS("velocity", "positive"),
}
DAMPER_LAWS = ("smooth", "exact", "linear")


def _registry_schema(model: str) -> dict[str, Field]:
    """A suspension table's scalar keys, from the parameter registry."""
    # area_ratios is a 4x4 array, validated on its own; c_t lives in [tyre]
    return {p.toml_key: Field(p.kind, p.check, p) for p in parameters(model)
            if p.name != "area_ratios" and p.scope == "suspension"}


def _param(model: str, name: str) -> Parameter:
    return next(p for p in parameters(model) if p.name == name)


# Damping of the passive car may also be given as a ratio (Eq. 30): config-only keys.
PASSIVE_SCHEMA: dict[str, Field] = {
    **_registry_schema("passive"),
    "zeta_f": _POS("dimensionless", "nonnegative"),
    "zeta_r": _POS("dimensionless", "nonnegative"),
}
HIS_SCHEMA: dict[str, Field] = _registry_schema("his")
TOP_KEYS = ("name", "description", "model", "vehicle", "extends", "passive", "his", "tyre",
            "stops", "body_gravity")
CONTACT_MODELS = ("linear", "unilateral")
CONTACT_LAWS = ("exact", "smooth")
TYRE_SCHEMA: dict[str, Field] = {
    "damping": _POS("damping", "nonnegative", _param("passive", "c_t")),
    "width": _POS("force", "positive"),
}
# Travel stops at the wheel station: per axle (``_f``/``_r``) or for both axles at once.
STOP_KEYS = ("gap_bump", "rate_bump", "gap_droop", "rate_droop")
STOP_SCHEMA: dict[str, Field] = {
    # gaps are checked against the static compression in _stops, with their own message
    **{f"{k}{ax}": _POS("length", "any") if k.startswith("gap") else
       _POS("stiffness", "nonnegative") for k in STOP_KEYS for ax in ("", "_f", "_r")},
    "ramp": _POS("length", "positive"),
}


def _leaf(value) -> np.ndarray:
    """A float64 parameter leaf, whatever JAX's x64 mode (the setup is cast per run)."""
    return np.asarray(value, dtype=np.float64)


def config_dir() -> Path:
    """Folder of the built-in configs shipped inside the package."""
    return Path(str(resources.files("hics_jax") / "configs"))


def read_toml(path: Path, what: str = "config") -> dict[str, Any]:
    """Read a TOML file, turning I/O and syntax errors into one-line ConfigErrors."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{what} file not found: {path}") from None
    except IsADirectoryError:
        raise ConfigError(f"{what} path is a folder, not a file: {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path.name}: invalid TOML ({err})") from None
    except RecursionError:  # tomllib recurses once per level of [ or {
        raise ConfigError(f"{path.name}: invalid {what} (arrays or tables nested too deeply)"
                          ) from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read {what} ({err})") from None


def _resolve_setup_path(name_or_path: str | Path) -> Path:
    s = str(name_or_path)
    if s in BUILTIN_SETUPS:
        return config_dir() / f"{s}.toml"
    p = Path(s)
    if p.suffix.lower() != ".toml" and not p.exists():
        raise ConfigError(
            f"unknown setup {s!r}: give a built-in ({', '.join(BUILTIN_SETUPS)}) "
            "or a path to a .toml file"
        )
    return p


def _resolve_vehicle_ref(ref: str, base_dir: Path, where: str) -> Path:
    if ref in BUILTIN_VEHICLES:
        return config_dir() / "vehicles" / f"{ref}.toml"
    p = Path(ref)
    if not p.is_absolute():
        p = base_dir / p
    if not p.exists():
        raise ConfigError(f"{where} vehicle: file not found: {ref!r}")
    return p


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def _raw_setup(path: Path, depth: int = 0) -> dict[str, Any]:
    """Read a setup file, follow ``extends`` and make its vehicle reference absolute."""
    if depth > 8:
        raise ConfigError(f"{path.name} extends: chain too deep (a cycle?)")
    raw = read_toml(path, "setup")
    where = path.name
    if isinstance(raw.get("vehicle"), str):
        raw["vehicle"] = str(_resolve_vehicle_ref(raw["vehicle"], path.parent, where))
    ext = raw.pop("extends", None)
    if ext is None:
        return raw
    if not isinstance(ext, str):
        raise ConfigError(f"{where} extends: expected a setup name or path, got {ext!r}")
    base_path = _resolve_setup_path(ext)
    if not base_path.is_absolute() and str(ext) not in BUILTIN_SETUPS:
        base_path = path.parent / base_path
    base = _raw_setup(base_path, depth + 1)
    base.pop("name", None)
    return _deep_merge(base, raw)


def vehicle_from_dict(raw: dict[str, Any], where: str) -> Vehicle:
    """Build a :class:`Vehicle` from a parsed vehicle table (see ``configs/vehicles``)."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a vehicle table")
    allowed = {"name", "description", "lapsim", "laptime", *VEHICLE_SCHEMA}
    unknown = sorted(set(raw) - allowed)
    if unknown:
        allowed_s = ", ".join(sorted(allowed))
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (allowed: {allowed_s})")
    vals: dict[str, float] = {}
    for table, schema in VEHICLE_SCHEMA.items():
        if table not in raw:
            raise ConfigError(f"{where}: missing table [{table}]")
        vals.update(parse_table(raw[table], schema, f"{where} [{table}]"))
    if "lapsim" not in raw:
        raise ConfigError(f"{where}: missing table [lapsim]")
    lap = parse_table(raw["lapsim"], LAPSIM_SCHEMA, f"{where} [lapsim]")
    laptime = None
    if "laptime" in raw:
        lt = parse_table(raw["laptime"], LAPTIME_SCHEMA, f"{where} [laptime]",
                         optional=LAPTIME_DEFAULTS)
        laptime = LapTimeParams(**{k: None if v is None else _leaf(v) for k, v in lt.items()})
    name = raw.get("name", "vehicle")
    if not isinstance(name, str):
        raise ConfigError(f"{where} name: expected a string, got {name!r}")
    f = _leaf
    front_share = vals.pop("front_share")
    return Vehicle(
        **{k: f(v) for k, v in vals.items()},
        aero_front_share=f(front_share),
        lapsim=LapSimParams(**{k: f(v) for k, v in lap.items()}),
        laptime=laptime,
        name=name,
    )


def load_vehicle(name_or_path: str | Path) -> Vehicle:
    """Load a vehicle file (built-in name ``"bs19"`` or a path).

    Example:
        >>> v = load_vehicle("bs19")
        >>> float(v.m), round(float(v.I_r), 2)
        (228.0, 48.24)
    """
    s = str(name_or_path)
    path = config_dir() / "vehicles" / f"{s}.toml" if s in BUILTIN_VEHICLES else Path(s)
    return vehicle_from_dict(read_toml(path, "vehicle"), path.name)


def _damper(table: Any, rate: float, where: str) -> Damper:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: missing or not a table")
    table = dict(table)
    law = table.pop("law", "smooth")
    if law not in DAMPER_LAWS:
        raise ConfigError(f"{where} law: expected one of {', '.join(DAMPER_LAWS)}, got {law!r}")
    v = parse_table(table, DAMPER_SCHEMA, where)
    asymmetry = 1.0 - 1.0 / math.sqrt(v["rebound_ratio"])
    if not asymmetry < 1.0:  # a ratio so large that the asymmetry rounds to 1
        raise ConfigError(f"{where} rebound_ratio: too large, the damper's asymmetry "
                          f"1 - 1/sqrt(ratio) rounds to 1; got {v['rebound_ratio']!r}")
    f = _leaf
    return Damper(
        rate=f(rate),
        asymmetry=f(asymmetry),
        knee=f(v["knee_velocity"]),
        progressivity=float(v["progressivity"]),
        high_speed_ratio=f(v["high_speed_ratio"]),
        smoothing=f(v["smoothing"]),
        law=law,
    )


def _split(table: Any, sub: tuple[str, ...], where: str) -> tuple[dict, dict]:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table")
    scalars = {k: v for k, v in table.items() if k not in sub}
    subs = {k: table.get(k) for k in sub}
    for k, v in subs.items():
        if v is None:
            raise ConfigError(f"{where}: missing table [{where.split('[')[-1].rstrip(']')}.{k}]")
    return scalars, subs


def _passive(table: Any, vehicle: Vehicle, where: str) -> PassiveSuspension:
    scalars, subs = _split(table, ("damper_f", "damper_r"), where)
    # Damping may be given as a rate (c_f) or as a ratio (zeta_f, Eq. 30), never both.
    schema = dict(PASSIVE_SCHEMA)
    for ax in ("f", "r"):
        has_c, has_z = f"c_{ax}" in scalars, f"zeta_{ax}" in scalars
        if has_c and has_z:
            raise ConfigError(f"{where}: give c_{ax} or zeta_{ax}, not both")
        schema.pop(f"zeta_{ax}" if not has_z else f"c_{ax}")
    v = parse_table(scalars, schema, where)
    share = float(vehicle.sprung_front_share)
    m_corner = {"f": float(vehicle.m) * share / 2, "r": float(vehicle.m) * (1 - share) / 2}
    rate = {}
    for ax in ("f", "r"):
        c = v.get(f"c_{ax}")
        if c is None:
            c = damping_from_ratio(v[f"zeta_{ax}"], v[f"k_{ax}"], m_corner[ax])
            _param("passive", f"c_{ax}").check_range(c, f"{where} zeta_{ax}")
        # C_D at the piston gives the wheel rate c after the motion ratio squared.
        rate[ax] = c * v[f"motion_ratio_{ax}"] ** 2
    f = _leaf
    return PassiveSuspension(
        k_f=f(v["k_f"]),
        k_r=f(v["k_r"]),
        arb_f=f(v["arb_f"]),
        arb_r=f(v["arb_r"]),
        mr_f=f(v["motion_ratio_f"]),
        mr_r=f(v["motion_ratio_r"]),
        damper_f=_damper(subs["damper_f"], rate["f"], f"{where[:-1]}.damper_f]"),
        damper_r=_damper(subs["damper_r"], rate["r"], f"{where[:-1]}.damper_r]"),
    )


def _area_ratios(value: Any, where: str) -> np.ndarray:
    if value is None:
        return np.ones((4, 4))
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where} area_ratios: expected a 4x4 array of numbers") from None
    if a.shape != (4, 4):
        raise ConfigError(f"{where} area_ratios: expected shape 4x4, got {a.shape}")
    if not np.all(np.isfinite(a)) or not np.all(a > 0):
        raise ConfigError(f"{where} area_ratios: every entry must be finite and > 0")
    _param("his", "area_ratios").check_range(a, f"{where} area_ratios")
    return a


def _his(table: Any, where: str) -> HISuspension:
    units = ("damper_b", "damper_p", "damper_r", "damper_w")
    scalars, subs = _split(table, units, where)
    area = scalars.pop("area_ratios", None)
    v = parse_table(scalars, HIS_SCHEMA, where)
    a = _area_ratios(area, where)
    from .models import modal_signs

    t = modal_signs() * a
    if abs(np.linalg.det(t)) < 1e-9 * np.abs(t).max() ** 4:
        raise ConfigError(f"{where} area_ratios: the T matrix is singular")
    f = _leaf
    dampers = {
        u: _damper(subs[u], v[f"c_{u[-1]}"], f"{where[:-1]}.{u}]") for u in units
    }
    return HISuspension(
        k_b=f(v["k_b"]),
        k_p=f(v["k_p"]),
        k_r=f(v["k_r"]),
        k_w=f(v["k_w"]),
        **dampers,
        area_ratios=f(a),
        mr_f=f(v["motion_ratio_f"]),
        mr_r=f(v["motion_ratio_r"]),
    )


def damping_from_ratio(zeta: float, k: float, m: float) -> float:
    """Eq. (30): the damping rate ``ξ 2 sqrt(K m)`` for a ratio, a rate and a mass.

    Example:
        >>> round(damping_from_ratio(0.635, 7138.0, 228 * 0.48 / 2), 1)
        793.7
    """
    return zeta * 2.0 * math.sqrt(k * m)


def setup_from_dict(raw: dict[str, Any], where: str = "setup", name: str | None = None) -> Setup:
    """Build a :class:`Setup` from an already-parsed setup dict (``vehicle`` resolved).

    ``vehicle`` must be a path to a vehicle TOML or an inline table; ``name`` is used only
    when the dict has no ``name`` key of its own.

    Example:
        >>> import tomllib
        >>> from pathlib import Path
        >>> import hics_jax
        >>> configs = Path(hics_jax.__file__).parent / "configs"
        >>> raw = tomllib.loads((configs / "bs19-passive.toml").read_text())
        >>> raw["vehicle"] = str(configs / "vehicles" / "bs19.toml")
        >>> raw["passive"]["k_f"] = "8 N/mm"
        >>> raw["name"] = "stiff-front"
        >>> setup = setup_from_dict(raw)
        >>> setup.name, float(setup.suspension.k_f)
        ('stiff-front', 8000.0)
        >>> setup_from_dict({**raw, "colour": "red"})
        Traceback (most recent call last):
        ...
        hics_jax._errors.ConfigError: setup: unknown key 'colour' (allowed: ...)
    """
    unknown = sorted(set(raw) - set(TOP_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(TOP_KEYS)})")
    model = raw.get("model")
    if model not in ("passive", "his"):
        if model is None:
            raise ConfigError(f"{where}: missing key 'model'")
        raise ConfigError(f"{where} model: expected 'passive' or 'his', got {model!r}")
    other = "his" if model == "passive" else "passive"
    if other in raw:
        raise ConfigError(f"{where}: table [{other}] given but model = {model!r}")
    if model not in raw:
        raise ConfigError(f"{where}: missing table [{model}]")
    vref = raw.get("vehicle")
    if vref is None:
        raise ConfigError(f"{where}: missing key 'vehicle'")
    if isinstance(vref, str):
        vehicle = vehicle_from_dict(read_toml(Path(vref), "vehicle"), Path(vref).name)
    elif isinstance(vref, dict):
        vehicle = vehicle_from_dict(vref, f"{where} [vehicle]")
    else:
        raise ConfigError(f"{where} vehicle: expected a name, a path or a table")
    if model == "passive":
        susp = _passive(raw["passive"], vehicle, f"{where} [passive]")
    else:
        susp = _his(raw["his"], f"{where} [his]")
    nm = raw.get("name", name or "setup")
    if not isinstance(nm, str):
        raise ConfigError(f"{where} name: expected a string, got {nm!r}")
    tyre, vehicle = _tyre(raw.get("tyre"), vehicle, f"{where} [tyre]")
    stops = _stops(raw.get("stops"), f"{where} [stops]")
    gravity = raw.get("body_gravity", True)
    if not isinstance(gravity, bool):
        raise ConfigError(f"{where} body_gravity: expected true or false, got {gravity!r}")
    return Setup(vehicle=vehicle, suspension=susp, name=nm, tyre=tyre, stops=stops,
                 body_gravity=gravity)


def _tyre(table: Any, vehicle: Vehicle, where: str) -> tuple[Tyre, Vehicle]:
    """The ``[tyre]`` table: contact model and law, smooth width, and tyre damping.

    ``damping`` (both axles) replaces the vehicle's ``c_tf``/``c_tr`` when given.
    """
    if table is None:
        return Tyre(), vehicle
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table")
    allowed = ("contact", "law", *TYRE_SCHEMA)
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(allowed)})")
    table = dict(table)
    contact = table.pop("contact", "linear")
    if contact not in CONTACT_MODELS:
        raise ConfigError(
            f"{where} contact: expected one of {', '.join(CONTACT_MODELS)}, got {contact!r}")
    law = table.pop("law", "smooth")
    if law not in CONTACT_LAWS:
        raise ConfigError(f"{where} law: expected one of {', '.join(CONTACT_LAWS)}, got {law!r}")
    v = parse_table(table, TYRE_SCHEMA, where, optional={"damping": None, "width": 10.0})
    if v["damping"] is not None:
        c = _leaf(v["damping"])
        vehicle = eqx.tree_at(lambda x: (x.c_tf, x.c_tr), vehicle, (c, _leaf(v["damping"])))
    return Tyre(width=_leaf(v["width"]), contact=contact, law=law), vehicle


def _stops(table: Any, where: str) -> TravelStops | None:
    """The optional ``[stops]`` table (travel limits at the wheel station, see TravelStops).

    ``gap_bump``, ``rate_bump``, ``gap_droop`` and ``rate_droop`` apply to both axles; the
    ``_f``/``_r`` forms to one. Gaps are free travel from the static ride height at rest and
    must be > 0 (a stop touching at rest would change the static equilibrium the model is
    measured from); a rate of 0, the default, means no stop on that side.
    """
    if table is None:
        return None
    defaults = {k: None for k in STOP_SCHEMA}
    defaults["ramp"] = 0.005
    v = parse_table(table, STOP_SCHEMA, where, optional=defaults)
    out = {}
    for k in STOP_KEYS:
        for ax in ("f", "r"):
            both, own = v[k], v[f"{k}_{ax}"]
            if both is not None and own is not None:
                raise ConfigError(f"{where}: give {k} or {k}_{ax}, not both")
            val = own if own is not None else both
            if k.startswith("gap") and val is not None and not val > 0:
                key = f"{k}_{ax}" if own is not None else k
                raise ConfigError(
                    f"{where} {key}: the gap must exceed the static compression at rest "
                    f"(gaps are measured from the static ride height, so > 0), got {val!r} m")
            if val is None:
                val = 0.025 if k.startswith("gap") else 0.0
            side, kind = k.split("_")[1], k.split("_")[0]
            out[f"{kind}_{side}_{ax}"] = _leaf(val)
    return TravelStops(**out, ramp=_leaf(v["ramp"]))


def load_setup(name_or_path: str | Path) -> Setup:
    """Load a setup: a built-in name or a path to a TOML file.

    Built-ins are ``bs19-passive``, ``bs19-his``, ``bs19-passive-linear`` and
    ``bs19-his-linear``.

    Args:
        name_or_path: built-in name, or path to a setup TOML file.

    Returns:
        The validated setup, all values SI, as an immutable pytree.

    Raises:
        ConfigError: one line naming the offending key.

    Example:
        >>> setup = load_setup("bs19-passive")
        >>> setup.model, round(float(setup.suspension.c_f), 6)
        ('passive', 794.0)
    """
    path = _resolve_setup_path(name_or_path)
    raw = _raw_setup(path)
    return setup_from_dict(raw, path.name, name=path.stem)
