"""Write a Setup back as a complete, self-contained setup TOML (inline ``[vehicle]`` table).

Every value is written in SI with its unit and full float precision (``repr``), so
``load_setup(write_setup_toml(s, path))`` reproduces ``s`` to the last bit, up to the
``rebound_ratio`` round trip of the damper asymmetry (``e = 1 - 1/sqrt(ratio)``), which is
exact to about 1e-16.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._io import atomic_write_text
from .._setup import Damper, HISuspension, Setup, Vehicle


def _num(x) -> str:
    return repr(float(np.asarray(x)))


def _q(x, unit: str) -> str:
    return f'"{_num(x)} {unit}"' if unit else _num(x)


def _str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _vehicle_lines(v: Vehicle) -> list[str]:
    lines = ["[vehicle]", f"name = {_str(v.name)}", "", "[vehicle.mass]"]
    lines += [f"m = {_q(v.m, 'kg')}", f"m_f = {_q(v.m_f, 'kg')}", f"m_r = {_q(v.m_r, 'kg')}",
              f"I_xx = {_q(v.I_xx, 'kg*m^2')}", f"I_yy = {_q(v.I_yy, 'kg*m^2')}", "",
              "[vehicle.geometry]"]
    for k in ("a1", "a2", "b1", "b2", "h_cg", "h_smcg", "dz_roll", "dz_pitch", "h_rc_f",
              "h_rc_r", "h_nsm_f", "h_nsm_r"):
        lines.append(f"{k} = {_q(getattr(v, k), 'm')}")
    lines += ["", "[vehicle.tyres]", f"k_tf = {_q(v.k_tf, 'N/m')}", f"k_tr = {_q(v.k_tr, 'N/m')}",
              f"c_tf = {_q(v.c_tf, 'N*s/m')}", f"c_tr = {_q(v.c_tr, 'N*s/m')}", "",
              "[vehicle.aero]", f"rho = {_q(v.rho, 'kg/m^3')}", f"A_f = {_q(v.A_f, 'm^2')}",
              f"C_L = {_num(v.C_L)}", f"front_share = {_num(v.aero_front_share)}", "",
              "[vehicle.lapsim]"]
    lp = v.lapsim
    lines += [f"mu = {_num(lp.mu)}", f"load_sensitivity = {_num(lp.load_sensitivity)}",
              f"power = {_q(lp.power, 'W')}", f"drag_coefficient = {_num(lp.drag_coefficient)}",
              f"rolling_resistance = {_num(lp.rolling_resistance)}",
              f"driven_share = {_num(lp.driven_share)}"]
    return lines


def _damper_lines(table: str, d: Damper) -> list[str]:
    g = 1.0 - float(np.asarray(d.asymmetry))
    return [
        f"[{table}]",
        f"law = {_str(d.law)}",
        f"knee_velocity = {_q(d.knee, 'm/s')}",
        f"rebound_ratio = {1.0 / (g * g)!r}",
        f"high_speed_ratio = {_num(d.high_speed_ratio)}",
        f"progressivity = {float(d.progressivity)!r}",
        f"smoothing = {_q(d.smoothing, 'm/s')}",
    ]


def setup_toml(setup: Setup, description: str | None = None) -> str:
    """The setup as TOML text (see :func:`write_setup_toml`).

    Example:
        >>> import tomllib, hics_jax
        >>> t = tomllib.loads(setup_toml(hics_jax.load_setup("bs19-passive"), "baseline"))
        >>> t["model"], t["description"], t["passive"]["k_f"], sorted(t["vehicle"])[:3]
        ('passive', 'baseline', '7138.0 N/m', ['aero', 'geometry', 'lapsim'])
    """
    s = setup.suspension
    out = ["# Written by hics_jax.optimize. All values SI.", f"name = {_str(setup.name)}"]
    if description:
        out.append(f"description = {_str(description)}")
    out += [f'model = "{setup.model}"', ""]
    if isinstance(s, HISuspension):
        out += ["[his]"]
        out += [f"k_{u} = {_q(getattr(s, f'k_{u}'), 'N/m')}" for u in "bprw"]
        out += [f"c_{u} = {_q(getattr(s, f'damper_{u}').rate, 'N*s/m')}" for u in "bprw"]
        out += [f"motion_ratio_f = {_num(s.mr_f)}", f"motion_ratio_r = {_num(s.mr_r)}"]
        rows = ", ".join("[" + ", ".join(repr(float(x)) for x in row) + "]"
                         for row in np.asarray(s.area_ratios))
        out += [f"area_ratios = [{rows}]", ""]
        for u in "bprw":
            out += [*_damper_lines(f"his.damper_{u}", getattr(s, f"damper_{u}")), ""]
    else:
        out += ["[passive]", f"k_f = {_q(s.k_f, 'N/m')}", f"k_r = {_q(s.k_r, 'N/m')}",
                f"c_f = {_q(s.c_f, 'N*s/m')}", f"c_r = {_q(s.c_r, 'N*s/m')}",
                f"arb_f = {_q(s.arb_f, 'N*m/rad')}", f"arb_r = {_q(s.arb_r, 'N*m/rad')}",
                f"motion_ratio_f = {_num(s.mr_f)}", f"motion_ratio_r = {_num(s.mr_r)}", ""]
        for ax in "fr":
            out += [*_damper_lines(f"passive.damper_{ax}", getattr(s, f"damper_{ax}")), ""]
    out += _vehicle_lines(setup.vehicle)
    return "\n".join(out) + "\n"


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
