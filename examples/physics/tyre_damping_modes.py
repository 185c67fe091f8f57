# ruff: noqa  (a measurement script for docs/models.md; run from the repository root)
"""Mode damping ratios against tyre damping, and the gravity term's mode shifts (§9.2, §9.4)."""

import dataclasses

import equinox as eqx
import jax.numpy as jnp

import hics_jax

hics_jax.enable_x64()
from hics_jax import models

for name in ("bs19-passive", "bs19-his"):
    base = hics_jax.load_setup(name)
    for ct in (0.0, 100.0, 500.0):
        v = eqx.tree_at(lambda v: (v.c_tf, v.c_tr), base.vehicle, (jnp.asarray(ct), jnp.asarray(ct)))
        s = eqx.tree_at(lambda s: s.vehicle, base, v)
        ms = models.modes(s)
        print(name, ct, [(m.label, round(m.frequency_hz, 3), round(m.damping_ratio, 4)) for m in ms])
    for flag in (True, False):
        ms = models.modes(dataclasses.replace(base, body_gravity=flag))
        print(name, "gravity", flag, [(m.label, round(m.frequency_hz, 3), round(m.damping_ratio, 4)) for m in ms if m.label in ("bounce","roll","pitch")])
