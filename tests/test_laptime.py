"""The lap-time tool: base lap, zero sensitivities, roughness, gradients, bad input, fixed point.

Most cases run on a short track (a straight, one corner, a straight: a 4 s lap) with two or
three seeds, so that the ride compiles once per module and each run takes a second or two.
"""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hics_jax
from hics_jax.cli._app import main
from hics_jax.inputs import simulate_lap
from hics_jax.laptime import (
    LapCar,
    LapTimeConfig,
    LapTimeNotConverged,
    build_mesh,
    lap_time,
    run_lap,
)
from hics_jax.laptime._coupling import ZERO

# Every case runs the ride over a lap (a compiled solve of its own), so the module is in the
# slow tier.
pytestmark = pytest.mark.slow

SHORT = """
name = "short"
start = "standing"

[[segment]]
type = "straight"
length = "30 m"

[[segment]]
type = "arc"
radius = "12 m"
length = "25 m"
direction = "left"

[[segment]]
type = "straight"
length = "15 m"
"""


@pytest.fixture(scope="module")
def track(tmp_path_factory):
    path = tmp_path_factory.mktemp("laptime") / "short.toml"
    path.write_text(SHORT)
    return str(path)


@pytest.fixture(scope="module")
def passive():
    return hics_jax.load_setup("bs19-passive")


@pytest.fixture(scope="module")
def coupled(passive, track):
    """The default sensitivities (pdy2 = -0.2, a tenth of the IndyCar pitch loss), 2 seeds."""
    return lap_time(passive, track, 2)


def test_jax_base_lap_is_the_numpy_lap():
    veh = hics_jax.load_vehicle("bs19")
    car = LapCar.from_vehicle(veh, pdy2=0.0)
    numpy_lap = simulate_lap(veh, "fs-paper").lap_time
    hard = float(run_lap(car, build_mesh(car, "fs-paper", softmin_width=0.0)).lap_time)
    soft = float(run_lap(car, build_mesh(car, "fs-paper")).lap_time)
    assert abs(hard - numpy_lap) < 1e-9
    # the soft minimum only slows the car where the passes meet: under a millisecond a lap
    assert 0.0 < soft - numpy_lap < 1e-3
    assert round(soft, 2) == 19.62


def test_zero_sensitivities_give_the_base_lap_exactly(passive, track):
    res = lap_time(passive, track, 2, config=LapTimeConfig(params=ZERO))
    laps = np.asarray(res.lap_time_s)
    assert laps.shape == (2,)
    assert np.all(laps == res.base_lap_time_s)  # bit for bit
    assert res.expected_lap_time_s == res.base_lap_time_s
    assert res.iterations == 1
    assert all(v == 0.0 for v in res.breakdown_s.values())


def test_load_sensitivity_costs_time_and_the_fixed_point_converges(coupled):
    res = coupled
    laps = np.asarray(res.lap_time_s)
    assert np.all(laps > res.base_lap_time_s)
    # converged: the ride on the last trace gives that trace's lap back within tol
    assert res.residuals_s[-1] < LapTimeConfig().tol
    assert 2 <= res.iterations <= 10 and len(res.residuals_s) == res.iterations
    assert res.residuals_s[-1] < res.residuals_s[0] / 10  # the iteration contracts
    assert res.breakdown_s["load_transfer"] > 0
    assert res.breakdown_s["aero"] >= 0
    seg = sum(s["loss_s"] for s in res.segments)
    assert seg == pytest.approx(res.expected_lap_time_s - res.base_lap_time_s, abs=1e-6)
    out = res.as_json()
    assert set(out["lap_time_s"]) == {"mean", "std", "ci95"}
    json.dumps(out)


def test_the_fixed_point_compiles_its_ride_once(passive, tmp_path, coupled):
    # Each iteration's trace carries a new name ("... lap 2"); a name is static, so it must be
    # dropped before the ride's jit or every iteration compiles the ride again. A track of a
    # name no other test uses, so that no earlier iteration has traced these names.
    path = tmp_path / "counted.toml"
    path.write_text(SHORT.replace('name = "short"', 'name = "counted"'))
    _RIDE_TRACES.clear()
    res = lap_time(passive, str(path), 2)
    assert res.iterations >= 2
    assert _RIDE_TRACES == []  # the `coupled` fixture's lap has built the ride already


_RIDE_TRACES: list[str] = []  # traces of the lap-time ride's solve (laptime/_coupling.py)


def _on_trace(event, seconds, fun_name="", **_):
    if event == "/jax/core/compile/jaxpr_trace_duration" and fun_name == "run":
        _RIDE_TRACES.append(fun_name)


jax.monitoring.register_event_duration_secs_listener(_on_trace)


def test_pdy2_zero_keeps_the_base_lap(passive, track):
    veh = passive.vehicle
    car0 = LapCar.from_vehicle(veh, pdy2=0.0)
    car = LapCar.from_vehicle(dataclasses.replace(
        veh, laptime=dataclasses.replace(veh.laptime, pdy2=np.asarray(0.0))))
    # the vehicle's pdy2 = 0 is the calibrated point mass, whose lap is today's
    assert float(car.load_sensitivity) == 0.0
    assert jax.tree_util.tree_all(jax.tree_util.tree_map(lambda a, b: bool(a == b), car, car0))


