"""The axle-limited, power-limited lap (hics_jax/laptime/_axle.py): the load transfer it
takes from the ride model, its calibration, live power and balance limits, bad input."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hics_jax
from hics_jax._errors import InputError
from hics_jax.laptime import AxleCar, steady_transfer
from hics_jax.laptime._axle import BS19_MU, build_mesh, lltd_curve, run_lap
from hics_jax.laptime._implicit import check_axle_grip, check_car


def _with(setup, **kw):
    return dataclasses.replace(setup, suspension=dataclasses.replace(
        setup.suspension, **{k: np.asarray(v) for k, v in kw.items()}))


def _car(name="bs19-passive", mu=BS19_MU):
    car = AxleCar.from_setup(hics_jax.load_setup(name))
    return dataclasses.replace(car, mu=jnp.asarray(mu))



def _short_track_and_calibrated(tmp_path, name: str):
    """The 70 m test track written to ``tmp_path``, and the setup at the calibrated mu."""
    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    s = hics_jax.load_setup(name)
    lap = dataclasses.replace(s.vehicle.lapsim, mu=np.asarray(BS19_MU))
    return path, dataclasses.replace(s, vehicle=dataclasses.replace(s.vehicle, lapsim=lap))

def test_steady_transfer_moves_load_by_statics_and_follows_the_arbs():
    hics_jax.enable_x64()
    s = hics_jax.load_setup("bs19-passive")
    veh = s.vehicle
    lat, lon = (np.asarray(a) for a in steady_transfer(s))
    assert abs(lat.sum()) < 1e-9 and abs(lon.sum()) < 1e-9  # transfer only moves load
    # the roll moment the tyres carry is the whole car's m h a_y (statics), to 3%
    b = np.array([veh.b1, veh.b1, veh.b2, veh.b2], float)
    moment = float(np.sum(lat * b * np.array([-1, 1, -1, 1])))
    m_h = float(veh.total_mass) * float(veh.h_cg)
    assert moment == pytest.approx(m_h, rel=0.03)
    # a stiffer front ARB moves lateral transfer to the front (Milliken's LLTD)
    front = AxleCar.from_setup(s).lateral_transfer[0]
    stiffer = AxleCar.from_setup(_with(s, arb_f=2 * float(s.suspension.arb_f)))
    assert float(stiffer.lateral_transfer[0]) > float(front) * 1.02  # 4%: tyres in series cap it
    assert float(stiffer.lateral_transfer[1]) < float(AxleCar.from_setup(s).lateral_transfer[1])


def test_bad_power_and_mu_are_refused_naming_the_key():
    car = _car()
    for p in (0.0, -1.0, 2.0e6, float("nan")):
        with pytest.raises(InputError, match="power"):
            check_car(dataclasses.replace(car, power=jnp.asarray(p)))
    with pytest.raises(InputError, match="mu"):
        check_car(dataclasses.replace(car, mu=jnp.asarray(-1.0)))


def test_the_vehicles_carry_the_axle_laps_calibrated_mu(tmp_path):
    """Both vehicle files carry ``[laptime] axle_mu`` = ``BS19_MU`` (bs19-passive's base
    lap is then the paper's 19.62 s: the test below), which the axle lap takes over the
    point-mass lap's ``[lapsim] mu``; ``AxleLapConfig(mu=...)`` overrides it, and the loader
    refuses a bad one naming the key."""
    from hics_jax.laptime import AxleLapConfig
    from hics_jax.laptime._implicit import _params

    for name in ("bs19-passive", "fs-realistic-his"):
        s = hics_jax.load_setup(name)
        assert float(s.vehicle.laptime.axle_mu) == BS19_MU
        assert float(AxleCar.from_setup(s).mu) == BS19_MU != float(s.vehicle.lapsim.mu)
    plain = dataclasses.replace(s.vehicle.laptime, axle_mu=None)
    assert float(AxleCar.from_setup(s, plain).mu) == float(s.vehicle.lapsim.mu)
    assert float(AxleCar.from_setup(s, _params(s, AxleLapConfig(mu=1.3))).mu) == 1.3
    vehicle = Path(hics_jax.__file__).parent / "configs" / "vehicles" / "bs19.toml"
    for bad in ("-1", '"1.3 m"'):
        path = tmp_path / "v.toml"
        path.write_text(vehicle.read_text().replace("axle_mu = 1.2727", f"axle_mu = {bad}"))
        with pytest.raises(InputError, match="axle_mu"):
            hics_jax.load_vehicle(str(path))


@pytest.mark.slow
def test_base_lap_is_calibrated_power_is_live_and_grip_is_checked():
    hics_jax.enable_x64()
    car = _car()
    mesh = build_mesh(car, "fs-paper")
    lap = run_lap(car, mesh)
    assert float(lap.lap_time) == pytest.approx(19.62, rel=5e-3)
    # power moves the lap: d T / d P < 0 (the end of the straights is power-limited)
    g = jax.grad(lambda p: run_lap(dataclasses.replace(car, power=p), mesh).lap_time)(car.power)
    assert float(g) < -1e-8
    slower = run_lap(dataclasses.replace(car, power=0.8 * car.power), mesh).lap_time
    assert float(slower) > float(lap.lap_time) + 1e-3
    # a tyre whose friction goes negative at the loads this lap reaches is refused
    check_axle_grip(car, lap, mesh)
    with pytest.raises(InputError, match="pdy2"):
        check_axle_grip(dataclasses.replace(car, pdy2=jnp.asarray(-1.5)), lap, mesh)


@pytest.mark.slow
def test_the_arb_split_moves_the_lap_through_lltd_with_an_interior_optimum():
    hics_jax.enable_x64()
    s = hics_jax.load_setup("bs19-passive")
    rows = lltd_curve(s, "arb_f", [0.35, 0.95, 1.4], mu=BS19_MU, keep_total="arb_r")
    lltd = [r["lltd_front"] for r in rows]
    t = [r["lap_time_s"] for r in rows]
    assert lltd[0] < lltd[1] < lltd[2]
    assert t[1] < t[0] - 0.05 and t[1] < t[2] - 0.05  # the balanced split is fastest
    # rear-limited with a soft front ARB, front-limited with a stiff one
    assert rows[0]["front_limited_share"] < 0.5 < rows[2]["front_limited_share"]
    # a scale's lap is the same whatever scales come before it (one mesh, the baseline's),
    # and the baseline's is its own mesh's: the calibrated lap
    again = lltd_curve(s, "arb_f", [1.0, 0.95], mu=BS19_MU, keep_total="arb_r")
    assert again[1]["lap_time_s"] == rows[1]["lap_time_s"]
    assert abs(again[0]["lap_time_s"] - 19.62) < 1e-3
    # a change given as a function is the same curve as the field's name gives
    total = float(s.suspension.arb_f + s.suspension.arb_r)

    def split(setup, sc):
        f = float(setup.suspension.arb_f) * sc
        return dataclasses.replace(setup, suspension=dataclasses.replace(
            setup.suspension, arb_f=np.asarray(f), arb_r=np.asarray(total - f)))

    assert lltd_curve(s, split, [0.95], mu=BS19_MU) == [rows[1]]
    with pytest.raises(InputError, match="keep_total"):
        lltd_curve(s, split, [0.95], mu=BS19_MU, keep_total="arb_r")


def test_power_and_drive_share_out_of_range_are_refused_before_any_ride():
    from hics_jax.laptime import lap_time

    s = hics_jax.load_setup("bs19-passive")
    for key, val in (("power", 2.0e6), ("driven_share", 0.0)):
        lap = dataclasses.replace(s.vehicle.lapsim, **{key: np.asarray(val)})
        bad = dataclasses.replace(s, vehicle=dataclasses.replace(s.vehicle, lapsim=lap))
        with pytest.raises(InputError, match=key):
            lap_time(bad, "fs-paper", 2)


# The 70 m test track: a standing start, a straight, one left-hand arc and a straight.
SHORT = (Path(__file__).parent / "data" / "short-axle.toml").read_text()


@pytest.mark.slow
def test_cli_axle_lap_is_the_default_converges_at_1e6_and_reports_its_residual(tmp_path,
                                                                                capsys):
    import json

    from hics_jax.cli._app import main

    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    # the default lap: the axle lap per track segment, at the vehicle's calibrated axle_mu
    rc = main(["laptime", "bs19-passive", "--track", str(path), "--seeds", "2", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["model"] == "axle" and out["params"]["mu"] == BS19_MU
    assert out["residual_s"] < 1e-6 and 1 <= out["iterations"] <= 20
    assert out["lap_time_s"]["mean"] > out["base_lap_time_s"]  # the ride costs time
    rc = main(["laptime", "bs19-passive", "--model", "point-mass", "--mu", "1.3", "--track",
               str(path), "--json"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--mu" in err and len(err.splitlines()) == 1, err


@pytest.mark.slow
def test_base_lap_gradient_matches_central_differences_in_arb_f_and_k_f(tmp_path):
    """jax.grad of the axle lap (no ride) against central differences at two steps.

    With the friction circle taken at the transferred load, the implicit longitudinal
    transfer had a fold at the cornering limit; its fixed substitutions landed on either
    branch, and this lap's gradient was 19% (``arb_f``) and 14% (``k_f``, ±1%) off."""
    from hics_jax.inputs import load_track

    hics_jax.enable_x64()
    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    s = hics_jax.load_setup("bs19-passive")
    track = load_track(str(path))
    for name in ("arb_f", "k_f"):
        v0 = float(getattr(s.suspension, name))

        def car(v, name=name):
            return dataclasses.replace(AxleCar.from_setup(_with_traced(s, name, v)),
                                       mu=jnp.asarray(BS19_MU))

        mesh = build_mesh(car(jnp.asarray(v0)), track)
        lap = jax.jit(lambda v, car=car, mesh=mesh: run_lap(car(v), mesh).lap_time)
        g = float(jax.grad(lap)(jnp.asarray(v0)))
        for step in (0.01, 0.0025):
            dv = step * v0
            cd = (float(lap(jnp.asarray(v0 + dv))) - float(lap(jnp.asarray(v0 - dv)))) / (2 * dv)
            assert g == pytest.approx(cd, rel=0.05), (name, step, g, cd)


def _with_traced(setup, name, value):
    return dataclasses.replace(setup, suspension=dataclasses.replace(
        setup.suspension, **{name: value}))


@pytest.mark.slow
def test_converged_axle_lap_is_smooth_in_k_f_on_the_short_track(tmp_path):
    """Five points over ±5% of ``k_f`` (bs19-passive, 2 seeds, 1e-6 s, the ride's step and
    the lap's grids held from the baseline): the converged lap departs from a cubic fit by
    under 0.3 ms, and moves by more than the departures (the scan is not flat)."""
    from hics_jax.laptime import AxleLapConfig, axle_lap_time

    hics_jax.enable_x64()
    path, s = _short_track_and_calibrated(tmp_path, "bs19-passive")
    cfg = AxleLapConfig(tol=1e-6, max_iterations=25).with_held_grids(s, str(path))
    v0 = float(s.suspension.k_f)
    e = np.linspace(-0.05, 0.05, 5)
    laps = [float(np.mean(np.asarray(axle_lap_time(_with(s, k_f=v0 * (1 + ei)), str(path), 2,
                                                   config=cfg).lap_time_s))) for ei in e]
    dev = np.asarray(laps) - np.polyval(np.polyfit(e, laps, 3), e)
    assert np.max(np.abs(dev)) < 3e-4, (laps, dev)
    assert np.ptp(laps) > 10 * np.max(np.abs(dev)), (laps, dev)


# Its own xdist group: the adjoint's compile is the suite's longest single build, so it runs
# beside this module's other tests rather than after them on one worker.
@pytest.mark.slow
@pytest.mark.xdist_group("laptime-axle-gradient")
def test_total_derivative_matches_central_differences_in_k_f_on_the_short_track(tmp_path):
    """``jax.grad`` of the converged mean lap through the fixed point (the implicit function
    theorem's adjoint; bs19-passive, ``k_f``, 2 seeds, 1e-6 s, coupled per mesh interval,
    the step and grids held from the baseline) against central differences of the converged
    lap at ±1% and ±0.25%: within 5% at both, and closer at the finer step (the lap is
    curved in ``k_f``: the ±1% difference carries its truncation error)."""
    from hics_jax.laptime import AxleLapConfig, axle_lap_time

    hics_jax.enable_x64()
    path, s = _short_track_and_calibrated(tmp_path, "bs19-passive")
    cfg = AxleLapConfig(track=str(path), tol=1e-6, max_iterations=25).with_held_grids(s)
    v0 = float(s.suspension.k_f)

    def mean_lap(v):
        return jnp.mean(axle_lap_time(_with_traced(s, "k_f", v), str(path), 2,
                                      config=cfg).lap_time_s)

    g = float(jax.grad(mean_lap)(jnp.asarray(v0)))
    errors = []
    for step in (0.01, 0.0025):
        dv = step * v0
        cd = (float(mean_lap(jnp.asarray(v0 + dv))) - float(mean_lap(jnp.asarray(v0 - dv)))) \
            / (2 * dv)
        errors.append(abs(g / cd - 1.0))
        assert g == pytest.approx(cd, rel=0.05), (step, g, cd)
    assert errors[1] < min(errors[0], 0.01), errors
    # the optimiser's gradient on this lap (its programs above serve it) is this one, in
    # θ = log(k_f / k_f0), of the lap over the baseline's
    from hics_jax.optimize import Limits
    from hics_jax.optimize._laptime import LapTimeEvaluator

    ev = LapTimeEvaluator(s, ["k_f"], cfg, Limits(), np.arange(2), np.arange(2, 4))
    _, j, pen, _, n_failed, g_theta = ev.value_and_grad({"k_f": jnp.asarray(0.0)})
    assert j == pytest.approx(1.0, rel=1e-12) and pen == 0.0 and n_failed == 0
    assert float(g_theta["k_f"]) == pytest.approx(g * v0 / ev.norm_train, rel=1e-9)
    # an adjoint solve that does not converge says so (the programs above serve it)
    from hics_jax.laptime import LapTimeNotConverged

    cfg = dataclasses.replace(cfg, adjoint_max_steps=1)
    with pytest.raises(LapTimeNotConverged, match="adjoint solve"):
        jax.grad(mean_lap)(jnp.asarray(v0))


def test_wheel_grip_is_pacejkas_and_sums_to_the_axle_grip():
    """``wheel_grip`` (the ride's grip, per tyre) is ``μ(F) F`` with the tyre module's
    ``μ(F)`` (friction falling with load for ``pdy2 < 0``), and an axle's two tyres at
    ``N/2 ± ΔF`` sum to ``axle_grip(N, ΔF)``, the lap's. The ride once used the opposite
    sign (a friction rising with load), so that load variation looked like a gain."""
    from hics_jax.laptime import friction

    hics_jax.enable_x64()
    car = _car()
    fz0 = float(car.fz0)
    for f in (0.3 * fz0, fz0, 2.0 * fz0):
        mu = float(friction(car.mu, car.pdy2, fz0, f))
        assert float(car.wheel_grip(jnp.asarray(f))) == pytest.approx(mu * f, rel=1e-12)
    assert float(friction(car.mu, car.pdy2, fz0, 2 * fz0)) < float(car.mu)  # pdy2 = -0.2
    n, d = 1.6 * fz0, 0.3 * fz0
    two = car.wheel_grip(jnp.asarray(0.5 * n + d)) + car.wheel_grip(jnp.asarray(0.5 * n - d))
    # to the soft clip of the transfer at N/2 (20 N wide: 0.3 N of ΔF here)
    assert float(two) == pytest.approx(float(car.axle_grip(jnp.asarray(n), jnp.asarray(d))),
                                       rel=1e-4)


@pytest.mark.slow
def test_segment_mean_coupling_finds_the_his_fixed_point_and_pairs_the_cars(tmp_path):
    """With the ride's grip change fed back per track segment, bs19-his's fixed point is
    found at 1e-6 s on the 70 m track (per mesh interval its laps wander over 6.93-7.00 s),
    and the ride costs time; each per-seed input is constant over a segment. Paired with
    bs19-passive (``compare_lap_times`` on the axle lap), each car keeps its own base lap
    (the HIS's pinned LLTD costs it time) and the difference is the mean of the per-seed
    differences."""
    from hics_jax.laptime import AxleLapConfig
    from hics_jax.study import compare_lap_times

    hics_jax.enable_x64()
    path, s = _short_track_and_calibrated(tmp_path, "bs19-his")
    _, passive = _short_track_and_calibrated(tmp_path, "bs19-passive")
    cfg = AxleLapConfig(tol=1e-6, max_iterations=14, segment_mean=True)
    comp, rp, r = compare_lap_times(passive, s, 2, track=str(path), config=cfg)
    assert r.residual_s < 1e-6 and r.iterations <= 14
    assert float(np.mean(np.asarray(r.lap_time_s))) > r.base_lap_time_s + 0.01
    x = np.asarray(r.x)
    mid = 0.5 * (r.s_m[1:] + r.s_m[:-1])
    first = mid < 30.0  # the first segment, a 30 m straight
    assert np.ptp(x[:, first], axis=1).max() < 1e-12
    a, b = np.asarray(rp.lap_time_s), np.asarray(r.lap_time_s)
    assert comp.diff.estimate == pytest.approx(float(np.mean(b - a)), abs=1e-12)
    assert r.base_lap_time_s > rp.base_lap_time_s + 1e-3
    assert np.all(a > rp.base_lap_time_s) and rp.residual_s < 1e-6


def test_cli_compare_lap_time_passes_the_axle_lap_config(monkeypatch, capsys):
    """``hics compare --metric lap_time --model axle --mu M --segment-mean`` hands
    ``compare_lap_times`` an ``AxleLapConfig`` with those settings and reports the model
    (the laps themselves are the slow test above)."""
    import json

    import hics_jax.study as study
    from hics_jax.cli._app import main
    from hics_jax.laptime import AxleLapConfig

    seen = {}

    class Lap:
        def __init__(self, x):
            self.lap_time_s, self.base_lap_time_s = np.asarray(x), 19.6
            self.breakdown_s, self.params, self.iterations = {}, {}, 5

    def fake(a, b, seeds, *, track, threshold, config):
        seen["config"] = config
        from hics_jax.study import paired

        la, lb = Lap([20.0, 20.1]), Lap([20.2, 20.25])
        return paired("lap_time_s", la.lap_time_s, lb.lap_time_s, threshold), la, lb

    monkeypatch.setattr(study, "compare_lap_times", fake)
    rc = main(["compare", "bs19-passive", "bs19-his", "--metric", "lap_time", "--model",
               "axle", "--mu", "1.2727", "--segment-mean", "--seeds", "2", "--json"])
    out = json.loads(capsys.readouterr().out)
    cfg = seen["config"]
    assert rc == 0 and out["model"] == "axle"
    assert isinstance(cfg, AxleLapConfig) and cfg.mu == 1.2727 and cfg.segment_mean
    assert cfg.tol == 1e-6 and cfg.max_iterations == 20
    assert out["metrics"]["lap_time"]["diff_mean"] == pytest.approx(0.175)
    # the default: the axle lap per track segment at each vehicle's own axle_mu
    rc = main(["compare", "bs19-passive", "bs19-his", "--metric", "lap_time", "--seeds", "2",
               "--json"])
    out = json.loads(capsys.readouterr().out)
    cfg = seen["config"]
    assert rc == 0 and out["model"] == "axle"
    assert isinstance(cfg, AxleLapConfig) and cfg.mu is None and cfg.segment_mean
    rc = main(["compare", "bs19-passive", "bs19-his", "--metric", "lap_time",
               "--no-segment-mean", "--seeds", "2", "--json"])
    capsys.readouterr()
    assert rc == 0 and not seen["config"].segment_mean


@pytest.mark.slow
def test_held_lap_roughness_in_k_b_is_the_undamped_warp_mode(tmp_path):
    """bs19-his's lap on a held trace is rough in ``k_b``: its warp wheel mode has
    ζ = 0.016 and hops the wheels. With the warp damper matched to the passive car's wheel
    modes (``warp_matched``, ζ 0.28), the same scan (5 points over ±5%, 2 seeds, the 70 m
    track, grids held) is over ten times closer to a cubic and within 1 µs of it."""
    from hics_jax.laptime import AxleLapConfig, axle_lap_time
    from hics_jax.study import warp_matched

    hics_jax.enable_x64()
    path, built = _short_track_and_calibrated(tmp_path, "bs19-his")
    damped = warp_matched(hics_jax.load_setup("bs19-passive"), built)
    e = np.linspace(-0.05, 0.05, 5)

    def departures(s):
        cfg = AxleLapConfig(tol=1e-3, max_iterations=14, segment_mean=True).with_held_grids(
            s, str(path))
        held = axle_lap_time(s, str(path), 2, config=cfg)  # any trace will do: it is held
        v0 = float(s.suspension.k_b)
        laps = [float(np.mean(np.asarray(axle_lap_time(
            _with(s, k_b=v0 * (1 + ei)), str(path), 2, config=cfg, hold=held).lap_time_s)))
            for ei in e]
        return np.abs(np.asarray(laps) - np.polyval(np.polyfit(e, laps, 3), e)).max()

    rough, smooth = departures(built), departures(damped)
    assert smooth < 1e-6, smooth
    assert rough > 10 * smooth, (rough, smooth)


def test_a_setup_without_static_equilibrium_is_refused_naming_the_mode():
    """A HIS roll unit at 1% of bs19-his's ``k_r`` is softer than the sprung weight's moment
    in roll: its stiffness matrix is not positive definite, and the steady transfer would
    put the lateral load on the inside tyres. The LLTD curve and the coupled lap refuse it
    (before any ride), naming roll; the car as built and without gravity pass."""
    from hics_jax.laptime import axle_lap_time
    from hics_jax.laptime._axle import check_static_stability

    hics_jax.enable_x64()
    s = hics_jax.load_setup("bs19-his")
    soft = _with(s, k_r=0.01 * float(s.suspension.k_r))
    check_static_stability(s)
    check_static_stability(dataclasses.replace(soft, body_gravity=False))
    with pytest.raises(InputError, match="bs19-his: no static equilibrium in roll"):
        lltd_curve(s, "k_r", [1.0, 0.01])
    with pytest.raises(InputError, match="no static equilibrium in roll"):
        axle_lap_time(soft, "fs-paper", 2)


def test_axle_only_options_are_refused_elsewhere(capsys):
    from hics_jax.cli._app import main

    for argv, key in ((["compare", "bs19-passive", "bs19-his", "--model", "axle"], "--model"),
                      (["compare", "bs19-passive", "bs19-his", "--segment-mean"],
                       "--segment-mean"),
                      (["compare", "bs19-passive", "bs19-his", "--metric", "lap_time",
                        "--model", "point-mass", "--no-segment-mean"], "--segment-mean"),
                      (["laptime", "bs19-passive", "--model", "point-mass",
                        "--segment-mean"], "--segment-mean"),
                      (["compare", "bs19-passive", "bs19-his", "--metric", "lap_time",
                        "--model", "point-mass", "--mu", "1.3"], "--mu")):
        rc = main(argv)
        err = capsys.readouterr().err.strip()
        assert rc == 2 and key in err and len(err.splitlines()) == 1, (argv, err)


def test_optimize_lap_model_options_need_the_lap_time_objective(capsys):
    from hics_jax.cli._app import main

    for argv, key in ((["optimize", "bs19-passive", "--free", "k_f", "--lap-model", "axle"],
                       "--lap-model"),
                      (["optimize", "bs19-passive", "--free", "k_f", "--objective", "laptime",
                        "--lap-model", "point-mass", "--mu", "1.3"], "--mu")):
        rc = main(argv)
        err = capsys.readouterr().err.strip()
        assert rc == 2 and key in err and len(err.splitlines()) == 1, (argv, err)
