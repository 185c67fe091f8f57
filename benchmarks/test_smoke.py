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


@pytest.mark.slow
def test_throughput_smoke(tmp_path):
    out = tmp_path / "smoke.json"
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    r = subprocess.run(
        [sys.executable, str(HERE / "throughput.py"), "--smoke", "--models", "bs19-passive",
         "--skip", "memory", "--out", str(out)],
        capture_output=True, text=True, env=env, timeout=900,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(out.read_text())
    m = res["models"]["bs19-passive"]
    assert m["accuracy"]["numba_vs_engine"]["max_all"] < 1e-9  # passive: agree to rounding
    for key in ("engine_1dev", "engine_2dev", "numba"):
        assert all(v["seeds_per_s"]["median"] > 0 for v in m[key].values())
    assert m["scipy"]["seeds_per_s"]["median"] > 0
    assert m["flops"]["per_seed"] > 0
    summary = json.loads(r.stdout)
    assert "ratios_median" in summary["models"]["bs19-passive"]


def test_peers_match_engine_short():
    """The NumPy and Numba vector fields are the engine's (1 s, 2 seeds, both models)."""
    sys.path.insert(0, str(HERE))
    import _problem as P
    import numpy as np

    import hics_jax as h

    for name in ("bs19-passive", "bs19-his"):
        prob = P.export_model(name, duration=1.0)
        road = P.export_roads(prob, [0, 1])
        e = P.engine_metrics(h.simulate(h.load_setup(name), h.ConstantSpeed(duration=1.0),
                                        seeds=2, devices=1))
        # passive agrees to ~1e-14; HIS to ~4e-7 (unexplained, 2,500x inside the 0.1% bar)
        assert np.max(np.abs(P.numba_run(prob, road) / e - 1)) < 1e-5
        sp, _ = P.scipy_seed(prob, road, 0, 1e-9)
        assert np.max(np.abs(sp / e[0] - 1)[P.RMS_COLS]) < 1e-4
