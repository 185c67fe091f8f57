"""Smoke test of the benchmark scripts (issue 6: "a smoke test in CI keeps the scripts working").

Part of the default ``pytest`` run (pyproject's ``testpaths``), so CI runs it; numba and scipy
come with the ``test`` extra.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("numba")
pytest.importorskip("scipy")

HERE = Path(__file__).resolve().parent
# the archived studies (throughput, the ladder, the road-read program, the seed check) are
# kept runnable: they check the engine against the peers and its own rungs
ARCHIVE = HERE / "archive"
# Rungs vs engine: only reassociation differs (≤ 2e-15 seen on short runs, ≤ 7e-15 on the
# RMS metrics at 24 s); the std metrics, sqrt(msq - mean²), can lose a few more digits.
REASSOC_RMS = 1e-12
REASSOC_ALL = 1e-10
# The rungs and the peers take the engine's a-priori RK4 step (2 ms passive, 0.68 ms HIS),
# not the default's measured step: they check arithmetic, not step choice.

def a_priori():
    import hics_jax as h

    return h.SolverConfig(method="rk4", metric_tol=None)


@pytest.mark.slow
def test_throughput_smoke(tmp_path):
    out = tmp_path / "smoke.json"
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=2"
    env = {**os.environ, "XLA_FLAGS": flags.strip()}
    r = subprocess.run(
        [sys.executable, str(ARCHIVE / "throughput.py"), "--smoke", "--models", "bs19-passive",
         "--skip", "memory", "--out", str(out)],
        capture_output=True, text=True, env=env, timeout=900,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(out.read_text())
    m = res["models"]["bs19-passive"]
    # The engine runs its default (the step its pilot chose for 0.1%), the Numba peer the
    # a-priori RK4 step: they agree within the engine's metric tolerance. Agreement to
    # rounding at one step is test_peers_match_engine_short's.
    assert m["accuracy"]["numba_vs_engine"]["max_all"] < 1e-3
    for key in ("engine_1dev", "engine_2dev", "numba"):
        assert all(v["seeds_per_s"]["median"] > 0 for v in m[key].values())
    assert m["scipy"]["seeds_per_s"]["median"] > 0
    assert m["flops"]["per_seed"] > 0
    # the before/after ladder: every rung (1 and 2 devices) is the engine up to reassociation
    sys.path[:0] = [str(ARCHIVE), str(HERE)]
    import engine_variants as EV

    lad = m["ladder"]
    agree = lad["agreement_vs_engine"]
    # Every rung of the before/after ladder gives the engine's metrics at its a-priori step:
    # they differ only in how the same arithmetic is laid out (per-seed vs shared road
    # lookup, (B, 14) vs (14, B), tableau vs unrolled RK4), so to reassociation, a few ulps;
    # a real change (step, road, formula) would be off by far more than the bound.
    for b in lad["batches"]:  # each rung on 1 and 2 devices, and the check on 1
        assert {f"{k} {nd}dev@{b}" for k in EV.RUNGS for nd in (1, 2)} <= set(agree)
        assert {f"{k} 1dev@{b}" for k in EV.CHECK} <= set(agree)
    for k, v in agree.items():
        assert v["max_rms"] < REASSOC_RMS and v["max_all"] < REASSOC_ALL, (k, v)
    for row in lad["batches"].values():
        assert all(v["median"] > 0 for v in row["seeds_per_s"].values())
        assert row["speedup_1dev"]["median"] > 0 and row["speedup_2dev"]["median"] > 0
    summary = json.loads(r.stdout)
    assert "ratios_median" in summary["models"]["bs19-passive"]
    assert "speedup_over_before" in summary["models"]["bs19-passive"]


@pytest.mark.slow
def test_peers_match_engine_short():
    """The NumPy and Numba vector fields are the engine's (0.5 s, 2 seeds, both models, and
    the linear damper law)."""
    sys.path.insert(0, str(HERE))
    import _problem as P
    import numpy as np

    import hics_jax as h

    for name in ("bs19-passive", "bs19-his", "bs19-passive-linear"):
        prob = P.export_model(name, duration=0.5)
        road = P.export_roads(prob, [0, 1])
        e = P.engine_metrics(h.simulate(P.bench_setup(name), h.ConstantSpeed(duration=0.5),
                                        seeds=2, devices=1, solver=a_priori()))
        # Same RK4 on the same uniform steps: rounding only (3e-12 worst, a std metric). The
        # HIS's stable step does not divide 0.5 s, so this also checks that both take whole
        # steps of the duration.
        assert np.max(np.abs(P.numba_run(prob, road) / e - 1)) < 1e-10
        # the one-metric peer keeps the bounce's two metrics, the same numbers
        one = P.numba_run(prob, road, metrics="bounce")
        assert one.shape == (2, 2) and np.max(np.abs(one / e[:, :2] - 1)) < 1e-10
        sp, _ = P.scipy_seed(prob, road, 0, 1e-9)
        assert np.max(np.abs(sp / e[0] - 1)[P.RMS_COLS]) < 1e-4


@pytest.mark.slow
def test_road_read_is_consistent_in_the_optimised_build():
    """A road read at ``s`` within an ulp of a node gives the node's value in every program.

    XLA duplicates the scalar chain ``t -> s -> floor(s/dx)`` into the fusion that slices the
    node table and into the one that forms the Hermite offset, and LLVM contracts each copy
    into FMAs its own way; the offset must therefore come from the sliced index, not from a
    second ``floor``. ``archive/linear_propagator.py --perturb`` is a program where the two copies
    disagreed at t = 1 s (the rear wheels on node 500): a 1e-15 nudge of one input then moved
    the metrics by 3e-3. Run in the default (optimised) build, which the tests' conftest
    otherwise turns off, with XLA's default (newer) CPU emitters, which built the program
    that showed it; the library asks for the classic ones (hics_jax/_xla.py), a user can
    opt out.
    """
    env = os.environ | {"JAX_DISABLE_MOST_OPTIMIZATIONS": "0", "XLA_FLAGS": ""}
    run = subprocess.run(
        [sys.executable, str(ARCHIVE / "linear_propagator.py"), "--perturb", "--duration", "2"],
        capture_output=True, text=True, env=env, timeout=600, check=True)
    got = json.loads(run.stdout)["perturbed_vs_plain"]
    assert got["integrals"] < 1e-12 and got["contact"] < 1e-10, got


@pytest.mark.slow
def test_seed_convergence_reports_each_seed_against_a_finer_step():
    """``archive/seed_convergence.py`` compares the default run with one at a fraction of its step,
    seed by seed (0.5 s, 2 seeds: the passive car holds the tolerance on both)."""
    sys.path.insert(0, str(ARCHIVE))
    import numpy as np
    import seed_convergence as SC

    import hics_jax as h

    out = SC.seed_errors(h.load_setup("bs19-passive"), h.ConstantSpeed(duration=0.5),
                         np.arange(2), factor=4.0)
    assert out["fine_step"] == pytest.approx(out["step"]["step"] / 4.0)
    assert sorted(out["per_seed"]) == [0, 1]
    worst = [v["worst"] for v in out["per_seed"].values()]
    # a real difference (not the run against itself), and within the default's tolerance
    assert all(0.0 < w < out["step"]["tolerance"] for w in worst), worst
    assert out["seeds_over_tolerance"] == 0
