# ruff: noqa  (a measurement script for docs/models.md; run from the repository root)
"""Engine contact metrics against the numpy/DOP853 event reference (docs/models.md §9.1)."""

import dataclasses
import sys
import time

import numpy as np

import hics_jax

sys.path.insert(0, "tests")
hics_jax.enable_x64()
from reference_car import run

from hics_jax.inputs import iso8608_road

dur = float(sys.argv[1]); seeds = int(sys.argv[2])
base = hics_jax.load_setup("bs19-passive-linear")
road_spec = hics_jax.RoadSpec(iso_class="C")
for contact in ("linear", "unilateral"):
    tyre = hics_jax.Tyre(contact=contact, law="exact")
    s = dataclasses.replace(base, tyre=tyre)
    r = hics_jax.simulate(s, hics_jax.ConstantSpeed(duration=dur), seeds=seeds, road=road_spec)
    sm = dataclasses.replace(base, tyre=hics_jax.Tyre(contact=contact, law="smooth"))
    rs = hics_jax.simulate(sm, hics_jax.ConstantSpeed(duration=dur), seeds=seeds, road=road_spec) if contact == "unilateral" else None
    for k in range(seeds):
        road = iso8608_road(k, length=25.0 * dur + 10.0, iso_class="C", dx=0.05, master_seed=0)
        t0 = time.time()
        frac, mn = run(s, road, 25.0, dur, contact)
        eng = [float(r.metrics[f"contact_loss_{w}"][k]) for w in ("FL","FR","RL","RR")]
        emin = [float(r.metrics[f"tyre_load_{w}_min"][k]) for w in ("FL","FR","RL","RR")]
        line = f"{contact:10s} seed {k}: ref loss {np.round(frac,5).tolist()} engine {np.round(eng,5).tolist()} | ref min {np.round(mn,1).tolist()} engine {np.round(emin,1).tolist()} ({time.time()-t0:.0f}s)"
        if rs is not None:
            line += f" | smooth engine loss FL {float(rs.metrics['contact_loss_FL'][k]):.5f}"
        print(line, flush=True)
