"""Contact and travel metrics through the engine, the config tables that set them, and an
independent reference (tests/reference_car.py: numpy equations, scipy DOP853, events)."""

import dataclasses

import numpy as np
import pytest

import hics_jax
from hics_jax import ConfigError
from hics_jax.cli import main
from hics_jax.engine import CONTACT_METRICS, METRICS
from hics_jax.models import WHEELS

ROUGH = hics_jax.RoadSpec(iso_class="C")
SHORT = hics_jax.ConstantSpeed(speed=25.0, duration=2.0)


def _passive(contact):
    return dataclasses.replace(hics_jax.load_setup("bs19-passive-linear"),
                               tyre=hics_jax.Tyre(contact=contact, law="exact"))


@pytest.fixture(scope="module")
def rough_runs():
    """The passive car with linear dampers, bilateral and unilateral, 2 s on class C, at the
    a-priori RK4 step: the contact metrics are read on the step grid, and the pilot's larger
    step (chosen for the RMS/std metrics) would blur the lift-offs the reference times."""
    one = hics_jax.SolverConfig(metric_tol=None)
    return {c: hics_jax.simulate(_passive(c), SHORT, seeds=3, road=ROUGH, solver=one)
            for c in ("linear", "unilateral")}


@pytest.mark.slow
def test_contact_metrics_every_run_and_unilateral_never_negative(rough_runs):
    assert set(CONTACT_METRICS) <= set(METRICS)
    uni, lin = rough_runs["unilateral"], rough_runs["linear"]
    for res in (uni, lin):
        assert bool(res.ok.all())
        for w in WHEELS:
            loss = np.asarray(res.metrics[f"contact_loss_{w}"])
            assert np.all((loss >= 0) & (loss <= 1))
            assert np.all(np.asarray(res.metrics[f"travel_{w}_max"]) > 0)
            assert np.all(np.asarray(res.metrics[f"bump_stop_{w}"]) == 0)  # no stops here
    # class C at 25 m/s lifts the wheels: the linear tyre pulls, the unilateral one never
    mins_uni = np.stack([np.asarray(uni.metrics[f"tyre_load_{w}_min"]) for w in WHEELS])
    mins_lin = np.stack([np.asarray(lin.metrics[f"tyre_load_{w}_min"]) for w in WHEELS])
    assert mins_uni.min() >= 0.0 and mins_lin.min() < -500.0
    assert float(np.asarray(uni.metrics["contact_loss_FL"]).mean()) > 0.05


@pytest.mark.slow
@pytest.mark.parametrize("contact", ["linear", "unilateral"])
def test_contact_loss_matches_an_independent_reference(rough_runs, contact):
    """contact_loss and tyre_load_min of the passive car, class C, 25 m/s: the engine (RK4
    at its automatic step, crossings interpolated) against the same equations written out
    in numpy and solved by DOP853 at rtol 1e-10 with the lift-offs found as events."""
    from reference_car import run

    from hics_jax.inputs import iso8608_road

    res = rough_runs[contact]
    road = iso8608_road(0, length=25.0 * 2.0 + 10.0, iso_class="C", dx=0.05, master_seed=0)
    frac, low = run(_passive(contact), road, 25.0, 2.0, contact)
    eng = np.array([float(res.metrics[f"contact_loss_{w}"][0]) for w in WHEELS])
    eng_low = np.array([float(res.metrics[f"tyre_load_{w}_min"][0]) for w in WHEELS])
    assert frac[0] > 0.05  # the front-left wheel does lift on this road
    np.testing.assert_allclose(eng, frac, atol=2e-3)
    np.testing.assert_allclose(eng_low, low, atol=25.0)  # the step grid misses <= ~20 N


@pytest.mark.slow
def test_bilateral_contact_loss_near_the_spectral_gaussian_prediction():
    """For the bilateral linear car the tyre load is a stationary sum of random-phase
    sinusoids: P(lifted) ≈ Φ(-(F0 + mean) / σ) with σ from the spectral prediction. The road's
    fixed amplitudes make its tails a little lighter than Gaussian (kurtosis below 3), so the
    Monte Carlo fraction sits slightly below, within 10 %.

    At a 2 ms step: the default step is chosen for the RMS/std metrics, and at its 6-8 ms the
    lifted time, interpolated linearly between step ends, reads 3-5 % low on this road
    (docs/solver.md), which would blur the comparison."""
    from scipy.stats import norm

    from hics_jax.engine import spectral_prediction

    setup = hics_jax.load_setup("bs19-passive-linear")
    sc = hics_jax.ConstantSpeed(duration=8.0)
    res = hics_jax.simulate(setup, sc, seeds=16, road=ROUGH,
                            solver=hics_jax.SolverConfig(dt=2e-3))
    pred = spectral_prediction(setup, sc, ROUGH)
    f0 = np.asarray(hics_jax.models.build_model(setup).static_load)
    for i, w in enumerate(("FL", "RL")):
        p = pred[f"tyre_load_{w}"]
        mean = np.sqrt(p["rms2"] - p["std2"])
        expect = norm.cdf(-(f0[2 * i] + mean) / p["std"])
        got = float(np.asarray(res.metrics[f"contact_loss_{w}"]).mean())
        assert got == pytest.approx(expect, rel=0.1)


