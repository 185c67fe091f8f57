"""Monte Carlo against the exact spectral expectation (docs/models.md), both linear built-ins."""

import numpy as np
import pytest

import hics_jax as h
from hics_jax.engine import OUTPUTS, spectral_prediction

N_SEEDS = 48
SCENARIO = h.ConstantSpeed(speed=25.0, duration=4.0)


@pytest.mark.parametrize("name", ["bs19-passive-linear", "bs19-his-linear"])
@pytest.mark.slow
def test_monte_carlo_mean_converges_to_spectral(name):
    setup = h.load_setup(name)
    pred = spectral_prediction(setup, SCENARIO)
    res = h.simulate(setup, SCENARIO, N_SEEDS, chunk_size=N_SEEDS)
    assert res.ok.all()
    for out in OUTPUTS:
        for kind in ("std", "rms"):
            x = np.asarray(res.metrics[f"{out}_{kind}"]) ** 2  # unbiased for E[metric²]
            se = x.std(ddof=1) / np.sqrt(x.size)
            expect = pred[out][f"{kind}2"]
            # 4.5 standard errors: over 60 checks a false alarm has odds below 1 in 2000.
            assert abs(x.mean() - expect) < 4.5 * se + 2e-3 * expect, (out, kind)


def test_spectral_scales_with_road_class():
    setup = h.load_setup("bs19-passive-linear")
    a = spectral_prediction(setup, SCENARIO, h.RoadSpec(iso_class="A"))
    c = spectral_prediction(setup, SCENARIO, h.RoadSpec(iso_class="C"))
    for out in OUTPUTS:
        assert c[out]["std2"] == pytest.approx(16 * a[out]["std2"], rel=1e-9)


def test_longer_runs_approach_the_stationary_value():
    setup = h.load_setup("bs19-his-linear")
    long = spectral_prediction(setup, h.ConstantSpeed(duration=200.0))
    for out in OUTPUTS:
        assert long[out]["std"] == pytest.approx(long[out]["std_stationary"], rel=2e-2)


def test_spectral_cli_json(capsys):
    import json

    from hics_jax.cli import main

    assert main(["spectral", "bs19-his-linear", "--duration", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["linear"] is True and out["model"] == "his"
    pred = spectral_prediction(h.load_setup("bs19-his-linear"), SCENARIO)
    assert out["metrics"]["pitch_std"] == pytest.approx(pred["pitch"]["std"], rel=1e-12)
    assert main(["spectral", "bs19-his", "--iso-class", "Q"]) == 2
