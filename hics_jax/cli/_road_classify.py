"""``hics road-classify PROFILE.csv``: ISO 8608 class, ``Gd(n0)`` and waviness of a profile."""

from __future__ import annotations

import argparse

from ._common import positive_float, positive_int

NAME = "road-classify"
HELP = "estimate the ISO 8608 class, Gd(n0) and waviness of a measured road profile CSV"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("profile", metavar="PROFILE.csv", help="CSV with columns s, left, right (m)")
    p.add_argument("--detrend", action="store_true",
                   help="remove each track's linear trend as well as its mean")
    p.add_argument("--dx", type=positive_float("--dx"), default=None,
                   help="resample onto this step, m (default: the file's own, if uniform)")
    p.add_argument("--nperseg", type=positive_int("--nperseg", 16), default=None,
                   help="Welch segment length in samples (default: a quarter of the profile, "
                        "rounded down to a power of two)")
    p.add_argument("--band", nargs=2, type=float, default=None, metavar=("LO", "HI"),
                   help="fit over this band, cycles/m (default: the part of ISO 8608's "
                        "0.011-2.83 in which the profile has content, detected)")
    p.add_argument("--plot", default=None, help="PNG file: the PSDs over the ISO class bands")


def run(args: argparse.Namespace) -> dict:
    from .._errors import InputError
    from ..inputs import classify_profile, load_profile, plot_classification

    try:
        prof = load_profile(args.profile, dx=args.dx, detrend=args.detrend,
                            max_points=_max_points(args))
        res = classify_profile(prof, band=args.band, nperseg=args.nperseg)
    except InputError as err:  # name the option, not the keyword argument
        msg = str(err)
        for key in ("dx", "nperseg", "band"):
            if msg.startswith(f"{key}:"):
                msg = f"--{key}" + msg[len(key):]
        if args.dx is not None and msg.startswith("profile:"):  # the grid the user chose
            msg = f"--dx: resampled at {args.dx:g} m, the{msg[len('profile:'):]}"
        raise InputError(msg) from None
    plot = None
    if args.plot:
        plot = str(plot_classification(res, args.plot))
    ov = res.overall
    return {
        "file": str(args.profile),
        "iso_class": ov.iso_class,
        "gd_n0_m3": ov.gd_n0_m3,
        "waviness": ov.waviness,
        "eq32_class": ov.eq32_class,
        "gd_n0_ci95": list(ov.gd_n0_ci95),
        "waviness_ci95": list(ov.waviness_ci95),
        "class_margin_octaves": ov.class_margin,
        "tracks": {"left": res.left.as_json(), "right": res.right.as_json()},
        "n_points": prof.n_points,
        "dx_m": prof.dx,
        "length_m": prof.span,
        "resampled": prof.resampled,
        "detrended": prof.detrended,
        "band": list(res.band),
        "band_detected": res.band_detected,
        "method": res.method(),
        "plot": plot,
    }


def _max_points(args) -> int:
    """The most grid points a resampled profile may have under the memory budget."""
    from ._limits import BASE_BYTES, Budget

    budget = Budget.resolve(args.max_memory)
    # Heights and slopes of two tracks, the spline's coefficients and Welch's segments.
    return max(int((budget.bytes - BASE_BYTES) // 400), 16)


def render(payload: dict) -> str:
    lo, hi = payload["band"]
    lines = [
        f"{payload['file']}: ISO 8608 class {payload['iso_class']}, "
        f"Gd(n0) = {payload['gd_n0_m3'] * 1e6:.4g}e-6 m³, w = {payload['waviness']:.3f} "
        f"({payload['length_m']:.1f} m at {payload['dx_m']:.4g} m"
        f"{', resampled' if payload['resampled'] else ''}; fitted over {lo:.3g}-{hi:.3g} "
        f"cycles/m{', detected' if payload['band_detected'] else ''})",
    ]
    for name, tr in payload["tracks"].items():
        lines.append(f"  {name:<6} class {tr['iso_class']}, Gd(n0) = {tr['gd_n0_m3'] * 1e6:.4g}e-6"
                     f" m³, w = {tr['waviness']:.3f}")
    if payload["plot"]:
        lines.append(f"wrote {payload['plot']}")
    return "\n".join(lines)
