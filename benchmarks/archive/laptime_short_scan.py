"""The converged axle lap on the 70 m test track at small offsets of one parameter, at two
fixed-point tolerances: why ``arb_f``'s central differences at 1% and 0.25% miss the
implicit gradient there (the lap turns within 1% of the setup).

    python benchmarks/archive/laptime_short_scan.py arb_f bs19-passive 1e-6,1e-10

Writes ``benchmarks/archive/results/laptime_axle_short_scan_<setup>_<param>.json``: per
tolerance, rows of (offset, mean lap over 2 seeds, ride Monte Carlos, last residual), and
prints the central differences at ±2%, ±1%, ±0.25% and ±0.0625%.
"""

import dataclasses
import json
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import hics_jax
from hics_jax.laptime import BS19_MU, AxleLapConfig, axle_lap_time

ROOT = Path(__file__).resolve().parents[2]
TRACK = str(ROOT / "tests" / "data" / "short-axle.toml")
OFFSETS = (-0.02, -0.01, -0.0025, -0.000625, 0.0, 0.000625, 0.0025, 0.01, 0.02)


def main() -> None:
    hics_jax.enable_x64()
    param, name = sys.argv[1], sys.argv[2]
    tols = [float(x) for x in sys.argv[3].split(",")]
    s = hics_jax.load_setup(name)
    lap = dataclasses.replace(s.vehicle.lapsim, mu=np.asarray(BS19_MU))
    s = dataclasses.replace(s, vehicle=dataclasses.replace(s.vehicle, lapsim=lap))
    v0 = float(getattr(s.suspension, param))
    out = {}
    for tol in tols:
        cfg = AxleLapConfig(tol=tol, max_iterations=40).with_held_grids(s, TRACK)
        rows = []
        for e in OFFSETS:
            r = axle_lap_time(dataclasses.replace(s, suspension=dataclasses.replace(
                s.suspension, **{param: jnp.asarray(v0 * (1 + e))})), TRACK, 2, config=cfg)
            rows.append((e, float(jnp.mean(r.lap_time_s)), int(r.iterations),
                         float(r.residual_s)))
            print(tol, rows[-1], flush=True)
        lapd = {e: lap for e, lap, _, _ in rows}
        for h in (0.02, 0.01, 0.0025, 0.000625):
            print(f"tol {tol:g} CD ±{h:g}: {(lapd[h] - lapd[-h]) / (2 * h * v0):.5e} per unit",
                  flush=True)
        out[str(tol)] = rows
    path = ROOT / "benchmarks" / "archive" / "results" / \
        f"laptime_axle_short_scan_{name.replace('-', '_')}_{param}.json"
    path.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
