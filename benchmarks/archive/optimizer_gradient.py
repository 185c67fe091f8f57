"""The optimiser's value-and-gradient cost in forward and in reverse mode (issue 14).

    python benchmarks/archive/optimizer_gradient.py [--setup bs19-passive] [--free k_f,k_r,arb_f]
        [--steps 4] [--seeds 4] [--duration 8]

Runs ``optimize`` twice on the same problem (the library's default scenario, 25 m/s for
``--duration`` s), once with ``TrainConfig(gradient="forward")`` and once with
``"reverse"``, and prints each run's measured ``grad_cost_ratio`` (the median
value-and-gradient time per training seed over the median forward time per seed, the
first, compiling, call of each left out) as JSON. The modes alternate run by run
(``--repeats``), so that a change of the box's load hits both alike.
"""

from __future__ import annotations

import argparse
import json

import hics_jax as h
from hics_jax.optimize import Problem, TrainConfig, make_scenarios, optimize


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--setup", default="bs19-passive")
    ap.add_argument("--free", default="k_f,k_r,arb_f")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--repeats", type=int, default=2)
    a = ap.parse_args()
    h.enable_x64()
    setup = h.load_setup(a.setup)
    problem = Problem(scenarios=make_scenarios("constant", duration=a.duration))
    free = tuple(a.free.split(","))
    out = {"setup": a.setup, "free": list(free), "seeds": a.seeds, "duration": a.duration,
           "runs": []}
    for _ in range(a.repeats):
        for mode in ("forward", "reverse"):
            cfg = TrainConfig(steps=a.steps, n_train=a.seeds, n_val=2, val_every=a.steps,
                              gradient=mode)
            r = optimize(setup, free, problem=problem, config=cfg, progress=False)
            out["runs"].append({"gradient": mode, **r.timing})
            print(json.dumps(out["runs"][-1]), flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
