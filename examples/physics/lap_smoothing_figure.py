# ruff: noqa  (a measurement script for docs/models.md; run from the repository root)
"""docs/figures/lap_smoothing.png: the raw and the smoothed fs-paper lap (docs/inputs.md)."""

import numpy as np

import hics_jax

hics_jax.enable_x64()
from matplotlib.figure import Figure

from hics_jax.inputs import largest_jerk, simulate_lap

v = hics_jax.load_vehicle("bs19")
raw = simulate_lap(v, "fs-paper", transition_length=0.0, jerk_time=0.0)
new = simulate_lap(v, "fs-paper")
fig = Figure(figsize=(10, 8), layout="constrained")
axs = fig.subplots(3, 1, sharex=True)
for lap, lab, st in ((raw, f"raw arcs and straights ({raw.lap_time:.2f} s)", "-"), (new, f"clothoids 4 m + jerk-limited speed, 0.2 s ({new.lap_time:.2f} s)", "-")):
    tr = lap.trace
    t = np.asarray(tr.t)
    axs[0].plot(t, np.asarray(tr.a_lat), st, lw=1, label=lab)
    axs[1].plot(t, np.asarray(tr.a_long), st, lw=1)
    axs[2].plot(t[:-1], np.abs(np.diff(np.asarray(tr.a_long))) / tr.dt, st, lw=1)
axs[0].set_ylabel("a_lat, m/s²"); axs[1].set_ylabel("a_long, m/s²"); axs[2].set_ylabel("|da_long/dt|, m/s³")
axs[2].set_yscale("log"); axs[2].set_ylim(1e-1, 1e4); axs[2].set_xlabel("t, s"); axs[0].legend(loc="lower left", fontsize=8)
for a in axs: a.grid(alpha=0.3)
jr, jn = largest_jerk(raw.trace), largest_jerk(new.trace)
fig.suptitle(f"fs-paper lap: largest jerk a_lat {jr['a_lat'][0]:.0f} → {jn['a_lat'][0]:.0f} m/s³, a_long {jr['a_long'][0]:.0f} → {jn['a_long'][0]:.0f} m/s³")
fig.savefig("docs/figures/lap_smoothing.png", dpi=110)
print(jr, jn, raw.lap_time, new.lap_time)
