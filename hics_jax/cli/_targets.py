"""``hics targets``: the like-for-like setups, derived from modes and the paper's targets."""

from __future__ import annotations

import argparse

NAME = "targets"
HELP = ("derive bs19-his-matched, bs19-his-targets, bs19-passive-targets and the "
        "fs-realistic pair (docs/parameters.md); --write regenerates their TOML files")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--write", action="store_true",
                   help="write the derived TOML files into the package's configs folder")
    p.add_argument("--out", default=None, help="write them into this folder instead")


def run(args: argparse.Namespace) -> dict:
    from .. import load_setup
    from .. import study as T  # the design rules behind the derived built-ins

    payload: dict = {"zeta_target": T.ZETA_TARGET, "setups": {}}
    for name in ("bs19-passive", "bs19-his"):
        payload["setups"][name] = T.design_summary(load_setup(name))
    for name, (_, fn, _, _) in T.DERIVED.items():
        payload["setups"][name] = T.design_summary(fn())
    payload["eq30_readings"] = T.stiffness_reading_table()
    # What each matched HIS matches, and by how much it misses the rest (docs/parameters.md)
    payload["like_for_like"] = {
        h: T.like_for_like(load_setup(p), load_setup(h))
        for p, h in (("bs19-passive", "bs19-his-matched"),
                     ("fs-realistic-passive", "fs-realistic-his"))}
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
    for h, r in payload.get("like_for_like", {}).items():
        mac = ", ".join(f"{k} {v:.3f}" for k, v in r["mode_shape_mac"].items())
        lines.append(f"{h}: body mode shapes' MAC against the passive car: {mac}")
        for k, w in r["wheel_modes"].items():
            lines.append(f"  {k:<18} zeta {w['zeta']:.3f} against {w['target_zeta']:.3f} "
                         f"({100 * w['rel_diff']:+.1f}%)")
    for p in payload.get("written", []):
        lines.append(f"wrote {p}")
    return "\n".join(lines)
