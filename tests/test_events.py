"""Discrete road events: shapes, validation, and the transient response against physics."""

import json

import numpy as np
import pytest

import hics_jax
from hics_jax import InputError, RoadSpec
from hics_jax.cli import main
from hics_jax.inputs import RoadEvent, event_heights
from hics_jax.response import event_response, settle_time

SPEED, AT, DURATION = 10.0, 3.0, 2.0


# ----------------------------------------------------------------------------- shapes
@pytest.mark.parametrize("ev", [
    RoadEvent("bump", at=1.0, height=0.03, length=0.4),
    RoadEvent("pothole", at=1.0, height=0.05, length=0.3, ramp=0.1),
    RoadEvent("kerb", at=1.0, height=0.08, length=0.5, ramp=0.05),
    RoadEvent("step", at=1.0, height=-0.02, length=0.2),
])
def test_shapes_are_c1_with_exact_slopes(ev):
    s = np.linspace(0.0, 3.0, 300001)
    h, dh = event_heights([ev], s)
    assert np.all(h[0] == h[1])  # "both" by default
    # The slope is the derivative of the height (central differences), and continuous.
    fd = np.gradient(h[0], s)
    assert np.max(np.abs(fd - dh[0])) < 1e-3 * np.max(np.abs(dh[0]))
    assert np.max(np.abs(np.diff(dh[0]))) < 1e-3 * np.max(np.abs(dh[0]))
    assert h[0, 0] == 0.0 and dh[0, 0] == 0.0 and dh[0, -1] == 0.0
    extreme = {"bump": 0.03, "pothole": -0.05, "kerb": 0.08, "step": -0.02}[ev.kind]
    assert np.max(np.abs(h[0])) == pytest.approx(abs(extreme), rel=1e-6)
    assert h[0, np.argmax(np.abs(h[0]))] == pytest.approx(extreme, rel=1e-6)
    end = {"bump": 0.0, "pothole": 0.0, "kerb": 0.0, "step": -0.02}[ev.kind]
    assert h[0, -1] == pytest.approx(end, abs=1e-15)
    plateau = (s > ev.at + ev.ramp + 1e-3) & (s < ev.at + ev.ramp + ev.length - 1e-3)
    if ev.kind in ("kerb", "pothole"):
        assert np.allclose(h[0, plateau], extreme)


def test_tracks_and_sums():
    evs = [RoadEvent("bump", at=1.0, height=0.02, track="left"),
           RoadEvent("bump", at=1.0, height=0.01, track="both")]
    h, _ = event_heights(evs, np.array([1.25]))
    assert h[:, 0].tolist() == pytest.approx([0.03, 0.01])


@pytest.mark.parametrize("kw, words", [
    (dict(kind="ramp", at=1.0), "event kind"),
    (dict(kind="bump", at=1.0, height=-0.01), "event height"),
    (dict(kind="step", at=1.0, height=0.0), "event height"),
    (dict(kind="bump", at=-1.0), "event at"),
    (dict(kind="bump", at=1.0, length=0.0), "event length"),
    (dict(kind="kerb", at=1.0, ramp=0.0), "event ramp"),
    (dict(kind="bump", at=1.0, track="middle"), "event track"),
    (dict(kind="bump", at=float("nan")), "event at"),
])
def test_bad_events_refused(kw, words):
    with pytest.raises(InputError, match=words):
        RoadEvent(**kw)


def test_event_too_sharp_for_the_grid_or_beyond_the_road(passive):
    sc = hics_jax.ConstantSpeed(duration=1.0)
    with pytest.raises(InputError, match=r"event ramp: .*dx = 0.05"):
        hics_jax.simulate(passive, sc, seeds=1, road=RoadSpec(
            events=(RoadEvent("kerb", at=5.0, ramp=0.05),)))
    with pytest.raises(InputError, match=r"event at: .*beyond the road"):
        hics_jax.simulate(passive, sc, seeds=1, road=RoadSpec(
            events=(RoadEvent("bump", at=40.0),)))


