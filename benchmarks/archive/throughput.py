"""Throughput of the engine against its peers and against the CPU's FLOP peak (issue 6).

The paper's constant-speed case (24 s at 25 m/s, ISO class A), both models, float64, the
engine's default solver (fixed-step RK4 at its automatic step). In one run, interleaved, on
the same machine:

- engine seeds/s at batch 1, 16, 256, 4096, on 1 and on 2 JAX CPU devices; compile time on
  its own; peak resident memory per configuration (VmHWM, reset before each);
- scipy ``solve_ivp`` RK45, one seed at a time, NumPy vector field, the loosest rtol that
  meets the accuracy bar (searched on a ladder at 24 s);
- a Numba ``njit``/``prange`` fixed-step RK4 over seeds on both cores, same step;
- ratios engine/peer (throughput ratios, i.e. peer time over engine time), median and
  spread (min–max) over the repeats;
- FLOPs per step and per seed (XLA cost analysis of the engine's batch-last vector field,
  plus an analytic count), the CPU peak from lscpu/cpuinfo, the achieved fraction;
- the before/after ladder (benchmarks/archive/engine_variants.py): the old engine
  ("before": per-seed roads, vmapped ``(B, 14)`` field, tableau RK4), then + shared road
  table, + batch-last state, + unrolled RK4 = the engine; every rung checked against the
  engine's metrics, then timed interleaved on 1 and 2 devices under one harness; speedup =
  before / engine;
- cost of value_and_grad over 64 seeds for two diffrax adjoints;
- peak RSS of a 10,000-seed run, in a subprocess.

Accuracy bar: every RMS metric within 0.1% of a tight reference (diffrax Dopri8, rtol 1e-11)
on the same seeds; each peer is validated against it before it is timed.

    python benchmarks/archive/throughput.py            # full run (~15 min on 2 cores)
    python benchmarks/archive/throughput.py --quick    # < 5 min, shorter timing runs
    python benchmarks/archive/throughput.py --smoke    # < 2 min, CI: the scripts still work
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import argparse
import datetime
import functools
import json
import subprocess
import sys
import time
import types
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

HERE = Path(__file__).resolve().parent
# archived: _problem.py (the maintained peers) is one folder up
sys.path[:0] = [str(HERE), str(HERE.parent)]

import _problem as P  # noqa: E402
import engine_variants as EV  # noqa: E402
from _machine import RK4_COMBINE, hwm_mib, machine, reset_hwm  # noqa: E402

import hics_jax as h  # noqa: E402

h.enable_x64()
from hics_jax.engine import _simulate as S  # noqa: E402

MODELS = ("bs19-passive", "bs19-his")
BAR = 1e-3
REF_CFG = dict(method="dopri8", rtol=1e-11, atol=1e-13, dt=1e-4, max_steps_per_second=400_000)
RTOL_LADDER = (1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6)


def log(*a):
    print(*a, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- machine
# machine(), reset_hwm(), hwm_mib(): benchmarks/_machine.py (default_scaling.py uses them too)


def spread(xs) -> dict:
    xs = [float(x) for x in xs]
    return {"median": float(np.median(xs)), "min": min(xs), "max": max(xs), "n": len(xs),
            "all": xs}


# ----------------------------------------------------------------------------- engine


# The engine's a-priori RK4 step (no pilot): what the ladder's rungs and the Numba peer take.
A_PRIORI = h.SolverConfig(method="rk4", metric_tol=None)


def engine_run(name, B, duration, devices, seeds=None, solver=None):
    setup = P.bench_setup(name)
    idx = np.arange(B) if seeds is None else np.asarray(seeds)
    t0 = time.perf_counter()
    res = h.simulate(setup, h.ConstantSpeed(duration=duration), seeds=idx, chunk_size=len(idx),
                     devices=devices, progress=False, **({} if solver is None else
                                                         {"solver": solver}))
    jax.block_until_ready(res.metrics)
    return time.perf_counter() - t0, res


def reference(name, seeds, cache_path: Path, fresh: bool, road_len: float) -> np.ndarray:
    """(S, 30) metrics of the tight reference, cached on disk (slow: ~15 s per seed)."""
    cache = json.loads(cache_path.read_text()) if cache_path.exists() else {}
    key = (f"{name}|24.0|road {road_len:.6f}|{','.join(map(str, seeds))}|"
           f"{json.dumps(REF_CFG, sort_keys=True)}")
    if key in cache and not fresh:
        return np.asarray(cache[key])
    log(f"reference {name} seeds {list(seeds)} (dopri8 rtol 1e-11) ...")
    res = h.simulate(P.bench_setup(name), h.ConstantSpeed(), seeds=np.asarray(seeds),
                     solver=h.SolverConfig(**REF_CFG), devices=1, progress=False)
    assert bool(res.ok.all()), "reference solve failed"
    m = P.engine_metrics(res)
    cache[key] = m.tolist()
    cache_path.write_text(json.dumps(cache, indent=1))
    return m


def rel_err(m, ref) -> dict:
    e = np.abs(m / ref - 1.0)
    return {"max_all": float(np.nanmax(e)), "max_rms": float(np.nanmax(e[..., P.RMS_COLS]))}


# ----------------------------------------------------------------------------- FLOPs


def field_flops(name, layout="soa") -> dict:
    """XLA's count for one evaluation of a vector field, per seed.

    ``"soa"``: the engine's field on a batch-last state with a shared :class:`RoadBatch`;
    ``"aos"``: the old engine's per-seed field vmapped over ``(B, 14)`` with per-seed roads.
    """
    from hics_jax.inputs import road_batch

    setup_c, man = S.prepare(P.bench_setup(name), h.ConstantSpeed())
    st = P.static_config(setup_c, man)
    B = 256
    roads = jax.jit(jax.vmap(lambda i: S._make_road(i, 0, st, jnp.float64)))(jnp.arange(B))
    model = h.models.build_model(setup_c)
    veh = setup_c.vehicle
    x0, ref = jax.vmap(lambda r: S._initial(model, veh, man, r))(roads)
    t = jnp.asarray(1.0)
    if layout == "soa":
        f = jax.jit(lambda t, x, a, rb, r: EV._field(t, (x, a), (model, veh, man, rb, r)))
        lowered = f.lower(t, x0.T, jnp.zeros((2, 15, B)), road_batch(roads), ref.T)
    else:
        f = jax.jit(lambda t, x, a, rd, r: EV._aos_field(t, (x, a), (model, veh, man, rd, r)))
        lowered = f.lower(t, x0, jnp.zeros((B, 2, 15)), roads, ref)
    ca = lowered.compile().cost_analysis()
    ca = ca[0] if isinstance(ca, list | tuple) else ca
    return {"xla_flops": ca["flops"] / B, "xla_transcendentals": ca.get("transcendentals", 0) / B,
            "xla_bytes": ca["bytes accessed"] / B}


def analytic_field_flops(kind: str) -> dict:
    """Hand count of one vector-field evaluation per seed (+, -, *, /, sqrt each 1 flop).

    The engine computes ``P (D q')`` and ``Dᵀ (Pᵀ f)`` as two products each (passive: P is
    diagonal but stored dense), so it does more than the minimum ``(P D) q'``.
    """
    road = 2 * (4 + 12 + 2 * (2 + 7 + 8 + 2))  # per axle: u, floor, tau, t², t³; basis; 2 tracks
    e_dot = 4 * 7 * 2 + 4 * 4 * 2  # D q' then P (.)
    damper = 4 * 30  # 3 sqrt, 2 div, ~25 mul/add per element (λ = 1 smooth law)
    f_damp = 4 * 4 * 2 + 7 * 4 * 2  # Pᵀ f then Dᵀ (.)
    elastic = 7 * 7 * 2 + 7 * 3 + 4 * 5 + 7  # -K q, sums, tyre forces, / m
    outputs = 4 + 4 * 5 + 15 + 15  # q_w - y, tyre loads, - ref, squares
    total = road + e_dot + damper + f_damp + elastic + outputs
    return {"road": road, "e_dot": e_dot, "damper": damper, "f_damp": f_damp,
            "elastic": elastic, "outputs": outputs, "total": total}




# ----------------------------------------------------------------------------- gradient


def gradient_cost(name, seeds, duration, repeats, alt=True) -> dict:
    """value_and_grad / forward time over `seeds` for two adjoints (1 device)."""
    import diffrax
    import equinox as eqx

    orig = S.diffrax
    out = {}
    setup = P.bench_setup(name)
    sc = h.ConstantSpeed(duration=duration)

    def loss(s):
        res = h.simulate(s, sc, seeds=seeds, chunk_size=seeds, devices=1, progress=False)
        return jnp.mean(res.metrics["bounce_rms"]) + 1e-3 * jnp.mean(
            res.metrics["tyre_load_FL_rms"])

    adjoints = {
        "RecursiveCheckpointAdjoint (default)": diffrax.RecursiveCheckpointAdjoint(),
        "DirectAdjoint": diffrax.DirectAdjoint(),
    }
    if not alt:
        adjoints.pop("DirectAdjoint")
    try:
        for label, adj in adjoints.items():

            class _Proxy:  # S.diffrax with diffeqsolve(..., adjoint=adj); the rest as is
                def __getattr__(self, k, adj=adj):
                    if k == "diffeqsolve":
                        return functools.partial(diffrax.diffeqsolve, adjoint=adj)
                    return getattr(diffrax, k)

            S.diffrax = _Proxy()
            S._compiled_solve.cache_clear()
            # h.simulate cannot sit under an outer jit (it reads the trace's length as a
            # Python float); its chunk function is jitted inside, and jit under grad is cached.
            fwd = loss
            vg = eqx.filter_value_and_grad(loss)
            try:
                t0 = time.perf_counter()
                v0 = jax.block_until_ready(fwd(setup))
                c_fwd = time.perf_counter() - t0
                t0 = time.perf_counter()
                v1, g = jax.block_until_ready(vg(setup))
                c_vg = time.perf_counter() - t0
                tf, tg = [], []
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    jax.block_until_ready(fwd(setup))
                    tf.append(time.perf_counter() - t0)
                    t0 = time.perf_counter()
                    jax.block_until_ready(vg(setup))
                    tg.append(time.perf_counter() - t0)
                gl = np.concatenate([np.ravel(np.asarray(x)) for x in jax.tree_util.tree_leaves(g)
                                     if hasattr(x, "dtype")
                                     and jnp.issubdtype(x.dtype, jnp.floating)])
                out[label] = {
                    "forward_s": spread(tf), "value_and_grad_s": spread(tg),
                    "ratio": spread(np.array(tg) / np.array(tf)),
                    "first_call_s": {"forward": c_fwd, "value_and_grad": c_vg},
                    "value": float(v1), "forward_value": float(v0),
                    "grad_finite": bool(np.all(np.isfinite(gl))),
                    "grad_norm": float(np.linalg.norm(gl)), "peak_rss_mib": hwm_mib(),
                }
            except Exception as exc:
                import traceback

                out[label] = {"error": f"{type(exc).__name__}: {str(exc)[:300]}",
                              "where": traceback.format_exc()[-1500:]}
            log("gradient", name, label, {k: v for k, v in out[label].items() if k != "grads"})
    finally:
        S.diffrax = orig
        S._compiled_solve.cache_clear()
    return out


# ----------------------------------------------------------------------------- memory


MEM_CHILD = r"""
import os, sys, json, time, resource
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
import jax, numpy as np, hics_jax as h; h.enable_x64()
name, n, dur, chunk = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
def hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM"):
            return int(line.split()[1]) / 1024
