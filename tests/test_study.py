"""The claims' decision rules, and `hics reproduce` end to end."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from hics_jax import InputError, _stats
from hics_jax.study import compare, evaluate_claims, reproduce
from hics_jax.study._claims import about_equal, greater, less_spread, smaller


def test_decision_rules_on_known_samples():
    rng = np.random.default_rng(1)
    base = rng.normal(1.0, 0.05, 400)
    c = compare("m", base + 0.1, base[::-1].copy())
    assert greater(c) and not smaller(c) and not about_equal(c)
    c = compare("m", base * 1.01, base[::-1].copy())
    assert about_equal(c)  # 1 % apart: detectably greater, but about equal
    narrow = 1.0 + 0.3 * (base - 1.0)
    c = compare("m", narrow, base)
    assert less_spread(c) and c.spread.estimate == pytest.approx(0.3, rel=1e-9)
    # Too few seeds to tell: nothing is claimed.
    c = compare("m", base[:3] + 0.01, base[3:6])
    assert not greater(c) and not smaller(c)


def test_claims_pair_the_seeds():
    # Two cars on the same 20 roads: the road-to-road scatter (10%) is shared, the HIS is 2%
    # lower on every road. Independent samples cannot see it; the pairs can.
    rng = np.random.default_rng(3)
    road = rng.normal(1.0, 0.1, 20)
    passive = road + rng.normal(0, 0.002, 20)
    his = 0.98 * road + rng.normal(0, 0.002, 20)
    c = compare("m", his, passive)
    assert smaller(c) and c.verdict == "equal within the threshold"
    assert _stats.welch_difference(passive, his).hi > 0  # Welch: undecided
    # 15% less spread on every road: Pitman's paired interval sees it, the F interval not.
    his = 1.0 + 0.85 * (road - 1.0) + rng.normal(0, 0.002, 20)
    c = compare("m", his, passive)
    assert less_spread(c) and c.spread_p < 0.05
    assert _stats.spread_ratio(passive, his).hi > 1
    # A seed that failed on one car is dropped from both.
    his[4] = np.nan
    assert compare("m", his, passive).n == 19


def test_paired_spread_interval_covers_and_inverts_the_test():
    rng = np.random.default_rng(0)
    ratio, rho, n, reps = 1.5, 0.8, 20, 1000
    cov = np.array([[1.0, rho * ratio], [rho * ratio, ratio**2]])
    hits = 0
    for _ in range(reps):
        x = rng.multivariate_normal([0.0, 0.0], cov, size=n)
        iv = _stats.paired_spread_ratio(x[:, 0], x[:, 1])
        hits += iv.lo <= ratio <= iv.hi
    assert 0.93 <= hits / reps <= 0.97  # 95% ± 2 binomial standard errors
    # Its ends are where the Pitman–Morgan test (scipy's Pearson test on a+b, b-a) has p = 0.05.
    a, b = x[:, 0], x[:, 1]
    iv = _stats.paired_spread_ratio(a, b)
    for end in (iv.lo, iv.hi):
        assert stats.pearsonr(a + b / end, b / end - a).pvalue == pytest.approx(0.05, rel=1e-6)
        assert _stats.pitman_morgan(a, b / end) == pytest.approx(0.05, rel=1e-6)


def test_claims_follow_the_data():
    rng = np.random.default_rng(2)
    n = 200

    def model(scale):
        return {k: rng.normal(scale.get(k, 1.0), 0.02, n)
                for k in ("bounce_rms", "roll_rms", "pitch_rms", "wheel_road_FL_rms")}

    # A world where the paper is right at constant speed and on the lap.
    his = model({"roll_rms": 1.5, "pitch_rms": 1.3, "wheel_road_FL_rms": 0.7})
    his["wheel_road_FL_rms"] = 0.7 + 0.3 * (his["wheel_road_FL_rms"] - 0.7)
    his_lap = model({"roll_rms": 1.5, "pitch_rms": 0.7, "wheel_road_FL_rms": 0.7})
    his_lap["wheel_road_FL_rms"] = 0.7 + 0.3 * (his_lap["wheel_road_FL_rms"] - 0.7)
    data = {("constant", "his"): his, ("constant", "passive"): model({}),
            ("lap", "his"): his_lap, ("lap", "passive"): model({})}
    verdicts = evaluate_claims(data)
    assert all(v["holds"] for v in verdicts.values())
    data[("lap", "his")]["pitch_rms"] = data[("lap", "his")]["pitch_rms"] + 1.0
    assert not evaluate_claims(data)["C7"]["holds"]


def test_one_seed_is_refused_before_any_work(tmp_path):
    # A spread needs two seeds: refuse up front, not after minutes of simulation.
    with pytest.raises(InputError, match="need at least 2"):
        compare("bounce_rms", np.array([1.0, np.nan]), np.array([1.0, 2.0]))
    with pytest.raises(InputError, match="one value per seed"):
        compare("bounce_rms", np.array([1.0]), np.array([1.0, 2.0]))
    with pytest.raises(InputError, match="need >= 2 seeds"):
        reproduce(tmp_path / "out", n_seeds=1, quiet=True)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_reproduce_end_to_end(tmp_path, monkeypatch):
    # In a process of its own, as a user runs it: the heaviest compile of the suite, which
    # twice crashed a long-lived test worker inside XLA (never a fresh process).
    out = tmp_path / "rep"
    r = subprocess.run([sys.executable, "-m", "hics_jax.cli", "reproduce", "--seeds", "2",
                        "--out", str(out), "--json"], capture_output=True, text=True,
                       timeout=1800)
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads(r.stdout)
    assert set(summary["claims"]) == {f"C{i}" for i in range(1, 8)}
    # the checks of reproduce()'s docstring example, which is not run twice
    assert summary["seeds"] == 2
    assert sorted(summary["n_failed"].items()) == [
        ("constant_his", 0), ("constant_passive", 0), ("lap_his", 0), ("lap_passive", 0)]
    assert [f for f in summary["files"] if f.endswith(".md")] == [
        "claims.md", "modes.md", "report.md"]
    expected = [
        "claims.md", "claims.json", "report.md", "modes.md", "modes.csv", "summary.json",
        "metrics_constant.csv", "metrics_lap.csv", "lap_decomposition.csv",
        *(f"results_{s}_{m}.nc" for s in ("constant", "lap") for m in ("passive", "his")),
        *(f"figures/{f}.png" for f in ("time_constant", "time_lap", "rms_constant", "rms_lap",
                                       "delay_lap", "road_psd", "ggv", "dampers")),
        "figures/lap/lap_traces.png", "figures/lap/track_map.png",
    ]
    for f in expected:
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    # the like-for-like verdicts, and the lap split into manoeuvres and road
    assert sorted(summary["claims_like_for_like"]) == ["matched", "realistic", "targets"]
    assert all(len(v) == 7 for v in summary["claims_like_for_like"].values())
    dec = summary["lap_decomposition"]["his"]
    assert {"roll_rel_rms", "pitch_rel_rms", "wheel_road_FL_rms"} <= set(dec)
    w = dec["wheel_road_FL_rms"]
    assert 0 < w["manoeuvre"] < w["total"]["mean"] and w["road"]["mean"] > 0
    assert "## Claims, claim by claim" in (out / "report.md").read_text()
    text = (out / "claims.md").read_text()
    for cid in summary["claims"]:
        assert f"| {cid} |" in text
    modes = (out / "modes.csv").read_text().splitlines()
    assert len(modes) == 1 + 14
    table = (out / "modes.md").read_text()  # the modal table, not an empty line
    assert "frequency_hz" in table and table.count("| his |") == 7
    # the paper notebook reads and plots this very run (tests/test_notebooks.py)
    _show_in_notebook(out, tmp_path, monkeypatch)


def _show_in_notebook(out, tmp_path, monkeypatch):
    """Notebook 01 in small mode, showing this run instead of running it again."""
    from helpers import NOTEBOOK_DIR, execute_notebook

    monkeypatch.setenv("HICS_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("HICS_REPRODUCE_OUT", str(out))
    (tmp_path / "nb").mkdir()
    execute_notebook(NOTEBOOK_DIR / "01_reproduce_paper.ipynb", tmp_path / "nb")


def test_like_for_like_takes_a_car_the_main_study_ran_from_it(monkeypatch):
    # The matched pair's passive car is the paper's: its runs come from the main study, so
    # it is not simulated again, and its pair's claims are judged on exactly those numbers.
    from types import SimpleNamespace

    from hics_jax.engine import METRICS
    from hics_jax.study import _reproduce

    rng = np.random.default_rng(0)

    def metrics(n):
        return {k: rng.uniform(0.5, 1.5, n) for k in METRICS}

    ran = []

    def fake_simulate_setups(setups, scenario, seeds, **_):
        ran.extend(s.name for s in setups)
        return [SimpleNamespace(ok=np.ones(seeds, bool), metrics=metrics(seeds))
                for _ in setups]

    monkeypatch.setattr(_reproduce, "simulate_setups", fake_simulate_setups)
    done = _reproduce._Runs()
    for scen in _reproduce._scenarios():
        for model in ("passive", "his"):
            done.paired[(scen, model)] = metrics(4)
    setups = {m: _reproduce.load_setup(n) for m, n in _reproduce.SETUPS.items()}
    seen = {}
    real = _reproduce.evaluate_claims

    def spy(data):
        seen.setdefault("matched", data)
        return real(data)

    monkeypatch.setattr(_reproduce, "evaluate_claims", spy)
    _reproduce._like_for_like(4, True, done, setups)
    assert setups["passive"].name == "bs19-passive" and "bs19-passive" not in ran
    assert "bs19-his-matched" in ran and "bs19-passive-targets" in ran
    assert len(ran) == len(set(ran)) * 2  # each other car once a scenario, in one call
    for scen in _reproduce._scenarios():
        assert seen["matched"][(scen, "passive")] is done.paired[(scen, "passive")]