def test_settle_time_definition():
    t = np.linspace(0.0, 4.0, 4001)
    x = np.where(t > 1.0, np.exp(-2.0 * (t - 1.0)), 0.0)  # hit at 1 s, falls as e^{-2t}
    st = settle_time(x[None, :, None], t, np.array([1.0]), np.zeros(1), 0.05)
    assert st[0, 0] == pytest.approx(np.log(20.0) / 2.0, abs=2e-3)
    never = settle_time(np.cos(t)[None, :, None], t, np.zeros(1), np.zeros(1), 0.05)
    assert np.isnan(never[0, 0])


# ----------------------------------------------------------------------------- physics
def _run(setup, kind, height, track, **kw):
    ev = RoadEvent(kind, at=AT, height=height, length=kw.pop("length", 0.5), track=track)
    return event_response(setup, [ev], speed=SPEED, duration=DURATION, **kw)


@pytest.fixture(scope="module")
def linear():
    return hics_jax.load_setup("bs19-passive-linear")


@pytest.fixture(scope="module")
def left_bumps(linear):
    return _run(linear, "bump", 0.01, "left"), _run(linear, "bump", 0.02, "left")


@pytest.mark.slow
def test_linear_car_response_scales_with_height(left_bumps):
    small, big = left_bumps
    for name in ("travel", "tyre_load", "body"):
        a, b = getattr(small, name), getattr(big, name)
        if name == "tyre_load":  # the dynamic load holds the aero share at speed: remove it
            a, b = a - a[:, :1], b - b[:, :1]
        scale = np.max(np.abs(b))
        assert scale > 0
        assert np.max(np.abs(2.0 * a - b)) < 1e-9 * scale, name
    assert big.peak_compression == pytest.approx(2.0 * small.peak_compression, rel=1e-9)


@pytest.mark.slow
def test_event_on_a_random_road_is_the_flat_road_response(linear, left_bumps):
    """Linear car: (random road + bump) - (random road) is the bump's response on a flat road."""
    on_road = _run(linear, "bump", 0.01, "left", iso_class="B", seeds=2)
    flat = left_bumps[0]
    # Exact up to the road table's float32 nodes: the table holds road + bump, rounded as a
    # whole, so the difference carries a rounding of up to 2^-24 of the road's height (the
    # car's gain from road to travel is about one); a broken superposition would show at
    # the bump's own scale (5 mm), seven orders above.
    rounding = 2.0**-24 * np.abs(on_road.road).max()
    assert np.max(np.abs(on_road.travel - flat.travel)) < rounding
    assert np.max(np.abs(on_road.body - flat.body)) < rounding
    # The peaks are those of the run with the road: larger than on the flat road.
    assert np.all(on_road.peak_tyre_load.mean(axis=0) > flat.peak_tyre_load[0])
    assert on_road.peak_compression == pytest.approx(
        np.broadcast_to(flat.peak_compression, (2, 4)), rel=0, abs=rounding)


def test_spectral_check_refuses_profiles_and_events(passive):
    from hics_jax.engine import spectral_prediction

    with pytest.raises(InputError, match="road: the spectral check"):
        spectral_prediction(passive, road=RoadSpec(events=(RoadEvent("bump", at=5.0),)))


