"""``hics targets``: the like-for-like setups, derived from modes and the paper's targets."""

from __future__ import annotations

import argparse

NAME = "targets"
HELP = ("derive bs19-his-matched, bs19-his-targets and bs19-passive-targets "
        "(docs/parameters.md); --write regenerates their TOML files")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--write", action="store_true",
                   help="write the three TOML files into the package's configs folder")
    p.add_argument("--out", default=None, help="write them into this folder instead")


def run(args: argparse.Namespace) -> dict:
    from .. import load_setup
    from ..study import _targets as T

    payload: dict = {"zeta_target": T.ZETA_TARGET, "setups": {}}
    for name in ("bs19-passive", "bs19-his"):
        payload["setups"][name] = T.design_summary(load_setup(name))
    for name, (_, fn, _, _) in T.DERIVED.items():
        payload["setups"][name] = T.design_summary(fn())
    payload["eq30_readings"] = T.stiffness_reading_table()
    if args.write or args.out:
        payload["written"] = [str(p) for p in T.write_builtins(args.out)]
    return payload


def render(payload: dict) -> str:
    cols = ["bounce_hz", "bounce_zeta", "pitch_hz", "pitch_zeta", "roll_hz", "roll_zeta",
            "roll_gradient_deg_per_g", "pitch_gradient_deg_per_g"]
    heads = ["bounce Hz", "zeta", "pitch Hz", "zeta", "roll Hz", "zeta", "roll deg/g",
             "pitch deg/g"]
    lines = [f"{'setup':<22}" + "".join(f"{h:>12}" for h in heads)]
    for name, d in payload["setups"].items():
        lines.append(f"{name:<22}" + "".join(f"{d[c]:>12.4g}" for c in cols))
    lines.append("")
    lines.append(f"Eq. (30), m = sprung mass: zeta = c / (2 sqrt(k m)) [zeta target "
                 f"{payload['zeta_target']}]")
    for r in payload["eq30_readings"]:
        lines.append(f"  {r['unit']:<7} c = {r['c']:>9.0f} N s/m: zeta {r['zeta_n_per_m']:.4g} "
                     f"(k in N/m), {r['zeta_n_per_mm']:.4g} (k in N/mm)")
    for p in payload.get("written", []):
        lines.append(f"wrote {p}")
    return "\n".join(lines)