base = hwm()
t0 = time.perf_counter()
import dataclasses
setup = dataclasses.replace(h.load_setup(name), tyre=h.Tyre(contact="linear"))  # P.bench_setup
res = h.simulate(setup, h.ConstantSpeed(duration=dur), seeds=n, chunk_size=chunk,
                 progress=False)
jax.block_until_ready(res.metrics)
el = time.perf_counter() - t0
print(json.dumps({"seeds": n, "duration_s": dur, "chunk_size": chunk,
                  "devices": len(jax.devices()), "wall_s": el, "ok": int(res.ok.sum()),
                  "rss_after_import_mib": base,
                  "peak_rss_mib": hwm(),
                  "ru_maxrss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def memory_run(name, n, duration, chunk) -> dict:
    r = subprocess.run([sys.executable, "-c", MEM_CHILD, name, str(n), str(duration), str(chunk)],
                       capture_output=True, text=True, env=os.environ.copy())
    if r.returncode:
        return {"error": r.stderr[-2000:]}
    return json.loads(r.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------------- ladder


def ladder_run(name, batches, duration, repeats) -> dict:
    """The before/after ladder of engine_variants.py at each batch, on 1 and 2 devices.

    Every rung is jitted under the same harness (``EV.variant_fn``; the engine rung calls
    the engine's ``_solve_fixed_batch``), checked against ``hics_jax.simulate``'s metrics,
    then timed interleaved over the repeats. ``speedup_Ndev`` = before / engine time per
    repeat; ``over_before_1dev`` the same for every rung on one device.
    """
    rungs = [*EV.RUNGS, *EV.CHECK]
    fns = {f"{k} {nd}dev": EV.variant_fn(name, duration, devices=nd, rung=k)
           for k in EV.RUNGS for nd in (1, 2)}
    timed = list(fns)
    # the check (rung 3 + unrolled RK4 through engine_variants' own solve): agreement only
    fns.update({f"{k} 1dev": EV.variant_fn(name, duration, rung=k) for k in EV.CHECK})
    out = {"duration_s": duration, "engine_rung": EV.ENGINE,
           "rungs": {k: EV.rung_options(k) or "hics_jax.engine._simulate._solve_fixed_batch"
                     for k in rungs},
           "agreement_vs_engine": {}, "batches": {}}
    before, engine = "before", EV.ENGINE
    for B in batches:
        idx = np.arange(B)
        # the rungs take the a-priori RK4 step, so the engine they are checked against does too
        # (its default, the pilot's step, would differ by the step's error, not by arithmetic)
        e_m = P.engine_metrics(engine_run(name, B, duration, 2, solver=A_PRIORI)[1])
        t0 = time.perf_counter()
        for k, f in fns.items():
            m = np.asarray(f(idx))  # compiles, and checks the rung
            out["agreement_vs_engine"][f"{k}@{B}"] = rel_err(m, e_m)
        log(f"ladder {name} B={B}: compiled and checked {len(fns)} fns in "
            f"{time.perf_counter() - t0:.0f} s; worst rel err "
            f"{max(v['max_all'] for v in out['agreement_vs_engine'].values()):.1e}")
        ts = {k: [] for k in timed}
        for _ in range(repeats):
            for k in timed:
                t0 = time.perf_counter()
                np.asarray(fns[k](idx))
                ts[k].append(time.perf_counter() - t0)
        scale = 24.0 / duration
        t1 = np.array(ts[f"{before} 1dev"])
        row = out["batches"][str(B)] = {
            "seeds_per_s": {k: spread([B / (t * scale) for t in v]) for k, v in ts.items()},
            "speedup_1dev": spread(t1 / np.array(ts[f"{engine} 1dev"])),
            "speedup_2dev": spread(np.array(ts[f"{before} 2dev"])
                                   / np.array(ts[f"{engine} 2dev"])),
            "over_before_1dev": {k: spread(t1 / np.array(ts[f"{k} 1dev"])) for k in EV.RUNGS},
        }
        log("ladder", name, B, {k: round(v["median"], 1) for k, v in row["seeds_per_s"].items()},
            "speedup 1dev/2dev", round(row["speedup_1dev"]["median"], 2),
            round(row["speedup_2dev"]["median"], 2))
    return out


# ----------------------------------------------------------------------------- plot


def plot(results, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=False)
    for ax, name in zip(axes, results["models"], strict=False):
        r = results["models"][name]
        bs = sorted(int(b) for b in r["engine_1dev"])
        for key, lab, st in (("engine_1dev", "engine, 1 device", "o-"),
                             ("engine_2dev", "engine, 2 devices", "s-"),
                             ("numba", "Numba prange RK4, 2 cores", "^-")):
            ax.plot(bs, [r[key][str(b)]["seeds_per_s"]["median"] for b in bs], st, label=lab)
        if "ladder" in r:
            lb = r["ladder"]["batches"]
            vb = sorted(int(b) for b in lb)
            ax.plot(vb, [lb[str(b)]["seeds_per_s"]["before 2dev"]["median"] for b in vb], "D--",
                    label="before (old engine), 2 dev")
        sp = r["scipy"]["seeds_per_s"]["median"]
        ax.plot(bs, [sp] * len(bs), "k:", label=f"scipy RK45 rtol {r['scipy']['rtol']:g}, 1 core")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("batch size (seeds per call)")
        ax.set_ylabel("seeds/s (24 s at 25 m/s)")
        ax.set_title(name)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{results['machine']['model']}, {results['machine']['cores']} cores, float64"
                 f" ({results['date'][:10]})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ----------------------------------------------------------------------------- main


CONFIGS = {
    "full": dict(batches=[1, 16, 256, 4096], dur={1: 24.0, 16: 24.0, 256: 24.0, 4096: 6.0},
                 repeats=3, ref_seeds=[0, 1], scipy_dur=24.0, scipy_seeds=2, ladder=True,
                 grad_seeds=64, grad_dur=24.0, mem=(10_000, 24.0), var_batches=[256],
                 var_dur=24.0, acc_seeds=16),
    "quick": dict(batches=[1, 16, 256], dur={1: 2.0, 16: 2.0, 256: 2.0}, repeats=2,
                  ref_seeds=[0], scipy_dur=1.0, scipy_seeds=1, ladder=False,
                  grad_seeds=64, grad_dur=1.0, mem=(2_000, 2.0), var_batches=[256],
                  var_dur=2.0, acc_seeds=4),
    # one batch: each batch size compiles every ladder rung again, on 1 and 2 devices
    "smoke": dict(batches=[4], dur={4: 0.5}, repeats=1, ref_seeds=None,
                  scipy_dur=0.2, scipy_seeds=1, ladder=False, grad_seeds=4, grad_dur=0.2,
                  mem=(64, 0.2), var_batches=[4], var_dur=0.5, acc_seeds=2),
}


def _parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter timing runs (< 5 min)")
    ap.add_argument("--smoke", action="store_true", help="tiny run that exercises every part")
    ap.add_argument("--models", nargs="*", default=list(MODELS))
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--batches", type=int, nargs="*", default=None,
                    help="override the batch sizes (each timed at 24 s, 4096+ at 6 s)")
    ap.add_argument("--scipy-seeds", type=int, default=None)
    ap.add_argument("--out", default=None, help="results JSON (default benchmarks/results/)")
    ap.add_argument("--plot", default=None,
                    help="PNG path (full run: benchmarks/archive/throughput.png)")
    ap.add_argument("--fresh-reference", action="store_true")
    ap.add_argument("--skip", nargs="*", default=[],
                    choices=["scipy", "numba", "gradient", "memory", "ladder", "variants",
                             "flops"], help="parts to leave out (variants: the ladder)")
    args = ap.parse_args()
    if "variants" in args.skip:  # the old name of the ladder
        args.skip.append("ladder")
    return args


def _run_config(args) -> tuple[str, dict, int]:
    """The mode, its sizes and the repeat count. Timing durations: engine and Numba cost is
    exactly linear in the number of fixed steps, scipy's in the number of RK45 steps (checked
    on one seed at 24 s); all figures are reported per seed of the 24 s case."""
    mode = "smoke" if args.smoke else "quick" if args.quick else "full"
    cfg = {k: (dict(v) if isinstance(v, dict) else v) for k, v in CONFIGS[mode].items()}
    repeats = args.repeats or cfg["repeats"]
    if args.batches:
        cfg["batches"] = args.batches
        cfg["dur"] = {b: cfg["dur"].get(b, 6.0 if b >= 4096 else 24.0) for b in args.batches}
    if args.scipy_seeds:
        cfg["scipy_seeds"] = args.scipy_seeds
    return mode, cfg, repeats


def _numba_compile_time(args) -> float | None:
    if "numba" in args.skip:
        return None
    t0 = time.perf_counter()
    P.numba_kernel()
    pr = P.export_model(args.models[0], duration=0.01)
    P.numba_run(pr, P.export_roads(pr, [0]))
    t = time.perf_counter() - t0
    log(f"numba compile {t:.1f} s")
    return t


def _accuracy(name, prob, r, ctx) -> None:
    """Engine, Numba and scipy against the reference on the same seeds; scipy's rtol."""
    args, cfg, mode = ctx.args, ctx.cfg, ctx.mode
    acc = r["accuracy"] = {}
    nacc = cfg["acc_seeds"]
    acc_dur = 24.0 if mode != "smoke" else 0.5
    prob_acc = P.export_model(name, duration=acc_dur)
    road_acc = P.export_roads(prob_acc, range(nacc))
    _, e_res = engine_run(name, nacc, acc_dur, 1)
    e_m = P.engine_metrics(e_res)
    r["engine_steps"] = int(np.asarray(e_res.num_steps)[0])
    if "numba" not in args.skip:
        n_m = P.numba_run(prob_acc, road_acc)
        acc["numba_vs_engine"] = rel_err(n_m, e_m)
    if cfg["ref_seeds"] is None:
        r["scipy_rtol"] = 1e-4
        log("accuracy", name, acc)
        return
    rs = cfg["ref_seeds"]
    ref = reference(name, rs, ctx.ref_cache, args.fresh_reference, prob["road_length"])
    acc["ref_seeds"] = rs
    acc["engine_vs_ref"] = rel_err(e_m[rs], ref)
    if "numba" not in args.skip:
        acc["numba_vs_ref"] = rel_err(n_m[rs], ref)
    if "scipy" not in args.skip:
        ladder = RTOL_LADDER if cfg["ladder"] else [
            ctx.prev.get("models", {}).get(name, {}).get("scipy", {}).get("rtol", 1e-4)]
        tries = []
        chosen = None
        for rtol in ladder:
            ms, nf = zip(*[P.scipy_seed(prob_acc, road_acc, j, rtol) for j in rs], strict=True)
            err = rel_err(np.array(ms), ref)
            tries.append({"rtol": rtol, **err, "nfev": list(nf)})
            log(f"scipy {name} rtol {rtol:g}: {err}")
            if err["max_rms"] <= BAR:
                chosen = rtol
                break
        acc["scipy_ladder"] = tries
        if chosen is None:
            chosen = ladder[-1]
            acc["scipy_note"] = "no rtol on the ladder met the bar; the last is timed"
        r["scipy_rtol"] = chosen
    log("accuracy", name, acc)


def _linearity(name, prob, road1, r, ctx) -> None:
    """Full runs: scipy's nfev and time at 24 s against 3 s (one seed), and the engine's
    time at 24 s against 6 s (which the B = 4096 runs at 6 s rely on)."""
    if ctx.mode != "full":
        return
    if "scipy" not in ctx.args.skip:
        rtol = r["scipy_rtol"]
        t0 = time.perf_counter()
        _, nf24 = P.scipy_seed(prob, road1, 0, rtol)
        t24 = time.perf_counter() - t0
        t0 = time.perf_counter()
        _, nfs = P.scipy_seed(prob, road1, 0, rtol, duration=3.0)
        ts = time.perf_counter() - t0
        r["scipy_linearity"] = {
            "t_24s": t24, "nfev_24s": nf24, "t_3s": ts, "nfev_3s": nfs,
            "time_ratio_over_duration_ratio": (t24 / ts) / 8.0,
            "nfev_ratio_over_duration_ratio": (nf24 / nfs) / 8.0,
        }
        log("scipy linearity", r["scipy_linearity"])
    engine_run(name, 256, 6.0, 1)
    t6 = min(engine_run(name, 256, 6.0, 1)[0] for _ in range(2))
    t24 = min(engine_run(name, 256, 24.0, 1)[0] for _ in range(2))
    r["engine_linearity_B256"] = {"t_6s": t6, "t_24s": t24, "ratio_over_4": t24 / t6 / 4}


def _timings(name, prob, road1, r, ctx) -> None:
    """Compile times and per-configuration peak RSS, then the interleaved timed repeats."""
    args, cfg = ctx.args, ctx.cfg
    rows = {k: {} for k in ("engine_1dev", "engine_2dev", "numba")}
    comp = r["compile_s"] = {"engine_1dev": {}, "engine_2dev": {}, "numba": ctx.numba_compile}
    roads = {}
    for B in cfg["batches"]:
        d = cfg["dur"][B]
        for nd, key in ((1, "engine_1dev"), (2, "engine_2dev")):
            reset_hwm()
            t_first, _ = engine_run(name, B, d, nd)
            t_second, _ = engine_run(name, B, d, nd)
            comp[key][str(B)] = t_first - t_second
            rows[key][str(B)] = {"t": [], "peak_rss_mib": hwm_mib(), "duration": d}
        if "numba" not in args.skip:
            pr = P.export_model(name, duration=d)
            roads[B] = (pr, P.export_roads(pr, range(B)))
            rows["numba"][str(B)] = {"t": [], "duration": d}
    sp_t = []
    for rep in range(ctx.repeats):
        for B in cfg["batches"]:
            d = cfg["dur"][B]
            for nd, key in ((1, "engine_1dev"), (2, "engine_2dev")):
                rows[key][str(B)]["t"].append(engine_run(name, B, d, nd)[0])
            if "numba" not in args.skip:
                pr, rd = roads[B]
                t0 = time.perf_counter()
                P.numba_run(pr, rd)
                rows["numba"][str(B)]["t"].append(time.perf_counter() - t0)
        if "scipy" not in args.skip:
            t0 = time.perf_counter()
            for j in range(cfg["scipy_seeds"]):
                P.scipy_seed(prob, road1, j, r["scipy_rtol"], duration=cfg["scipy_dur"])
            sp_t.append((time.perf_counter() - t0) / cfg["scipy_seeds"] * 24.0
                        / cfg["scipy_dur"])
        log(f"{name} repeat {rep + 1}/{ctx.repeats} done "
            f"({time.perf_counter() - ctx.t_start:.0f} s)")
    for key, rr in rows.items():
        for B, row in rr.items():
            scale = 24.0 / row["duration"]
            row["seeds_per_s"] = spread([int(B) / (t * scale) for t in row["t"]])
        r[key] = rr
    if "scipy" not in args.skip:
        r["scipy"] = {"rtol": r["scipy_rtol"], "s_per_seed": spread(sp_t),
                      "seeds_per_s": spread([1.0 / t for t in sp_t]),
                      "timed_duration_s": cfg["scipy_dur"], "seeds": cfg["scipy_seeds"]}


def _ratios(r, ctx) -> None:
    """Throughput ratios (peer time / engine time per seed), per repeat."""
    rat = r["ratios"] = {}
    for B in ctx.cfg["batches"]:
        for key in ("engine_1dev", "engine_2dev"):
            e = np.array(r[key][str(B)]["seeds_per_s"]["all"])
            if "numba" not in ctx.args.skip:
                n = np.array(r["numba"][str(B)]["seeds_per_s"]["all"])
                rat[f"{key}/numba@B={B}"] = spread(e / n)
            if "scipy" not in ctx.args.skip:
                s_ = np.array(r["scipy"]["seeds_per_s"]["all"])
                rat[f"{key}/scipy@B={B}"] = spread(e / s_)
    best = max(ctx.cfg["batches"],
               key=lambda b: r["engine_2dev"][str(b)]["seeds_per_s"]["median"])
    r["best_batch_2dev"] = best


def _flops(name, steps, r, ctx) -> None:
    """FLOPs per step and per seed, and the fraction of the CPU's peak achieved."""
    ff = field_flops(name)
    an = analytic_field_flops(name)
    per_step = 4 * ff["xla_flops"] + RK4_COMBINE
    per_seed = per_step * steps
    fl = r["flops"] = {"field_xla": ff, "field_xla_before": field_flops(name, "aos"),
                       "field_analytic": an,
                       "rk4_combine_per_step": RK4_COMBINE, "per_step": per_step,
                       "per_seed": per_seed}
    for key in ("engine_1dev", "engine_2dev", "numba"):
        if key not in r or not r[key]:
            continue
        sps = max(r[key][b]["seeds_per_s"]["median"] for b in r[key])
        fl[f"achieved_{key}_gflops"] = sps * per_seed / 1e9
        fl[f"fraction_of_peak_{key}"] = sps * per_seed / ctx.mach["peak_flops"]
    log("flops", name, fl)


def _bench_model(name, ctx) -> dict:
    """Every measurement of one model, in the order the module docstring lists them."""
    log(f"===== {name}")
    args = ctx.args
    r = {}
    prob = P.export_model(name)
    steps = int(np.ceil(24.0 / prob["dt_auto"] - 1e-9))
    r["dt_auto_s"] = prob["dt_auto"]
    r["steps_per_seed"] = steps
    _accuracy(name, prob, r, ctx)
    road1 = (P.export_roads(prob, range(ctx.cfg["scipy_seeds"]))
             if "scipy" not in args.skip else None)
    _linearity(name, prob, road1, r, ctx)
    _timings(name, prob, road1, r, ctx)
    _ratios(r, ctx)
    if "flops" not in args.skip:
        _flops(name, steps, r, ctx)
    if "ladder" not in args.skip:  # the old engine, one change per rung, the engine
        r["ladder"] = ladder_run(name, ctx.cfg["var_batches"], ctx.cfg["var_dur"], ctx.repeats)
    if "gradient" not in args.skip and (name == args.models[0] or ctx.mode == "full"):
        # value_and_grad compiles in ~1 min per adjoint; the alternative on the first
        # model only.
        r["gradient"] = gradient_cost(name, ctx.cfg["grad_seeds"], ctx.cfg["grad_dur"],
                                      max(2, ctx.repeats), alt=(name == args.models[0]))
    return r


def main():
    args = _parse_args()
    t_start = time.perf_counter()
    mode, cfg, repeats = _run_config(args)
    # benchmarks/results: notebook 04 and gpu.py read throughput-full.json there
    results_dir = HERE.parent / "results"
    results_dir.mkdir(exist_ok=True)
    prev_path = results_dir / "throughput-full.json"
    prev = json.loads(prev_path.read_text()) if prev_path.exists() else {}
    mach = machine()
    log("machine:", mach["model"], mach["peak_formula"], "=",
        f"{mach['peak_flops'] / 1e9:.1f} GFLOP/s")
    out = {"date": datetime.datetime.now().isoformat(timespec="seconds"), "mode": mode,
           "machine": mach, "bar_rel": BAR, "config": {k: v for k, v in cfg.items()},
           "repeats": repeats, "models": {}}
    out["config"]["dur"] = {str(k): v for k, v in cfg["dur"].items()}
    ctx = types.SimpleNamespace(
        args=args, cfg=cfg, mode=mode, repeats=repeats, prev=prev, mach=mach, t_start=t_start,
        ref_cache=results_dir / "reference_cache.json", numba_compile=_numba_compile_time(args))
    for name in args.models:
        out["models"][name] = _bench_model(name, ctx)
    # --- memory of a large run, in a subprocess (passive: the state sizes are the same)
    if "memory" not in args.skip:
        n, d = cfg["mem"]
        out["memory"] = memory_run(args.models[0], n, d, 256)
        log("memory", out["memory"])
    out["wall_s"] = time.perf_counter() - t_start
    out["machine"]["load_avg_end"] = os.getloadavg()
    out["summary"] = summary(out)
    path = Path(args.out) if args.out else results_dir / f"throughput-{mode}.json"
    path.write_text(json.dumps(out, indent=1))
    if mode == "full" or args.plot:
        plot(out, Path(args.plot) if args.plot else HERE / "throughput.png")
    print(json.dumps(out["summary"], indent=1))


def summary(out) -> dict:
    s = {"mode": out["mode"], "machine": out["machine"]["model"], "date": out["date"],
         "wall_s": round(out["wall_s"], 1), "models": {}}
    for name, r in out["models"].items():
        m = {}
        for key in ("engine_1dev", "engine_2dev", "numba"):
            if r.get(key):
                m[f"{key}_seeds_per_s"] = {b: round(v["seeds_per_s"]["median"], 2)
                                           for b, v in r[key].items()}
        if "scipy" in r:
            m["scipy_seeds_per_s"] = round(r["scipy"]["seeds_per_s"]["median"], 4)
            m["scipy_rtol"] = r["scipy"]["rtol"]
        m["ratios_median"] = {k: round(v["median"], 3) for k, v in r.get("ratios", {}).items()}
        m["ratios_minmax"] = {k: [round(v["min"], 3), round(v["max"], 3)]
                              for k, v in r.get("ratios", {}).items()}
        m["accuracy"] = r.get("accuracy")
        if "flops" in r:
            m["flops_per_seed"] = r["flops"]["per_seed"]
            m["fraction_of_peak"] = {k: round(v, 4) for k, v in r["flops"].items()
                                     if k.startswith("fraction")}
        if "ladder" in r:
            lb = r["ladder"]["batches"]
            m["ladder_seeds_per_s"] = {b: {k: round(w["median"], 2)
                                           for k, w in v["seeds_per_s"].items()}
                                       for b, v in lb.items()}
            m["speedup_over_before"] = {
                b: {k: round(v[k]["median"], 2) for k in ("speedup_1dev", "speedup_2dev")}
                for b, v in lb.items()}
            m["ladder_agreement_max_rel"] = max(
                v["max_all"] for v in r["ladder"]["agreement_vs_engine"].values())
        if "gradient" in r:
            m["grad_ratio"] = {k: (round(v["ratio"]["median"], 2) if "ratio" in v else v)
                               for k, v in r["gradient"].items()}
        m["compile_s"] = r.get("compile_s")
        s["models"][name] = m
    if "memory" in out:
        s["memory"] = out["memory"]
    return s


if __name__ == "__main__":
    main()