@pytest.mark.slow
def test_left_bump_rolls_the_car_left_side_up_and_front_first(left_bumps):
    r = left_bumps[0]
    # Only the left track carries the bump.
    assert np.all(r.road[0, :, 1] == 0) and np.all(r.road[0, :, 3] == 0)
    assert r.road[0, :, 0].max() == pytest.approx(0.01, rel=1e-3)
    # Roll is positive when the right side goes down: lifting the left side is positive roll.
    roll = r.body[0, :, 1]
    first = np.argmax(np.abs(roll) > 0.1 * np.abs(roll).max())
    assert roll[first] > 0
    # The left wheels compress more than the right ones, the front axle first.
    assert r.peak_compression[0, 0] > r.peak_compression[0, 1]
    assert r.peak_compression[0, 2] > r.peak_compression[0, 3]
    wb = float(hics_jax.load_setup("bs19-passive-linear").vehicle.wheelbase)
    d = r.travel[0, :, 0]
    t_first = r.t[np.argmax(np.abs(d) > 0.02 * np.abs(d).max())]
    assert t_first == pytest.approx((AT - wb) / SPEED, abs=0.01)  # the front wheel, first
    # The rear wheel meets the bump one wheelbase later, and its largest compression after.
    t_rear = r.t[np.argmax(r.road[0, :, 2] > 0)]
    assert t_rear == pytest.approx(AT / SPEED, abs=0.002)
    assert r.t[np.argmax(r.travel[0, :, 2])] > t_rear
    assert r.t_hit[0] == pytest.approx((AT - wb) / SPEED)


@pytest.mark.slow
def test_step_on_a_linear_car_settles_to_the_new_level(linear, capsys, tmp_path):
    r = _run(linear, "step", 0.02, "both", length=0.1)
    # Wheels and body end up 20 mm higher; the suspension and tyre deviation go back to 0.
    assert r.body[0, -1, 0] == pytest.approx(0.02, rel=0.02)
    assert np.allclose(r.final_travel, 0.0, atol=1e-15)
    peak = np.abs(r.travel[0]).max(axis=0)
    assert np.all(np.abs(r.travel[0, -1]) < 0.03 * peak)
    assert np.all(np.isfinite(r.settle_time)) and np.all(r.settle_time < DURATION)
    load = r.tyre_load[0] - r.tyre_load[0, :1]
    assert np.all(np.abs(load[-1]) < 0.03 * np.abs(load).max(axis=0))
    # The same run through the CLI (the compiled run is reused), with its figure.
    png = tmp_path / "step.png"
    assert main(["event", "bs19-passive-linear", "--event", "step", "--height", "20 mm",
                 "--length", "0.1", "--at", str(AT), "--speed", str(SPEED), "--duration",
                 str(DURATION), "--plot", str(png), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["wheels"]) == {"FL", "FR", "RL", "RR"}
    fl = out["wheels"]["FL"]
    assert fl["peak_travel_m"] == pytest.approx(r.peak_compression[0, 0], rel=1e-12)
    assert fl["peak_tyre_load_N"] == pytest.approx(r.peak_tyre_load[0, 0], rel=1e-12)
    assert fl["settle_time_s"] == pytest.approx(r.settle_time[0, 0], rel=1e-12)
    assert png.stat().st_size > 10_000


@pytest.mark.slow
def test_peak_tyre_load_grows_with_bump_height(passive):
    lo = _run(passive, "bump", 0.01, "both")
    hi = _run(passive, "bump", 0.03, "both")
    rise_lo = lo.peak_tyre_load - lo.tyre_load[:, 0]
    rise_hi = hi.peak_tyre_load - hi.tyre_load[:, 0]
    assert np.all(rise_lo > 0) and np.all(rise_hi > 1.5 * rise_lo)
    assert np.all(hi.peak_compression > lo.peak_compression)


def test_event_cli_bad_input(capsys):
    assert main(["event", "bs19-passive", "--event", "bump", "--height", "-5 mm"]) == 2
    assert "--height" in capsys.readouterr().err
    assert main(["event", "bs19-passive", "--event", "bump", "--at", "1.0"]) == 2
    assert "--at" in capsys.readouterr().err  # behind the front wheels
    assert main(["event", "bs19-passive", "--event", "bump", "--seeds", "3"]) == 2
    assert main(["event", "bs19-passive", "--event", "bump", "--height", "3 kg"]) == 2
