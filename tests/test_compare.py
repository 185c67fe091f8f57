"""Paired comparison of two setups on the same roads (``hics compare``)."""

import json

import numpy as np
import pytest
from scipy import stats

import hics_jax as h
from hics_jax.cli import main
from hics_jax.study import compare_setups

RUN = ["--duration", "0.5", "--seeds", "3"]


@pytest.mark.slow
def test_a_setup_against_itself_differs_by_exactly_nothing(capsys):
    assert main(["compare", "bs19-his", "bs19-his", *RUN, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"a", "b", "scenario", "seeds", "metrics"} <= set(out)
    assert out["seeds"] == 3 and out["scenario"] == "constant"
    for name, m in out["metrics"].items():
        assert m["diff_mean"] == 0.0 and m["diff_ci95"] == [0.0, 0.0], name
        if m["a_mean"] == 0:  # never on the bump stop, never lifted: no ratio to take
            assert m["ratio_mean"] is None and m["ratio_ci95"] == [None, None], name
        else:
            assert m["ratio_mean"] == 1.0 and m["ratio_ci95"] == [1.0, 1.0], name
        assert m["verdict"] == "equal within the threshold", name


@pytest.mark.slow
def test_intervals_are_the_paired_ones(passive, his):
    c = compare_setups(passive, his, h.ConstantSpeed(duration=0.5), 3, metrics=("pitch_std",))
    a = np.asarray(c.a.metrics["pitch_std"])
    b = np.asarray(c.b.metrics["pitch_std"])
    d = b - a
    half = stats.t.ppf(0.975, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size)
    m = c.metrics["pitch_std"]
    np.testing.assert_allclose(m.diff.ci, [d.mean() - half, d.mean() + half], rtol=1e-12)
    # the ratio's interval is the delta method on b - r a, paired, not two independent CIs
    r = b.mean() / a.mean()
    e = b - r * a
    half_r = stats.t.ppf(0.975, d.size - 1) * e.std(ddof=1) / (np.sqrt(d.size) * a.mean())
    np.testing.assert_allclose(m.ratio.ci, [r - half_r, r + half_r], rtol=1e-12)
    welch = stats.ttest_ind(b, a, equal_var=False).confidence_interval(0.95)
    assert (m.diff.hi - m.diff.lo) != pytest.approx(welch.high - welch.low, rel=1e-3)


def test_verdicts_read_the_ratio_against_the_threshold():
    from hics_jax._stats import Interval, relevance_verdict

    assert relevance_verdict(Interval(0.8, 0.7, 0.9)) == "lower"
    assert relevance_verdict(Interval(1.2, 1.1, 1.3)) == "higher"
    assert relevance_verdict(Interval(1.0, 0.97, 1.02)) == "equal within the threshold"
    assert relevance_verdict(Interval(0.95, 0.9, 0.99)) == "undecided"
    assert relevance_verdict(Interval(0.95, 0.9, 0.99), threshold=0.2) == \
        "equal within the threshold"


def test_different_vehicles_are_refused(tmp_path, capsys, monkeypatch):
    from hics_jax._config import config_dir
    from hics_jax.study import _compare

    def no_solve(*_args, **_kwargs):
        raise AssertionError("solved before the input was checked")

    # Each refusal below comes before anything is solved.
    monkeypatch.setattr(_compare, "simulate_setups", no_solve)
    # a setup on another vehicle file: the same car with a heavier driver

    heavy = tmp_path / "heavy.toml"

    veh = (config_dir() / "vehicles" / "bs19.toml").read_text().replace('m = "228 kg"',
                                                                        'm = "240 kg"')
    assert 'm = "240 kg"' in veh
    (tmp_path / "heavy_car.toml").write_text(veh)
    heavy.write_text('extends = "bs19-passive"\nname = "heavy"\nvehicle = "heavy_car.toml"\n')
    assert main(["compare", "bs19-passive", str(heavy), *RUN]) == 2
    err = capsys.readouterr().err
    assert "different vehicles" in err and "m:" in err and err.count("\n") == 1
    assert main(["compare", "bs19-passive", "bs19-his", *RUN, "--threshold", "150"]) == 2
    assert main(["compare", "bs19-passive", "bs19-his", *RUN, "--metric", "nope"]) == 2
    assert "--metric" in capsys.readouterr().err


@pytest.mark.slow
def test_json_per_seed_values_reproduce_every_interval_with_scipy(capsys):
    """The per-seed values ``hics compare --json`` writes are enough to recompute its
    intervals without hics_jax: the difference's with scipy's paired t test, the ratio's
    with the delta method's t interval on ``b - r a``."""
    assert main(["compare", "bs19-passive", "bs19-his", "--duration", "0.5", "--seeds", "4",
                 "--seed-offset", "3", "--metric", "roll_rms", "--metric", "pitch_std",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["seed_indices"] == [3, 4, 5, 6]
    assert set(out["per_seed"]) == {"roll_rms", "pitch_std"}
    for name, m in out["metrics"].items():
        a, b = (np.asarray(out["per_seed"][name][k]) for k in "ab")
        assert a.size == b.size == out["seeds"] == 4
        np.testing.assert_allclose([a.mean(), b.mean()], [m["a_mean"], m["b_mean"]],
                                   rtol=1e-12)
        ci = stats.ttest_rel(b, a).confidence_interval(0.95)
        np.testing.assert_allclose(m["diff_ci95"], [ci.low, ci.high], rtol=1e-10)
        r = b.mean() / a.mean()
        e = (b - r * a) / a.mean()
        lo, hi = stats.t.interval(0.95, e.size - 1, loc=r, scale=stats.sem(e))
        np.testing.assert_allclose(m["ratio_ci95"], [lo, hi], rtol=1e-10)
