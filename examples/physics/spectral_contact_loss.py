# ruff: noqa  (a measurement script for docs/models.md; run from the repository root)
"""Bilateral contact loss against the spectral Gaussian prediction (docs/models.md §9.1)."""

import time

import numpy as np
from scipy.stats import norm

import hics_jax

hics_jax.enable_x64()
from hics_jax.engine import spectral_prediction

s = hics_jax.load_setup("bs19-passive-linear")
road = hics_jax.RoadSpec(iso_class="C")
for dur, n in ((8.0, 16), (24.0, 32)):
    sc = hics_jax.ConstantSpeed(duration=dur)
    p = spectral_prediction(s, sc, road)
    f0 = np.asarray(hics_jax.models.build_model(s).static_load)
    t0=time.time()
    r = hics_jax.simulate(s, sc, seeds=n, road=road)
    for i, w in enumerate(("FL","FR","RL","RR")):
        q = p[f"tyre_load_{w}"]
        mu = np.sqrt(max(q["rms2"] - q["std2"], 0.0))
        pl = norm.cdf(-(f0[i] + mu) / q["std"])
        pst = norm.cdf(-(f0[i] + mu) / q["std_stationary"])
        cl = np.asarray(r.metrics[f"contact_loss_{w}"])
        print(dur, w, "spectral P(lift) =", round(pl,4), "stationary", round(pst,4), "MC mean", round(cl.mean(),4), "+-", round(1.96*cl.std(ddof=1)/np.sqrt(n),4), "mu", round(mu,1), "sigma", round(q["std"],1), round(time.time()-t0,1))
