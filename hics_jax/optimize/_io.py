"""Write a Setup back as a complete, self-contained setup TOML (inline ``[vehicle]`` table).

The parameter registry says which keys a suspension table has and their units; the text is
written by ``tomli_w``. Every value is in SI with its unit, as the shortest decimal within
4 units in the last place (:func:`hics_jax._io.tidy_float`: ``0.35 m``, not
``0.35000000000000003 m``), so ``load_setup(write_setup_toml(s, path))`` reproduces ``s`` to
about 1e-15, and a value typed in a file to the last bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._config import LAPSIM_SCHEMA, LAPTIME_SCHEMA, VEHICLE_SCHEMA
from .._io import atomic_write_text, tidy_float
from .._registry import parameters
from .._setup import Damper, HISuspension, Setup, Vehicle
from .._units import SI_UNITS


def _num(x) -> float:
    return tidy_float(float(np.asarray(x)))  # 0.35, not 0.35000000000000003


def _q(x, kind: str) -> str | float:
    """A value with its SI unit (full ``repr`` precision), or a bare number if unitless."""
    unit = SI_UNITS[kind]
    return _num(x) if unit == "dimensionless" else f"{_num(x)!r} {unit}"


def _vehicle_table(v: Vehicle) -> dict:
    table: dict = {"name": v.name}
    for group, schema in VEHICLE_SCHEMA.items():
        table[group] = {k: _q(getattr(v, "aero_front_share" if k == "front_share" else k),
                              f.kind) for k, f in schema.items()}
    table["lapsim"] = {k: _q(getattr(v.lapsim, k), f.kind) for k, f in LAPSIM_SCHEMA.items()}
    if v.laptime is not None:  # the lap-time tool's sensitivities (optional in a vehicle file)
        table["laptime"] = {k: _q(getattr(v.laptime, k), f.kind)
                            for k, f in LAPTIME_SCHEMA.items()}
    return table


def _damper_table(d: Damper) -> dict:
    g = 1.0 - _num(d.asymmetry)
    return {
        "law": d.law,
        "knee_velocity": _q(d.knee, "velocity"),
        "rebound_ratio": tidy_float(1.0 / (g * g)),
        "high_speed_ratio": _num(d.high_speed_ratio),
        "progressivity": float(d.progressivity),
        "smoothing": _q(d.smoothing, "velocity"),
    }


def setup_dict(setup: Setup, description: str | None = None) -> dict:
    """The setup as a setup-file table: every registered parameter with its unit.

    Example:
        >>> import hics_jax
        >>> d = setup_dict(hics_jax.load_setup("bs19-his"))
        >>> d["model"], d["his"]["k_b"], d["his"]["damper_b"]["law"]
        ('his', '324000.0 N/m', 'smooth')
    """
    out: dict = {"name": setup.name}
    if description:
        out["description"] = description
    out["model"] = setup.model
    table: dict = {}
    for p in parameters(setup.model):
        if p.scope != "suspension":
            continue  # c_t is written with the vehicle's tyres
        value = p.get(setup)
        if p.name == "area_ratios":
            table[p.toml_key] = np.asarray(value, float).tolist()
        else:
            table[p.toml_key] = _q(value, p.kind)
    s = setup.suspension
    if isinstance(s, HISuspension):
        for u in "bprw":
            table[f"damper_{u}"] = _damper_table(getattr(s, f"damper_{u}"))
    else:
        for ax in "fr":
            table[f"damper_{ax}"] = _damper_table(getattr(s, f"damper_{ax}"))
    out[setup.model] = table
    out["body_gravity"] = bool(setup.body_gravity)
    # The vehicle table holds the tyre damping; [tyre] holds how the tyre meets the road.
    out["tyre"] = {"contact": setup.tyre.contact, "law": setup.tyre.law,
                   "width": _q(setup.tyre.width, "force")}
    if setup.stops is not None:
        st = setup.stops
        out["stops"] = {k: _q(getattr(st, k), "length" if k.startswith("gap") or k == "ramp"
                              else "stiffness")
                        for k in ("gap_bump_f", "gap_bump_r", "rate_bump_f", "rate_bump_r",
                                  "gap_droop_f", "gap_droop_r", "rate_droop_f", "rate_droop_r",
                                  "ramp")}
    out["vehicle"] = _vehicle_table(setup.vehicle)
    return out


def setup_toml(setup: Setup, description: str | None = None) -> str:
    """The setup as TOML text (see :func:`write_setup_toml`).

    Example:
        >>> import tomllib, hics_jax
        >>> t = tomllib.loads(setup_toml(hics_jax.load_setup("bs19-passive"), "baseline"))
        >>> t["model"], t["description"], t["passive"]["k_f"], sorted(t["vehicle"])[:3]
        ('passive', 'baseline', '7138.0 N/m', ['aero', 'geometry', 'lapsim'])
    """
    import tomli_w

    return "# Written by hics_jax.optimize. All values SI.\n" + tomli_w.dumps(
        setup_dict(setup, description)
    )


def write_setup_toml(setup: Setup, path: str | Path, description: str | None = None) -> Path:
    """Write ``setup`` as a complete setup TOML that :func:`hics_jax.load_setup` loads.

    The file is written atomically (see :mod:`hics_jax._io`).

    Example:
        >>> import tempfile, hics_jax
        >>> s = hics_jax.load_setup("bs19-his")
        >>> p = write_setup_toml(s, tempfile.mkdtemp() + "/s.toml")
        >>> float(hics_jax.load_setup(p).suspension.k_b)
        324000.0
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, setup_toml(setup, description))
    return path
