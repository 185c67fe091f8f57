"""``hics frf SETUP [SETUP2] --out DIR``: road-to-response transmissibility figures."""

from __future__ import annotations

import argparse
from pathlib import Path

from .._errors import InputError

NAME = "frf"
HELP = ("draw the road-to-body, wheel-road and tyre-load transmissibilities (0.5-30 Hz) of one "
        "or two setups, modes marked")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("setups", metavar="SETUP", nargs="+", help="one or two setups (name or TOML)")
    p.add_argument("--out", required=True,
                   help="directory for frf_body.png, frf_wheel.png and frf.csv")
    p.add_argument("--points", type=int, default=400, help="frequencies, log-spaced (default 400)")


def run(args: argparse.Namespace) -> dict:
    import numpy as np

    from .. import load_setup
    from ..models import WHEELS
    from ..response import BAND_HZ, FRF_OUTPUTS, FRF_UNITS, plot_frf, transmissibility

    if len(args.setups) > 2:
        raise InputError(f"SETUP: give one or two setups, got {len(args.setups)}")
    if not 10 <= args.points <= 100_000:
        raise InputError(f"--points: must be between 10 and 100000, got {args.points}")
    setups = [load_setup(s) for s in args.setups]
    f = np.geomspace(*BAND_HZ, args.points)
    results = [transmissibility(s, f) for s in setups]
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"--out: cannot create {out} ({err})") from None
    files = [
        str(plot_frf(results, out / "frf_body.png", ("bounce", "roll", "pitch"))),
        str(plot_frf(results, out / "frf_wheel.png", ("wheel_road", "tyre_load"))),
    ]
    cols, names = [f], ["f_hz"]
    for k, tr in enumerate(results):
        for name in FRF_OUTPUTS:
            for j, w in enumerate(WHEELS):
                cols.append(tr.gains[name][:, j])
                names.append(f"s{k + 1}_{name}_{w}")
    np.savetxt(out / "frf.csv", np.column_stack(cols), delimiter=",", header=",".join(names),
               comments="", fmt="%.10g")
    files.append(str(out / "frf.csv"))
    return {
        "setups": [s.name for s in setups],
        "band_hz": list(BAND_HZ),
        "units": FRF_UNITS,
        "files": files,
        "csv_columns": "f_hz, then s<k>_<output>_<wheel> for setup k (gains |output/road|)",
        "peak_frequency_hz": {tr.setup: tr.peaks() for tr in results},
        "modes": {tr.setup: [m.as_json() for m in tr.modes] for tr in results},
    }


def render(payload: dict) -> str:
    lines = [f"transmissibility of {' and '.join(payload['setups'])}, "
             f"{payload['band_hz'][0]}-{payload['band_hz'][1]} Hz"]
    for name, pk in payload["peak_frequency_hz"].items():
        lines.append(f"  {name}: peak f [Hz] " + ", ".join(
            f"{o} {v['FL']:.2f}" for o, v in pk.items()) + " (road under FL)")
    lines += [f"wrote {f}" for f in payload["files"]]
    return "\n".join(lines)
