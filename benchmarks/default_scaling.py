"""Issue 14: the engine's default settings across batch sizes and device counts.

For each built-in setup and each device count, in a subprocess of its own (the device count
is fixed when JAX starts, and the peak RSS is then that configuration's):

- the first call at each batch (compile, the step pilot at the first batch, the run) and the
  second call of the same case (compiled, step remembered), timed with
  ``block_until_ready``; a batch is ``chunk_size``: the seeds of one compiled call;
- seeds/s from the second call, over ``max(batch, --min-seeds)`` seeds;
- the peak RSS after each batch (``VmHWM``, reset before each batch where the kernel allows);
- FLOPs per step: XLA's ``cost_analysis()`` of the engine's batch-last vector field per seed,
  times four stages, plus the method's own linear algebra counted by hand (RK4: the stage
  sums, ``_machine.RK4_COMBINE``; Lawson RK4: also ten ``(14, 14) @ (14,)`` products; for
  ``linear-rk4``, XLA's count of one whole compiled step instead), and per seed at the chosen
  step; the fraction of the CPU's peak by ``_machine.machine()``.

``--big N`` adds one run of N seeds at the default chunking (256) on the most devices, for the
first model only (a chunk of 65,536 would hold 25 GB of roads: the engine never takes one).

    python benchmarks/default_scaling.py --batches 1,256,4096 --big 65536 \\
        --models bs19-passive-linear,bs19-passive,bs19-his --devices 1,2

Writes ``results/default_scaling.json`` (``--out``) and prints one JSON line per measurement.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
LAWSON_MATVECS = 10  # (14, 14) @ (14,) products per Lawson RK4 step (engine/_lawson.py)


def _batch_state(setup, B: int, drive: bool = False):
    """The engine's ``(args, y0)`` for ``B`` seeds of ``setup`` on the paper's road, batch last
    (``drive``: the vehicle as the engine's solve holds it, :func:`hics_jax.engine.drive`)."""
    import jax.numpy as jnp

    import hics_jax as h
    from hics_jax import engine as E
    from hics_jax.models import build_model

    setup_c, man = E.prepare(setup, h.ConstantSpeed())
    st = E.BatchConfig.for_trace(man, None, h.SolverConfig(method="rk4"))
    roads = E.make_roads(jnp.arange(B), jnp.asarray(0), st, jnp.float64)
    model = build_model(setup_c)
    veh = E.drive(setup_c.vehicle) if drive else setup_c.vehicle
    x0, ref = E.initial_batch(model, veh, man, roads)
    args = (model, veh, man, roads, ref)
    y0 = (x0, jnp.zeros((2, len(E.OUTPUTS), B)),
          E.track_start(E.observe_contact(jnp.zeros(()), x0, args)))
    return args, y0


def _flops(jitted, *example, per: int) -> float:
    """XLA's ``cost_analysis()`` FLOPs of ``jitted`` at ``example``, divided by ``per``."""
    ca = jitted.lower(*example).compile().cost_analysis()
    ca = ca[0] if isinstance(ca, list | tuple) else ca
    return float(ca["flops"]) / per


def _field_flops(setup, B: int = 256) -> float:
    """XLA's FLOPs for one evaluation of the engine's batch-last vector field, per seed."""
    import jax
    import jax.numpy as jnp

    from hics_jax.engine import vector_field

    args, y0 = _batch_state(setup, B)
    f = jax.jit(lambda t, y, a: vector_field(t, y, a))
    return _flops(f, jnp.asarray(1.0), y0, args, per=B)


def _linear_step_flops(setup, h_step: float, B: int = 256) -> float:
    """XLA's FLOPs for one step of ``linear-rk4`` (the propagator product, the road at two
    points, the outputs, the integrals and the contact tracking), per seed; the step's maps
    are precomputed, as the engine does for a fixed step."""
    import diffrax
    import jax
    import jax.numpy as jnp

    import hics_jax as h
    from hics_jax.engine import solver_for, vector_field

    args, y0 = _batch_state(setup, B, drive=True)
    term = diffrax.ODETerm(vector_field)
    solver = solver_for(h.SolverConfig(method="linear-rk4"), args[0], jnp.asarray(h_step))
    t0, t1 = jnp.asarray(0.0), jnp.asarray(h_step)
    state = solver.init(term, t0, t1, y0, args)
    f = jax.jit(lambda y, s: solver.step(term, t0, t1, y, args, s, False)[0])
    return _flops(f, y0, state, per=B)


def child(args) -> None:
    import jax

    sys.path.insert(0, str(HERE))
    import _machine as T

    import hics_jax as h

    h.enable_x64()
    mach = T.machine()
    n_dev = len(jax.local_devices())
    setup = h.load_setup(args.model)
    sc = h.ConstantSpeed(duration=args.duration)
    out = {"model": args.model, "devices": n_dev, "duration_s": args.duration,
           "machine": mach, "batches": {}}
    for i, b in enumerate(args.batches):
        n = max(b, args.min_seeds)
        T.reset_hwm()
        t0 = time.perf_counter()
        res = h.simulate(setup, sc, n, chunk_size=b, progress=False)
        jax.block_until_ready(res.metrics["bounce_rms"])
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = h.simulate(setup, sc, n, chunk_size=b, progress=False)
        jax.block_until_ready(res.metrics["bounce_rms"])
        second = time.perf_counter() - t0
        row = {"seeds": n, "first_call_s": first, "second_call_s": second,
               "seeds_per_s": n / second, "peak_rss_mib": T.hwm_mib(),
               "ok": int(res.ok.sum()), "pilot_in_first": i == 0}
        out["batches"][str(b)] = row
        out["solver"], out["step"] = res.solver, res.step
        print(json.dumps({args.model: {n_dev: {b: row}}}), flush=True)
    if args.big:
        T.reset_hwm()
        t0 = time.perf_counter()
        res = h.simulate(setup, sc, args.big, progress=False)
        jax.block_until_ready(res.metrics["bounce_rms"])
        wall = time.perf_counter() - t0
        out["big"] = {"seeds": args.big, "chunk_size": 256, "wall_s": wall,
                      "seeds_per_s": args.big / wall, "peak_rss_mib": T.hwm_mib(),
                      "ok": int(res.ok.sum())}
        print(json.dumps({args.model: {n_dev: {"big": out["big"]}}}), flush=True)
    if out["solver"] == "linear-rk4":  # one product a step, not four field evaluations
        field = None
        per_step = _linear_step_flops(setup, out["step"]["step"])
    else:
        field = _field_flops(setup)
        per_step = 4 * field + T.RK4_COMBINE
    if out["solver"].startswith("lawson"):
        per_step += LAWSON_MATVECS * 2 * 14 * 14
    steps = round(args.duration / out["step"]["step"])
    per_seed = per_step * steps
    best = max(r["seeds_per_s"] for r in out["batches"].values())
    out["flops"] = {"field_xla_per_seed": field, "per_step": per_step, "steps_per_seed": steps,
                    "per_seed": per_seed, "best_gflops": best * per_seed / 1e9,
                    "fraction_of_peak": best * per_seed / mach["peak_flops"],
                    "peak_formula": mach["peak_formula"], "peak_flops": mach["peak_flops"]}
    print(json.dumps({"result": out}), flush=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default="bs19-passive-linear,bs19-passive,bs19-his")
    ap.add_argument("--devices", default="1,2")
    ap.add_argument("--batches", default="1,256,4096")
    ap.add_argument("--min-seeds", type=int, default=8, help="seeds timed at small batches")
    ap.add_argument("--duration", type=float, default=24.0)
    ap.add_argument("--big", type=int, default=0, help="one run of this many seeds (0: none)")
    ap.add_argument("--out", default=str(HERE / "results" / "default_scaling.json"))
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--model", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    args.batches = [int(b) for b in args.batches.split(",")]
    if args.child:
        child(args)
        return
    results = []
    devices = [int(d) for d in args.devices.split(",")]
    for k, name in enumerate(args.models.split(",")):
        for nd in devices:
            env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={nd}")
            big = args.big if (k == 0 and nd == max(devices)) else 0
            cmd = [sys.executable, __file__, "--child", "--model", name, "--batches",
                   ",".join(map(str, args.batches)), "--min-seeds", str(args.min_seeds),
                   "--duration", str(args.duration), "--big", str(big)]
            p = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if p.returncode != 0:
                print(p.stderr[-3000:], file=sys.stderr)
                raise SystemExit(p.returncode)
            for line in p.stdout.splitlines():
                msg = json.loads(line)
                if "result" in msg:
                    results.append(msg["result"])
                else:
                    print(line, flush=True)
    Path(args.out).write_text(json.dumps({"load_avg_end": os.getloadavg(),
                                          "runs": results}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
