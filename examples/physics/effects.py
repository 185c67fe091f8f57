# ruff: noqa  (a measurement script for docs/models.md; run from the repository root)
"""Metric effect of tyre damping, gravity and travel stops on the paper's case (§9.5)."""

import dataclasses
import sys

import equinox as eqx
import numpy as np

import hics_jax

hics_jax.enable_x64()
seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 16
cases = [("25 m/s A", hics_jax.ConstantSpeed()), ("lap A", hics_jax.Lap(track="fs-paper"))]
keys = ("bounce_rms", "roll_rms", "pitch_rms", "wheel_road_FL_rms", "tyre_load_FL_std", "contact_loss_FL", "tyre_load_FL_min", "travel_FL_max", "bump_stop_FL")
def row(tag, r):
    m = {k: np.asarray(v) for k, v in r.metrics.items()}
    print(tag, " ".join(f"{k}={m[k].mean():.5g}" for k in keys), f"min_of_min={m['tyre_load_FL_min'].min():.0f}", flush=True)
for name in ("bs19-passive", "bs19-his"):
    base = hics_jax.load_setup(name)
    for cname, sc in cases:
        for ct in (0.0, 100.0, 500.0):
            v = eqx.tree_at(lambda v: (v.c_tf, v.c_tr), base.vehicle, (np.asarray(ct), np.asarray(ct)))
            row(f"{name} {cname} c_t={ct:g}", hics_jax.simulate(eqx.tree_at(lambda s: s.vehicle, base, v), sc, seeds=seeds))
        row(f"{name} {cname} gravity off", hics_jax.simulate(dataclasses.replace(base, body_gravity=False), sc, seeds=seeds))
        st = hics_jax.TravelStops.symmetric(gap_bump=0.025, rate_bump=1e5, gap_droop=0.025, rate_droop=1e5, ramp=0.005)
        row(f"{name} {cname} stops ±25mm 100N/mm", hics_jax.simulate(dataclasses.replace(base, stops=st), sc, seeds=seeds))