def test_the_gradient_agrees_with_finite_differences(passive, track, coupled):
    """d mean lap time / d k_f with the converged trace held, against central differences."""

    def mean_lap(k_f):
        sus = dataclasses.replace(passive.suspension, k_f=k_f)
        res = lap_time(dataclasses.replace(passive, suspension=sus), track, 2, hold=coupled)
        return jnp.mean(res.lap_time_s)

    k0 = float(passive.suspension.k_f)
    grad = float(jax.grad(mean_lap)(jnp.asarray(k0)))
    h = 0.0025 * k0  # 2% had a 2.3% truncation error: the lap time is curved in k_f
    fd = (float(mean_lap(k0 + h)) - float(mean_lap(k0 - h))) / (2 * h)
    assert np.isfinite(grad) and grad != 0.0
    assert grad == pytest.approx(fd, rel=5e-3)


def test_bad_pdy2_and_aero_map_exit_2(track, capsys):
    rc = main(["laptime", "bs19-passive", "--model", "point-mass", "--track", track, "--seeds",
               "2", "--pdy2", "-3", "--json"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "pdy2" in err and len(err.splitlines()) == 1, err
    rc = main(["laptime", "bs19-passive", "--model", "point-mass", "--track", track, "--seeds", "2",
               "--aero-heave", "1000", "--json"])  # C_L < 0 below 1 mm of squat
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "aero_heave" in err and len(err.splitlines()) == 1, err
    rc = main(["laptime", "bs19-passive", "--model", "point-mass", "--track", track, "--seeds", "2",
               "--aero-pitch-loss", "1", "--json"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "aero_pitch_loss" in err and len(err.splitlines()) == 1, err


def test_no_fixed_point_exits_1(passive, track, capsys):
    with pytest.raises(LapTimeNotConverged):
        lap_time(passive, track, 2, config=LapTimeConfig(max_iterations=1))
    rc = main(["laptime", "bs19-passive", "--model", "point-mass", "--track", track, "--seeds", "2",
               "--max-iterations", "1", "--json"])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and "fixed point" in err and len(err.splitlines()) == 1, err


def test_cli_laptime_and_compare_lap_time(track, capsys):
    rc = main(["laptime", "bs19-passive", "--model", "point-mass", "--track", track, "--seeds",
               "2", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert {"setup", "track", "seeds", "base_lap_time_s", "lap_time_s"} <= set(out)
    assert out["lap_time_s"]["mean"] > out["base_lap_time_s"]
    rc = main(["compare", "bs19-passive", "bs19-passive", "--metric", "lap_time",
               "--model", "point-mass", "--track", track, "--seeds", "2", "--json"])
    out = json.loads(capsys.readouterr().out)
    m = out["metrics"]["lap_time"]
    assert rc == 0 and m["diff_mean"] == 0.0 and m["diff_ci95"] == [0.0, 0.0]


def test_a_rougher_road_costs_time_monotonically(passive, track):
    """ISO class A < B < C: each step's paired lap-time cost lies beyond its 95% interval."""
    from hics_jax import _stats

    laps = {}
    for c in "ABC":
        cfg = LapTimeConfig(road=hics_jax.RoadSpec(iso_class=c))
        laps[c] = np.asarray(lap_time(passive, track, 3, config=cfg).lap_time_s)
    for lo, hi in ("AB", "BC"):
        d = _stats.paired_difference(laps[lo], laps[hi])
        assert d.lo > 0, (lo, hi, d)


def test_optimize_for_lap_time(passive, track, capsys):
    """``optimize(objective="laptime")``: the baseline scores 1, the held gradient is the FD
    test's, the steps go downhill on the training seeds, the best is never worse held-out, and
    the random-search baseline runs on the same objective (k_f alone, the FD test's compile)."""
    from hics_jax.optimize import TrainConfig, optimize, random_search

    cfg = TrainConfig(steps=2, n_train=2, n_val=2, val_every=1, lr=0.1)
    lcfg = LapTimeConfig(track=track)
    r = optimize(passive, "k_f", objective="laptime", laptime=lcfg, config=cfg,
                 progress=False)
    assert r.initial["train"]["objective"] == 1.0
    assert r.initial["val"]["objective"] == 1.0
    lap0 = r.initial["train"]["scenarios"]["lap"]["lap_time_s"]
    assert lap0 > r.initial["train"]["scenarios"]["lap"]["base_lap_time_s"]
    steps = [h for h in r.history if "loss" in h]
    assert len(steps) == 2 and all(np.isfinite(h["grad_norm"]) and h["grad_norm"] > 0
                                   for h in steps)
    # the lap-time gradient in k_f is negative here (the FD test): Adam raises k_f
    assert r.parameters["k_f"]["final"] >= r.parameters["k_f"]["initial"]
    assert r.final["val"]["objective"] <= r.initial["val"]["objective"]
    assert r.as_json()["feasible"]
    rs = random_search(passive, "k_f", samples=1, objective="laptime", laptime=lcfg,
                       config=cfg, progress=False)
    assert rs.final["train"]["objective"] <= 1.0 and len(rs.history) == 2
    # the command line: an unknown objective is refused before any solve
    rc = main(["optimize", "bs19-passive", "--objective", "lapitme"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "objective" in err and len(err.splitlines()) == 1, err
