"""The axle-limited base lap against the lateral load transfer distribution (LLTD), and
against power: docs/laptime.md's LLTD tables and figure.

    python benchmarks/laptime_lltd.py [--out benchmarks/results/laptime_lltd_bs19.json]
        [--figure docs/figures/laptime_lltd.png]

bs19-passive with its ARBs split at their total (``arb_f`` × 0.05 … 1.55, ``arb_r`` the
rest) and bs19-his with its roll unit ``k_r`` × 0.25 … 8, at ``BS19_MU`` on ``fs-paper``;
each HIS with a warp unit of 0 … 1 × ``k_r`` and its roll unit's chambers split between the
axles (front × s, rear × (2 − s)); the same for the car that could be built,
fs-realistic-passive and fs-realistic-his (BS19's tyres, so the same ``μ0``); then
bs19-passive's ``d T / d P`` (``jax.grad``) and its lap at 0.8 and 1.2 × the power. Prints
and writes one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np

import hics_jax as h
from hics_jax.laptime import BS19_MU, AxleCar, build_axle_mesh, lltd_curve, run_axle_lap

# the paper's pair (its keys unprefixed, as before) and the car that could be built
CARS = {"": ("bs19-passive", "bs19-his"),
        "realistic_": ("fs-realistic-passive", "fs-realistic-his")}


def roll_split(setup, s: float):
    """The HIS with its roll unit's chambers at the front wheels × ``s`` and at the rear
    × ``2 − s`` (``area_ratios`` column 3, rows FL FR | RL RR)."""
    a = np.asarray(setup.suspension.area_ratios, float).copy()
    a[:2, 2] *= s
    a[2:, 2] *= 2.0 - s
    return dataclasses.replace(setup, suspension=dataclasses.replace(
        setup.suspension, area_ratios=jnp.asarray(a)))


def with_warp(setup, share: float):
    """The HIS with a warp unit of ``share`` times its roll unit's stiffness (the built-ins
    have none: ``k_w = 0``)."""
    k_w = jnp.asarray(share * float(setup.suspension.k_r))
    return dataclasses.replace(setup, suspension=dataclasses.replace(setup.suspension, k_w=k_w))


# warp stiffness (times k_r) and the roll unit's front/rear area split scanned on each HIS
WARP_SHARES, ROLL_SPLITS = (0.0, 0.1, 0.3, 1.0), (0.6, 1.0, 1.4)


def main() -> None:
    h.enable_x64()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="benchmarks/results/laptime_lltd_bs19.json")
    p.add_argument("--figure", default="docs/figures/laptime_lltd.png")
    args = p.parse_args()
    # the baseline (scale 1) among the splits, so that the curve shows where the car is
    splits = np.union1d(np.linspace(0.05, 1.55, 11), [1.0])
    roll_units = [0.25, 0.5, 1.0, 2.0, 4.0, 8.0]
    out = {"mu": BS19_MU}
    for prefix, (p_name, h_name) in CARS.items():
        passive, his = h.load_setup(p_name), h.load_setup(h_name)
        out[f"{prefix}passive_arb_f_split"] = lltd_curve(passive, "arb_f", splits, mu=BS19_MU,
                                                         keep_total="arb_r")
        out[f"{prefix}his_k_r"] = lltd_curve(his, "k_r", roll_units, mu=BS19_MU)
        # with the warp unit free (k_w = 0) the roll unit's split cannot move the LLTD
        out[f"{prefix}his_warp_roll_split"] = {
            f"{w:g}": lltd_curve(with_warp(his, w), roll_split, ROLL_SPLITS, mu=BS19_MU)
            for w in WARP_SHARES}
    passive = h.load_setup("bs19-passive")
    car = dataclasses.replace(AxleCar.from_setup(passive), mu=jnp.asarray(BS19_MU))
    mesh = build_axle_mesh(car, "fs-paper")
    lap = jax.jit(lambda p: run_axle_lap(dataclasses.replace(car, power=p), mesh).lap_time)
    out["dT_dpower_s_per_kW"] = float(jax.grad(lap)(car.power)) * 1e3
    for f in (0.8, 1.0, 1.2):
        out[f"power_x{f:g}"] = float(lap(f * car.power))
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7.7, 4.5))
        curves = []
        for prefix, (p_name, h_name) in CARS.items():
            curves += [(f"{prefix}passive_arb_f_split",
                        f"{p_name}: arb_f/arb_r split at their total"),
                       (f"{prefix}his_k_r", f"{h_name}: roll unit k_r x0.25 ... x8")]
        for j, ((key, label), style) in enumerate(zip(curves, ("o-", "s-", "o--", "s--"),
                                                          strict=True)):
            rows = out[key]
            x = [r["lltd_front"] for r in rows]
            y = [r["lap_time_s"] for r in rows]
            ax.plot(x, y, style, ms=4, label=label)
            base = next(r for r in rows if r["scale"] == 1.0)
            ax.plot(base["lltd_front"], base["lap_time_s"], "k*", ms=9,
                    label="the car as built (scale 1)" if j == 0 else None)
            if key.endswith("split"):  # the optimum of each ARB split
                i = int(np.argmin(y))
                ax.annotate(f"{y[i]:.3f} s at {x[i]:.3f}", (x[i], y[i]),
                            textcoords="offset points", xytext=(45, -10 if j == 0 else 25),
                            ha="left", fontsize=8, arrowprops={"arrowstyle": "-", "lw": 0.5})
        ax.set_xlabel("front share of the lateral load transfer (LLTD)")
        ax.set_ylabel("axle-limited base lap, s")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.figure, dpi=100)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
