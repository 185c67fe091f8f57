"""The engine's default settings, per model: step chosen, error bound, seeds/s, gradient cost.

    XLA_FLAGS=--xla_force_host_platform_device_count=2 \\
        python benchmarks/default_race.py [--seeds 256] [--duration 24] [--models ...]

For each model: the first ``simulate`` (compile, step pilot, solve) and a second one of the
same case (compiled, step remembered) are timed apart; seeds/s is the second's. The
gradient cost is ``value_and_grad`` of a mean metric with respect to two setup parameters
over the forward pass, both jitted on one device at the step the default chose (timed after
a warm-up call, ``block_until_ready``). Prints JSON; benchmarks/README.md reads it.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import equinox as eqx
import jax
import jax.numpy as jnp

import hics_jax as h
from hics_jax.engine import BatchConfig, prepare, solve_batch


def _timed(fn, *a):
    t = time.perf_counter()
    out = jax.block_until_ready(fn(*a))
    return out, time.perf_counter() - t


def race(name: str, seeds: int, duration: float, grad_seeds: int) -> dict:
    setup = h.load_setup(name)
    sc = h.ConstantSpeed(duration=duration)
    _, first = _timed(lambda: h.simulate(setup, sc, seeds, progress=False).metrics)
    res, second = _timed(lambda: h.simulate(setup, sc, seeds, progress=False))
    out = {"solver": res.solver, "step": res.step, "first_call_s": first,
           "second_call_s": second, "seeds_per_s": seeds / second, "seeds": seeds,
           "devices": len(jax.local_devices())}
    # gradient cost at the chosen discretisation
    solver = h.SolverConfig(method=res.solver, dt=res.step["step"])
    s_c, trace = prepare(setup, sc)
    cfg = BatchConfig.for_trace(trace, None, solver)
    idx, ms = jnp.arange(grad_seeds), jnp.asarray(0)
    def where(s):
        return s.vehicle.m, s.vehicle.wheelbase

    def f(p):
        s = eqx.tree_at(where, s_c, p)
        return jnp.mean(solve_batch(s, trace, idx, ms, cfg).metrics["pitch_std"])

    p0 = where(s_c)
    fwd = jax.jit(f)
    vg = jax.jit(jax.value_and_grad(f))
    for fn in (fwd, vg):
        _timed(fn, p0)
    t_f = min(_timed(fwd, p0)[1] for _ in range(3))
    t_g = min(_timed(vg, p0)[1] for _ in range(3))
    out |= {"grad_seeds": grad_seeds, "forward_s": t_f, "value_and_grad_s": t_g,
            "grad_over_forward": t_g / t_f}
    return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, default=256)
    p.add_argument("--grad-seeds", type=int, default=16)
    p.add_argument("--duration", type=float, default=24.0)
    p.add_argument("--models", default="bs19-passive-linear,bs19-passive,bs19-his")
    args = p.parse_args()
    h.enable_x64()
    out = {"load": os.getloadavg(), "models": {}}
    for name in args.models.split(","):
        out["models"][name] = race(name, args.seeds, args.duration, args.grad_seeds)
        print(json.dumps({name: out["models"][name]}), flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
