"""Markdown tables from a throughput results JSON (for benchmarks/README.md).

    python benchmarks/archive/report.py benchmarks/results/throughput-full.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def f(x, n=1):
    if x is None:
        return "–"
    if abs(x) >= 100:
        return f"{x:,.0f}"
    return f"{x:.{n}f}" if abs(x) >= 1 else f"{x:.{max(n, 3)}g}"


def med(d):
    return f"{f(d['median'])} ({f(d['min'])}–{f(d['max'])})"


def ladder(lad):
    """Before/after: one row per rung, seeds/s on 1 and 2 devices, and the speedups."""
    for b, row in lad["batches"].items():
        worst = max(v["max_all"] for k, v in lad["agreement_vs_engine"].items()
                    if k.endswith(f"@{b}"))
        sps = row["seeds_per_s"]
        rungs = list(dict.fromkeys(k.rsplit(" ", 1)[0] for k in sps))
        print(f"Before/after ladder, B = {b} ({lad['duration_s']:g} s runs, seeds/s per 24 s "
              "seed, median (min–max)):\n")
        print("| rung | 1 dev | 2 dev | 1 dev / before |")
        print("|---|---:|---:|---:|")
        for k in rungs:
            one, two = sps.get(f"{k} 1dev"), sps.get(f"{k} 2dev")
            ob = row.get("over_before_1dev", {}).get(k)
            name = f"**{k}**" if k == lad.get("engine_rung") else k
            print(f"| {name} | {med(one) if one else '–'} | {med(two) if two else '–'} | "
                  f"{med(ob) if ob else '–'} |")
        print(f"\nSpeedup engine / before: 1 dev {med(row['speedup_1dev'])}, 2 dev "
              f"{med(row['speedup_2dev'])}; every rung agrees with the engine to "
              f"{worst:.1g} (max relative error over all metrics).\n")


def main(path):
    r = json.loads(Path(path).read_text())
    m = r["machine"]
    print(f"Machine: {m['model']} ({m['vendor']}, family {m['cpu_family']}), {m['cores']} cores, "
          f"{m['clock_ghz']:.3f} GHz, AVX-512; date {r['date']}; mode {r['mode']}; "
          f"{r['repeats']} repeats; load average {m['load_avg_start'][0]:.1f} at start, "
          f"{m['load_avg_end'][0]:.1f} at end; wall {r['wall_s']:.0f} s.\n")
    for name, x in r["models"].items():
        print(f"#### {name} (RK4 step {x['dt_auto_s'] * 1e3:.4g} ms, {x['steps_per_seed']} steps "
              "per seed)\n")
        print("| batch | engine 1 dev | engine 2 dev | Numba 2 cores | engine 2 dev / Numba |"
              " engine 2 dev / scipy | compile 1 dev / 2 dev (s) | peak RSS (MiB) |")
        print("|---:|---:|---:|---:|---:|---:|---:|---:|")
        for b in x["engine_1dev"]:
            e1, e2 = x["engine_1dev"][b], x["engine_2dev"][b]
            nb = x.get("numba", {}).get(b)
            rn = x["ratios"].get(f"engine_2dev/numba@B={b}")
            rs = x["ratios"].get(f"engine_2dev/scipy@B={b}")
            print(f"| {b} | {med(e1['seeds_per_s'])} | {med(e2['seeds_per_s'])} | "
                  f"{med(nb['seeds_per_s']) if nb else '–'} | {med(rn) if rn else '–'} | "
                  f"{med(rs) if rs else '–'} | {f(x['compile_s']['engine_1dev'][b])} / "
                  f"{f(x['compile_s']['engine_2dev'][b])} | "
                  f"{f(max(e1['peak_rss_mib'], e2['peak_rss_mib']))} |")
        if "scipy" in x:
            s = x["scipy"]
            print(f"\nscipy RK45 (rtol {s['rtol']:g}, atol rtol·1e-3, one seed at a time): "
                  f"{med(s['seeds_per_s'])} seeds/s, {med(s['s_per_seed'])} s per seed.")
        print(f"\nAccuracy: `{json.dumps(x['accuracy'])}`\n")
        if "flops" in x:
            fl = x["flops"]
            before = fl.get("field_xla_before", {}).get("xla_flops")
            print(f"FLOPs: field {fl['field_xla']['xla_flops']:.0f} (XLA"
                  + (f"; old engine's field {before:.0f}" if before else "") + ") / "
                  f"{fl['field_analytic']['total']} (hand), per step {fl['per_step']:.0f}, "
                  "per seed "
                  f"{fl['per_seed'] / 1e6:.1f} M; fractions of the peak: "
                  + ", ".join(f"{k[len('fraction_of_peak_'):]} {100 * v:.1f}%"
                              for k, v in fl.items() if k.startswith("fraction")) + "\n")
        if "ladder" in x:
            ladder(x["ladder"])
        if "gradient" in x:
            for k, g in x["gradient"].items():
                if "ratio" in g:
                    print(f"Gradient {k}: forward {med(g['forward_s'])} s, value_and_grad "
                          f"{med(g['value_and_grad_s'])} s, ratio {med(g['ratio'])}; first calls "
                          f"{g['first_call_s']['forward']:.0f} s / "
                          f"{g['first_call_s']['value_and_grad']:.0f} s\n")
                else:
                    print(f"Gradient {k}: {g}\n")
    if "memory" in r:
        print(f"Memory: `{json.dumps(r['memory'])}`")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "benchmarks/results/throughput-full.json")
