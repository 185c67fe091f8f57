"""Quasi-steady lap simulator, tracks and CSV traces (docs/inputs.md)."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hics_jax
from hics_jax import ConfigError, InputError
from hics_jax._constants import GRAVITY as G
from hics_jax.cli import main
from hics_jax.inputs import (
    PointMass,
    Segment,
    Track,
    load_track,
    plot_lap,
    read_trace_csv,
    simulate_lap,
    trace_eval,
    trace_from_arrays,
    write_trace_csv,
)


@pytest.fixture(scope="module")
def vehicle():
    return hics_jax.load_vehicle("bs19")


@pytest.fixture(scope="module")
def car(vehicle):
    return PointMass.from_vehicle(vehicle)


@pytest.fixture(scope="module")
def fs_lap(vehicle):
    return simulate_lap(vehicle, "fs-paper")


def test_fs_paper_lap_time_calibrated(fs_lap):
    # mu is calibrated in bs19.toml so that the paper's OptimumLap time is met (19.62 s).
    assert fs_lap.lap_time == pytest.approx(19.62, rel=0.01)
    assert fs_lap.distance == pytest.approx(259.5)
    assert fs_lap.track.start == "standing" and fs_lap.v[0] == 0.0


def test_lap_time_stable_under_mesh_refinement(vehicle, fs_lap):
    coarse = simulate_lap(vehicle, "fs-paper", ds=0.5)
    assert abs(coarse.lap_time / fs_lap.lap_time - 1) < 5e-3
    fine = simulate_lap(vehicle, "fs-paper", ds=0.125)
    assert abs(fine.lap_time / fs_lap.lap_time - 1) < 1e-3


@pytest.mark.parametrize("direction", ["left", "right"])
def test_long_arc_reaches_analytic_cornering_speed(vehicle, car, direction):
    r = 25.0
    track = Track((Segment("straight", 20.0), Segment("arc", 600.0, r, direction)))
    lap = simulate_lap(car, track, ds=0.5)
    # m v²/R = mu (m g + ½ ρ A C_L v²) with no load sensitivity, solved for v.
    m = float(vehicle.total_mass)
    mu = float(vehicle.lapsim.mu)
    q = 0.5 * float(vehicle.rho) * float(vehicle.A_f) * float(vehicle.C_L)
    assert float(vehicle.lapsim.load_sensitivity) == 0.0
    v_star = math.sqrt(mu * m * G / (m / r - mu * q))
    tail = lap.s > 400.0
    np.testing.assert_allclose(lap.v[tail], v_star, rtol=1e-9)
    sign = 1.0 if direction == "left" else -1.0
    np.testing.assert_allclose(lap.a_lat[tail], sign * v_star**2 / r, rtol=1e-9)
    assert np.all(np.abs(lap.a_long[tail]) < 1e-9)
    # The resampled trace holds the same steady state, with a_lat to the left positive.
    tr = lap.trace
    late = np.asarray(tr.t) > lap.t[np.searchsorted(lap.s, 400.0)]
    np.testing.assert_allclose(np.asarray(tr.a_lat)[late], sign * v_star**2 / r, rtol=1e-9)


def test_load_sensitivity_lowers_cornering_speed(car):
    sens = dataclasses.replace(car, load_sensitivity=0.2)
    k = 1 / 30.0
    v0, v1 = float(car.corner_speed(k)), float(sens.corner_speed(k))
    assert v1 < v0
    # At the returned speed the lateral demand equals the (load-sensitive) grip.
    assert v1**2 * k == pytest.approx(float(sens.lateral_limit(v1)), rel=1e-9)


def test_straight_power_limit_and_kinematics(vehicle, car):
    # the raw quasi-steady solution (no pedal filter): its intervals are exact
    lap = simulate_lap(car, Track((Segment("straight", 2000.0),)), ds=0.5, dt=0.01,
                       jerk_time=0.0)
    v, a, t = lap.v, lap.a_long, lap.t
    # Each interval has the constant acceleration that links its end speeds and times.
    np.testing.assert_allclose(np.diff(v) / np.diff(t), a[:-1], rtol=1e-9, atol=1e-12)
    # On the time grid a_long = dv/dt: central differences differ from the sampled interval
    # accelerations by at most the change of a over two steps.
    tr = lap.trace
    tv, vv, av = (np.asarray(x) for x in (tr.t, tr.v, tr.a_long))
    dvdt = (vv[2:] - vv[:-2]) / (tv[2:] - tv[:-2])
    slack = np.abs(np.diff(av)[1:]) + np.abs(np.diff(av)[:-1]) + 1e-9
    assert np.all(np.abs(dvdt - av[1:-1]) <= slack)
    # Power: m a v + (D + R) v <= P, at the interval's mean speed (Heun's two stages bracket it).
    vm = 0.5 * (v[1:] + v[:-1])
    p_used = (float(vehicle.total_mass) * a[:-1] + car.drag(vm) + car.rolling(vm)) * vm
    p_max = float(vehicle.lapsim.power)
    assert np.max(p_used) <= p_max * (1 + 2e-3)
    assert np.max(p_used) >= 0.99 * p_max  # the power limit is reached, not dodged
    # Traction limit at low speed: a = (share mu N - D - R) / m.
    a0 = (car.driven_share * car.grip(0.0) - car.rolling(0.0)) / car.mass
    assert a[0] == pytest.approx(a0, rel=1e-3)
    # Top speed: P = v (½ ρ A C_D v² + C_rr (m g + ½ ρ A C_L v²)), solved as a cubic.
    ra = 0.5 * car.rho * car.area
    coef = [ra * (car.drag_coefficient + car.rolling_resistance * car.lift_coefficient), 0.0,
            car.rolling_resistance * car.mass * G, -car.power]
    v_top = max(r.real for r in np.roots(coef) if abs(r.imag) < 1e-9)
    assert v[-1] == pytest.approx(v_top, rel=5e-3)
    assert np.all(v[-200:] <= v_top * (1 + 1e-9))


def test_braking_point_no_aero_analytic():
    # Without aero, drag and rolling resistance, braking is exactly mu g: the car must start
    # braking (v1² - v2²) / (2 mu g) before the corner; accelerating it has share * mu g.
    car = PointMass(mass=250.0, mu=1.2, load_sensitivity=0.0, power=1e9, rho=1.2, area=1.0,
                    lift_coefficient=0.0, drag_coefficient=0.0, rolling_resistance=0.0,
                    driven_share=0.5)
    r = 15.0
    track = Track((Segment("straight", 100.0), Segment("arc", 30.0, r, "right")))
    lap = simulate_lap(car, track, ds=0.05, transition_length=0.0, jerk_time=0.0)
    v2 = math.sqrt(1.2 * G * r)
    a_acc, a_brk = 0.5 * 1.2 * G, 1.2 * G
    # Accelerating from rest and braking to v2 meet where 2 a_acc s = v2² + 2 a_brk (100 - s).
    s_brake = (v2**2 + 2 * a_brk * 100.0) / (2 * (a_acc + a_brk))
    v_peak = math.sqrt(2 * a_acc * s_brake)
    assert lap.v.max() == pytest.approx(v_peak, rel=1e-3)
    assert lap.s[np.argmax(lap.v)] == pytest.approx(s_brake, abs=0.06)
    braking = (lap.s[:-1] > s_brake + 0.1) & (lap.s[1:] < 100.0)
    np.testing.assert_allclose(lap.a_long[:-1][braking], -a_brk, rtol=1e-9)
    np.testing.assert_allclose(lap.v[lap.s >= 100.0], v2, rtol=1e-9)
    t_analytic = (v_peak / a_acc + (v_peak - v2) / a_brk) + 30.0 / v2
    assert lap.lap_time == pytest.approx(t_analytic, rel=1e-3)


def test_braking_within_envelope_and_speed_continuous(vehicle, car):
    # the raw quasi-steady speed on the raw track (corners start at their full curvature)
    lap = simulate_lap(vehicle, "fs-paper", transition_length=0.0, jerk_time=0.0)
    v, a = lap.v, lap.a_long[:-1]
    assert np.all(v <= lap.v_limit * (1 + 1e-12))
    # Heun's stages use the envelope at the interval's two end speeds; the limit there is
    # at most the larger of the two (straight-line limits: any lateral load lowers them).
    brk = np.maximum(car.brake_limit(v[1:]), car.brake_limit(v[:-1]))
    acc = np.maximum(car.accel_limit(v[1:]), car.accel_limit(v[:-1]))
    assert np.all(-a <= brk * (1 + 1e-9))
    assert np.all(a <= acc * (1 + 1e-9))
    # Combined: inside the friction ellipse of the net accelerations. Speed varies across an
    # interval, so bracket it: lateral demand at the slower end, the envelope at the faster.
    vm = np.maximum(v[1:], v[:-1])
    ay = np.minimum(v[1:], v[:-1]) ** 2 * np.abs(lap.curvature)
    ratio = (ay / car.lateral_limit(vm)) ** 2 + (np.minimum(a, 0) / car.brake_limit(vm)) ** 2
    assert np.all(ratio <= 1 + 1e-12)
    assert ratio.max() > 0.999  # the car does use the whole ellipse somewhere
    # Continuous speed: no step larger than what the envelope allows over one interval.
    dv2 = np.abs(np.diff(v**2))
    assert np.all(dv2 <= 2 * np.diff(lap.s) * np.maximum(brk, acc) * (1 + 1e-9))
    # Every corner is entered at no more than its cornering speed, and the car does brake.
    assert a.min() < -0.9 * G
    for seg_start, seg in zip(np.cumsum([0] + [s.length for s in lap.track.segments]),
                              lap.track.segments, strict=False):
        if seg.kind == "arc":
            i = np.searchsorted(lap.s, seg_start)
            assert v[i] <= car.corner_speed(seg.curvature) * (1 + 1e-12)


def test_smooth_lap_has_bounded_jerk_and_stays_in_its_envelope(vehicle, car, fs_lap):
    """The default lap: clothoid transitions and a jerk-limited speed (docs/inputs.md).

    The raw trace of arcs and straights jumps by ±12 m/s² in a_lat and from -16.5 m/s² to 0
    in a_long within one 0.01 s sample (thousands of m/s³); the default one changes no faster
    than a few hundred m/s³, never drives faster than the raw quasi-steady speed at the same
    place, and keeps the calibrated lap time."""
    from hics_jax.inputs import largest_jerk

    raw = simulate_lap(vehicle, "fs-paper", transition_length=0.0, jerk_time=0.0)
    j_raw, j = largest_jerk(raw.trace), largest_jerk(fs_lap.trace)
    assert j_raw["a_lat"][0] > 2000 and j_raw["a_long"][0] > 1000
    assert j["a_lat"][0] < 150 and j["a_long"][0] < 250  # 2 Δa / jerk_time ≈ 220
    tr = fs_lap.trace
    v, a_lat, a_long = (np.asarray(x) for x in (tr.v, tr.a_lat, tr.a_long))
    # never beyond the grip: |a_lat| within the lateral limit at every sample
    assert np.all(np.abs(a_lat) <= car.lateral_limit(v) * (1 + 1e-9))
    assert a_long.min() >= -float(car.brake_limit(v.max())) * (1 + 1e-3)
    # below the same car's raw speed at the same place (the pedal filter brakes earlier)
    same_track = simulate_lap(vehicle, "fs-paper", jerk_time=0.0)
    assert np.all(fs_lap.v <= same_track.v * (1 + 1e-12))
    # and the trace is consistent: v' = a_long, s' = v
    tv = np.asarray(tr.t)
    np.testing.assert_allclose(np.gradient(v, tv), a_long, atol=1e-9)
    assert tr.distance == pytest.approx(259.5, abs=1e-3)


def test_csv_trace_with_steps_is_taken_as_it_is_and_warned(tmp_path):
    from hics_jax.inputs import largest_jerk

    t = np.linspace(0.0, 2.0, 201)
    a_lat = np.where(t < 1.0, 0.0, 12.0)  # a 12 m/s² step in one sample: 1200 m/s³
    rows = "\n".join(f"{a},{b},0,{c}" for a, b, c in zip(t, np.full(t.size, 15.0), a_lat,
                                                          strict=True))
    p = tmp_path / "steps.csv"
    p.write_text("t,v,a_long,a_lat\n" + rows + "\n")
    with pytest.warns(UserWarning, match="column 'a_lat' steps at t = 0.99"):
        tr = read_trace_csv(p)
    np.testing.assert_array_equal(np.asarray(tr.a_lat), a_lat)  # untouched
    smooth = read_trace_csv(p, smoothing=0.2)
    assert largest_jerk(smooth)["a_lat"][0] == pytest.approx(120.0, rel=1e-9)  # 2 Δa / 0.2
    assert float(smooth.a_lat[0]) == 0.0 and float(smooth.a_lat[-1]) == 12.0


def test_flying_lap_is_periodic(vehicle):
    track = dataclasses.replace(load_track("fs-paper"), start="flying")
    lap = simulate_lap(vehicle, track)
    assert lap.v[0] > 10.0
    assert lap.v[0] == pytest.approx(lap.v[-1], rel=1e-9)
    assert lap.lap_time < simulate_lap(vehicle, "fs-paper").lap_time


def test_track_map_geometry():
    t = load_track("fs-paper")
    x, y, psi = t.centre_line(np.array([0.0, 60.0, 130.0]))
    np.testing.assert_allclose([x[1], y[1]], [60.0, 0.0], atol=1e-12)
    # The 20 m left arc of 70 m turns 3.5 rad anticlockwise about (60, 20).
    np.testing.assert_allclose(psi[2], 3.5)
    np.testing.assert_allclose(np.hypot(x[2] - 60.0, y[2] - 20.0), 20.0)
    # Heading is the integral of the signed curvature.
    s = np.linspace(0, t.length, 2000)
    _, _, p = t.centre_line(s)
    assert p[-1] == pytest.approx(sum(seg.curvature * seg.length for seg in t.segments))


BAD_TRACKS = [
    ('type = "arc"\nradius = "-9 m"\nlength = 10\ndirection = "left"', "segment 2 (arc)",
     "radius must be > 0"),
    ('type = "arc"\nradius = 0\nlength = 10\ndirection = "left"', "segment 2 (arc)",
     "radius must be > 0"),
    ('type = "straight"\nlength = 0', "segment 2 (straight)", "length must be > 0"),
    ('type = "straight"\nlength = "-5 m"', "segment 2 (straight)", "length must be > 0"),
    ('type = "hairpin"\nlength = 5', "segment 2", "unknown type 'hairpin'"),
    ('type = "arc"\nlength = 10\ndirection = "left"', "segment 2 (arc)", "missing key 'radius'"),
    ('length = 10', "segment 2", "missing key 'type'"),
    ('type = "straight"\nlength = 10\nbank = 3', "segment 2 (straight)", "unknown key 'bank'"),
    ('type = "straight"\nlength = "nan m"', "segment 2 (straight) length", "not a finite"),
    ('type = "straight"\nlength = "10 s"', "segment 2 (straight) length", "dimension"),
    ('type = "arc"\nradius = 9\nlength = 10\ndirection = "up"', "segment 2 (arc) direction",
     "'left' or 'right'"),
]


@pytest.mark.parametrize(("body", "where", "what"), BAD_TRACKS)
def test_bad_tracks_refused(tmp_path, capsys, body, where, what):
    path = tmp_path / "bad.toml"
    path.write_text(f'name = "bad"\n[[segment]]\ntype = "straight"\nlength = 5\n'
                    f"[[segment]]\n{body}\n")
    with pytest.raises(ConfigError) as err:
        load_track(path)
    msg = str(err.value)
    assert msg.startswith(f"bad.toml {where}") and what in msg, msg
    assert main(["lap", "bs19", "--track", str(path), "--json"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and where in cap.err


@pytest.mark.parametrize(
    ("text", "what"),
    [
        ('name = "empty"\n', "track is empty"),
        ("segment = []\n", "track is empty"),
        ('start = "rolling"\n[[segment]]\ntype = "straight"\nlength = 5\n', "start"),
        ('laps = 2\n[[segment]]\ntype = "straight"\nlength = 5\n', "unknown key 'laps'"),
    ],
)
def test_bad_track_files_refused(tmp_path, capsys, text, what):
    path = tmp_path / "t.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=what):
        load_track(path)
    assert main(["lap", "bs19", "--track", str(path)]) == 2
    assert what in capsys.readouterr().err


def test_trace_csv_round_trip(tmp_path, fs_lap):
    path = write_trace_csv(fs_lap.trace, tmp_path / "lap.csv")
    assert path.read_text().splitlines()[0] == "t,s,v,a_long,a_lat"
    back = read_trace_csv(path)
    for key in ("t", "s", "v", "a_long", "a_lat"):
        np.testing.assert_allclose(np.asarray(getattr(back, key)),
                                   np.asarray(getattr(fs_lap.trace, key)), rtol=0, atol=1e-12)
    assert back.dt == pytest.approx(fs_lap.trace.dt, rel=1e-12)
    assert back.distance == pytest.approx(fs_lap.distance, abs=1e-3)


def test_trace_csv_uneven_extra_columns(tmp_path):
    p = tmp_path / "log.csv"
    p.write_text("gear,a_lat,t,v,a_long\n2,0,10.0,5,1\n2,1,10.5,5.5,1\n3,2,11.5,6.5,1\n")
    tr = read_trace_csv(p)
    assert tr.t[0] == 0.0 and tr.lap_time == pytest.approx(1.5)
    assert tr.dt == pytest.approx(0.75) and tr.n_points == 3  # the median step, fitted to t
    fine = read_trace_csv(p, dt=0.25)
    assert fine.n_points == 7
    np.testing.assert_allclose(np.asarray(fine.a_lat), [0, 0.5, 1, 1.25, 1.5, 1.75, 2])
    np.testing.assert_allclose(np.asarray(tr.v), 5.0 + np.asarray(tr.t), rtol=1e-12)
    assert tr.distance == pytest.approx(5.0 * 1.5 + 0.5 * 1.5**2)


@pytest.mark.parametrize(
    ("text", "what"),
    [
        ("t,v,a_long\n0,1,0\n1,1,0\n", "missing column 'a_lat'"),
        ("t,v,a_long,a_lat\n0,1,0,0\n0,1,0,0\n", "column 't' row 2"),
        ("t,v,a_long,a_lat\n0,1,0,0\n1,nan,0,0\n", "column 'v' row 2"),
        ("t,v,a_long,a_lat\n0,1,0,0\n1,-2,0,0\n", "column 'v' row 2: speed must be >= 0"),
        ("t,v,a_long,a_lat\n0,1,0,0\n1,1,x,0\n", "column 'a_long' row 2"),
        ("t,v,a_long,a_lat\n0,1,0,0\n", "at least two samples"),
        ("", "empty file"),
    ],
)
def test_bad_traces_refused(tmp_path, capsys, text, what):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(InputError, match=what):
        read_trace_csv(p)
    assert main(["lap", "bs19", "--track", str(p), "--json"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.csv" in err


def test_trace_eval_in_jax(fs_lap):
    tr = fs_lap.trace
    f = jax.jit(jax.vmap(trace_eval, in_axes=(None, 0)))
    tg = np.asarray(tr.t)
    smp = f(tr, jnp.asarray(tg[::7]))
    np.testing.assert_allclose(np.asarray(smp.v), np.asarray(tr.v)[::7], atol=1e-12)
    np.testing.assert_allclose(np.asarray(smp.s), np.asarray(tr.s)[::7], atol=1e-9)
    # ds/dt = v everywhere (central differences of s against v, off the grid nodes too).
    t = np.linspace(0.013, tr.lap_time - 0.013, 701)
    h = 1e-6
    sp, sm, mid = f(tr, jnp.asarray(t + h)), f(tr, jnp.asarray(t - h)), f(tr, jnp.asarray(t))
    np.testing.assert_allclose((np.asarray(sp.s) - np.asarray(sm.s)) / (2 * h),
                               np.asarray(mid.v), atol=1e-6)
    # The distance on the time grid agrees with the exact lap distance.
    assert tr.distance == pytest.approx(fs_lap.distance, abs=1e-3)
    # Past the end the speed is held and s keeps growing at it.
    end = trace_eval(tr, tr.lap_time + 2.0)
    assert float(end.v) == pytest.approx(float(tr.v[-1]))
    assert float(end.s) == pytest.approx(tr.distance + 2.0 * float(tr.v[-1]))
    # float32 works under strict promotion.
    e32 = trace_eval(tr, jnp.asarray(3.0, jnp.float32))
    assert e32.v.dtype == jnp.float32


def test_trace_from_arrays_checks():
    with pytest.raises(InputError, match="column 't' row 3"):
        trace_from_arrays([0, 1, 1], [1, 1, 1], [0, 0, 0], [0, 0, 0])


@pytest.mark.slow
def test_cli_lap(tmp_path, capsys, fs_lap):
    out = tmp_path / "trace.csv"
    rc = main(["lap", "bs19-passive", "--track", "fs-paper", "--out", str(out), "--plot",
               str(tmp_path / "plots"), "--json"])
    assert rc == 0
    p = json.loads(capsys.readouterr().out)
    assert p["lap_time_s"] == pytest.approx(fs_lap.lap_time, rel=1e-12)
    assert p["distance_m"] == pytest.approx(259.5)
    assert p["track"] == "fs-paper" and p["vehicle"] == "BS19" and p["start"] == "standing"
    for key in ("v_max_mps", "v_min_mps", "a_lat_max_mps2", "a_long_max_mps2",
                "a_long_min_mps2"):
        assert math.isfinite(p[key])
    assert p["a_long_min_mps2"] < 0 < p["a_long_max_mps2"]
    assert out.read_text().splitlines()[0] == "t,s,v,a_long,a_lat"
    assert {x.split("/")[-1] for x in p["plots"]} == {"lap_traces.png", "track_map.png",
                                                      "ggv.png"}
    # A CSV trace as the track: the lap is the trace.
    assert main(["lap", "bs19", "--track", str(out), "--plot", str(tmp_path / "t.png"),
                 "--json"]) == 0
    q = json.loads(capsys.readouterr().out)
    assert q["source"] == "trace"
    assert q["lap_time_s"] == pytest.approx(p["lap_time_s"], rel=1e-9)
    assert q["distance_m"] == pytest.approx(p["distance_m"], abs=1e-3)
    # A vehicle file path works too, and bad vehicles or options exit 2 with one line.
    veh = hics_jax._config.config_dir() / "vehicles" / "bs19.toml"
    assert main(["lap", str(veh), "--json"]) == 0
    capsys.readouterr()
    for argv in (["lap", "bs20"], ["lap", "bs19", "--track", "nowhere"],
                 ["lap", "bs19", "--ds", "0"]):
        assert main(argv) == 2
        assert capsys.readouterr().err.count("\n") == 1


def test_plot_lap_single_png(tmp_path, car, fs_lap):
    (path,) = plot_lap(fs_lap, tmp_path / "lap.png", car)
    assert path.stat().st_size > 20_000
    with pytest.raises(InputError, match=r"^out: expected a \.png"):  # the parameter's name
        plot_lap(fs_lap, tmp_path / "lap.pdf", car)


def test_cli_names_the_plot_flag(tmp_path, capsys):
    assert main(["lap", "bs19", "--plot", str(tmp_path / "lap.pdf")]) == 2
    assert capsys.readouterr().err.startswith("hics: error: --plot: expected a .png")
