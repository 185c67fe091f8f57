# ruff: noqa  (a measurement script for docs/models.md; run from the repository root)
"""Contact loss and minimum tyre loads, linear vs unilateral tyres (docs/models.md §9.1)."""

import dataclasses
import sys
import time

import numpy as np

import hics_jax

hics_jax.enable_x64()
from hics_jax import Tyre

seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 8
laws = {"linear": Tyre(), "unilateral-smooth": Tyre(contact="unilateral", law="smooth"),
        "unilateral-exact": Tyre(contact="unilateral", law="exact")}
cases = [("lap A", hics_jax.Lap(track="fs-paper"), hics_jax.RoadSpec()),
         ("25 m/s A", hics_jax.ConstantSpeed(), hics_jax.RoadSpec()),
         ("25 m/s C", hics_jax.ConstantSpeed(), hics_jax.RoadSpec(iso_class="C"))]
for name in ("bs19-passive", "bs19-his"):
    base = hics_jax.load_setup(name)
    for cname, sc, road in cases:
        for lname, tyre in laws.items():
            if lname == "unilateral-exact" and cname != "25 m/s C":
                continue
            t0 = time.time()
            r = hics_jax.simulate(dataclasses.replace(base, tyre=tyre), sc, seeds=seeds, road=road)
            m = {k: np.asarray(v) for k, v in r.metrics.items()}
            cl = " ".join(f"{w}={m['contact_loss_'+w].mean():.4f}" for w in ("FL","FR","RL","RR"))
            mn = " ".join(f"{w}={m['tyre_load_'+w+'_min'].min():.0f}" for w in ("FL","FR","RL","RR"))
            tr = " ".join(f"{w}={1e3*m['travel_'+w+'_max'].max():.1f}" for w in ("FL","FR","RL","RR"))
            print(f"{name:13s} {cname:9s} {lname:18s} loss[{cl}] minload[{mn}] travel_mm[{tr}] bounce_rms={m['bounce_rms'].mean():.5f} tyreFL_rms={m['tyre_load_FL_rms'].mean():.1f} ok={int(r.ok.sum())} ({time.time()-t0:.0f}s)", flush=True)