# --- config ----------------------------------------------------------------------------------

def _write(tmp_path, body, base="bs19-passive"):
    p = tmp_path / "s.toml"
    p.write_text(f'extends = "{base}"\nname = "s"\n' + body)
    return p


def test_tyre_and_stop_tables_in_an_extends_file(tmp_path):
    p = _write(tmp_path, 'body_gravity = false\n[tyre]\ncontact = "unilateral"\nlaw = "exact"\n'
               'damping = "120 N*s/m"\n[stops]\ngap_bump = "25 mm"\nrate_bump = "50 N/mm"\n'
               'gap_droop_r = "30 mm"\nrate_droop_r = "20 N/mm"\n')
    s = hics_jax.load_setup(p)
    assert (s.tyre.contact, s.tyre.law, s.body_gravity) == ("unilateral", "exact", False)
    assert float(s.vehicle.c_tf) == float(s.vehicle.c_tr) == 120.0
    st = s.stops
    assert float(st.gap_bump_f) == float(st.gap_bump_r) == 0.025
    assert float(st.rate_bump_r) == 5e4 and float(st.rate_droop_f) == 0.0
    assert float(st.gap_droop_r) == 0.03 and float(st.rate_droop_r) == 2e4
    # the built-ins: unilateral by default, the -linear ones bilateral
    assert hics_jax.load_setup("bs19-his").tyre.contact == "unilateral"
    assert hics_jax.load_setup("bs19-his-linear").tyre.contact == "linear"
    # the registry knows c_t, and the setup writer keeps the tables
    from hics_jax._registry import get_value
    from hics_jax.optimize._io import write_setup_toml

    assert float(get_value(s, "c_t")) == 120.0
    back = hics_jax.load_setup(write_setup_toml(s, tmp_path / "back.toml"))
    assert back.tyre == s.tyre and back.body_gravity is False
    assert float(back.stops.rate_droop_r) == 2e4 and float(back.vehicle.c_tr) == 120.0


@pytest.mark.parametrize(("body", "what"), [
    ('[tyre]\ncontact = "sticky"\n', "[tyre] contact: expected one of linear, unilateral"),
    ('[tyre]\nlaw = "soft"\n', "[tyre] law: expected one of exact, smooth"),
    ('[tyre]\ndamping = "-5 N*s/m"\n', "[tyre] damping: must be >= 0"),
    ('[tyre]\ndamping = "5 N"\n', "[tyre] damping"),
    ('[tyre]\ngrip = 1\n', "[tyre]: unknown key 'grip'"),
    ('[stops]\nrate_bump = "-1 N/mm"\n', "[stops] rate_bump: must be >= 0"),
    ('[stops]\ngap_bump_f = "-2 mm"\n', "[stops] gap_bump_f: the gap must exceed the static"),
    ('[stops]\ngap_bump = "0 mm"\n', "[stops] gap_bump: the gap must exceed the static"),
    ('[stops]\ngap_bump = "5 mm"\ngap_bump_f = "6 mm"\n', "give gap_bump or gap_bump_f"),
    ('body_gravity = "no"\n', "body_gravity: expected true or false"),
])
def test_bad_tyre_and_stop_tables_refused(tmp_path, capsys, body, what):
    p = _write(tmp_path, body, base="bs19-his")
    with pytest.raises(ConfigError, match=None) as err:
        hics_jax.load_setup(p)
    assert what in str(err.value), str(err.value)
    assert main(["simulate", str(p), "--seeds", "2", "--json"]) == 2
    err_text = capsys.readouterr().err
    assert err_text.count("\n") == 1 and what in err_text


def test_csv_trace_with_nan_acceleration_refused(tmp_path, capsys):
    p = tmp_path / "nan.csv"
    p.write_text("t,v,a_long,a_lat\n0,10,0,0\n0.5,10,nan,0\n1,10,0,0\n")
    assert main(["simulate", "bs19-passive", "--scenario", "lap", "--track", str(p),
                 "--seeds", "2", "--json"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "column 'a_long' row 2" in err
