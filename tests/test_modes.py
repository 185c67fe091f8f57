"""Modal analysis: an independent closed form, labels, and the `hics modes` JSON contract."""

import json

import equinox as eqx
import numpy as np
import pytest
from helpers import replace, with_damper_law

from hics_jax import models
from hics_jax.cli import main


def symmetric_car(setup):
    """A car with equal axles and no ARBs, so that bounce is a quarter car times four."""
    v = replace(setup.vehicle, a2=float(setup.vehicle.a1), b2=float(setup.vehicle.b1),
                m_r=float(setup.vehicle.m_f), k_tr=float(setup.vehicle.k_tf))
    s = replace(setup.suspension, k_r=float(setup.suspension.k_f), arb_f=0.0, arb_r=0.0,
                mr_r=float(setup.suspension.mr_f))
    s = eqx.tree_at(lambda x: x.damper_r, s, s.damper_f)
    return eqx.tree_at(lambda x: (x.vehicle, x.suspension), setup, (v, s))


def test_bounce_matches_quarter_car_closed_form(passive):
    car = with_damper_law(symmetric_car(passive), "linear")
    v, s = car.vehicle, car.suspension
    ms, mu = float(v.m) / 4, float(v.m_f)
    k, kt, c = float(s.k_f), float(v.k_tf), float(s.c_f)
    # Quarter car: undamped frequencies from the 2x2 problem, damped from its quartic.
    M = np.diag([ms, mu])
    K = np.array([[k, -k], [-k, k + kt]])
    w2 = np.sort(np.linalg.eigvals(np.linalg.solve(M, K)).real)
    roots = np.roots(_quarter_car_poly(ms, mu, k, kt, c))
    body_root = roots[np.argmin(np.abs(roots))]
    ms_modes = {m.label: m for m in models.modes(car)}
    bounce = ms_modes["bounce"]
    assert bounce.frequency_hz == pytest.approx(np.sqrt(w2[0]) / (2 * np.pi), rel=1e-9)
    assert bounce.damped_frequency_hz == pytest.approx(abs(body_root.imag) / (2 * np.pi), rel=1e-7)
    assert bounce.damping_ratio == pytest.approx(-body_root.real / abs(body_root), rel=1e-7)
    # Wheel hop in phase on all four wheels (front and rear are degenerate here).
    hop = ms_modes["wheel_bounce"]
    assert hop.frequency_hz == pytest.approx(np.sqrt(w2[1]) / (2 * np.pi), rel=1e-9)


def _quarter_car_poly(ms, mu, k, kt, c):
    # det([[ms s² + c s + k, -c s - k], [-c s - k, mu s² + c s + k + kt]])
    p1 = np.array([ms, c, k])
    p2 = np.array([mu, c, k + kt])
    p3 = np.array([c, k])
    return np.polysub(np.polymul(p1, p2), np.polymul(p3, p3))


def test_passive_modes_near_paper_table_a2(passive):
    by = {m.label: m.frequency_hz for m in models.modes(passive)}
    # Table A2: bounce 1.76 Hz; roll/pitch read as 5.9 / 1.9 Hz (docs/parameters.md); hop ~15 Hz.
    assert by["bounce"] == pytest.approx(1.76, rel=0.1)
    assert by["pitch"] == pytest.approx(1.9, rel=0.15)
    assert by["roll"] == pytest.approx(5.9, rel=0.1)
    assert 13 < by["wheel_hop_front"] < 17


def test_his_warp_mode_matches_paper(his):
    # Table A3's warp frequency 14.44 Hz is the wheels on their tyres alone (k_w = 0).
    by = {m.label: m for m in models.modes(his)}
    assert by["wheel_warp"].frequency_hz == pytest.approx(14.44, rel=5e-3)


@pytest.mark.parametrize("name", ["bs19-passive", "bs19-his"])
def test_modes_json_contract(name, capsys):
    assert main(["modes", name, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"setup", "model", "modes"}
    assert out["setup"] == name and out["model"] == name.split("-")[1]
    assert len(out["modes"]) == 7
    f = [m["frequency_hz"] for m in out["modes"]]
    assert f == sorted(f)
    for m in out["modes"]:
        assert set(m) == {"label", "frequency_hz", "damped_frequency_hz", "damping_ratio"}
        assert m["label"] in {"bounce", "pitch", "roll"} or m["label"].startswith("wheel_")
        assert m["damping_ratio"] > 0 and m["damped_frequency_hz"] >= 0
    labels = [m["label"] for m in out["modes"]]
    assert {"bounce", "pitch", "roll"} <= set(labels)
    assert len(set(labels)) == 7


def test_overdamped_modes_reported_with_zeta_above_one(his):
    ms = models.modes(his)
    over = [m for m in ms if m.damping_ratio > 1]
    assert over, "the paper's HIS roll/pitch damping overdamps some wheel modes"
    for m in over:
        assert m.damped_frequency_hz == 0.0
