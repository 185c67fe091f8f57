# ruff: noqa  (a measurement script for docs/models.md; run from the repository root)
"""Static squat at 25 m/s and the size of the gravity term (docs/models.md §9.3, §9.4)."""

import jax.numpy as jnp
import numpy as np

import hics_jax

hics_jax.enable_x64()
from hics_jax import models

for name in ("bs19-passive","bs19-his"):
    s = hics_jax.load_setup(name); m = models.build_model(s)
    loads = models.generalized_loads(s.vehicle, 25.0, 0.0, 0.0)
    q = models.static_equilibrium(m, jnp.zeros(4), loads)
    print(name, "bounce mm", round(1e3*float(q[0]),2), "station compression mm", np.round(1e3*np.asarray(m.D@q),2), "K11", round(float(m.K[1,1])), "K22", round(float(m.K[2,2])), "g", np.round(np.asarray(models.gravity_stiffness(s))[1:3],1))
    # effective roll/pitch stiffness with wheels free (static condensation)
    K = np.asarray(m.K); kb = K[:3,:3] - K[:3,3:] @ np.linalg.solve(K[3:,3:], K[3:,:3])
    print("  condensed body stiffness roll", round(kb[1,1]), "pitch", round(kb[2,2]), f"gravity share roll {100*659.6/(kb[1,1]+659.6):.2f}% pitch {100*887.7/(kb[2,2]+887.7):.2f}%")
