"""Frequency-response and mode-shape figures: the numbers behind them and the commands."""

import json

import numpy as np
import pytest

import hics_jax
from hics_jax.cli import main
from hics_jax.models import build_model, modes
from hics_jax.response import plot_modes, transmissibility
from hics_jax.response._frf import _mode_geometry


def test_quasi_static_and_high_frequency_limits(passive):
    tr = transmissibility(passive, f=np.array([1e-3, 1e3]))
    g = tr.gains
    # Lifting all four wheels slowly lifts the body as much: the four bounce gains sum to 1.
    assert g["bounce"][0].sum() == pytest.approx(1.0, rel=1e-5)
    # Far above wheel hop the wheel stands still: the tyre takes the whole road input.
    kt = np.asarray(build_model(passive).k_tyre)
    assert g["tyre_load"][1] == pytest.approx(kt, rel=2e-2)
    assert g["wheel_road"][1] == pytest.approx(np.ones(4), rel=2e-2)
    # Slowly, the wheel follows the road (small tyre deflection).
    assert np.all(g["wheel_road"][0] < 0.2)


def test_symmetric_car_symmetric_gains(his):
    g = transmissibility(his).gains
    for name in g:
        np.testing.assert_allclose(g[name][:, 0], g[name][:, 1], rtol=1e-8)  # FL vs FR
        np.testing.assert_allclose(g[name][:, 2], g[name][:, 3], rtol=1e-8)  # RL vs RR


def test_lightly_damped_peaks_sit_at_their_modes(his):
    """The HIS bounce (ζ = 0.07) and passive roll (ζ = 0.015) modes peak at their frequency."""
    tr = transmissibility(his, f=np.geomspace(0.5, 30.0, 4000))
    bounce = next(m for m in tr.modes if m.label == "bounce")
    assert tr.peaks()["bounce"]["FL"] == pytest.approx(bounce.frequency_hz, rel=0.03)
    p = hics_jax.load_setup("bs19-passive")
    tp = transmissibility(p, f=np.geomspace(0.5, 30.0, 4000))
    roll = next(m for m in tp.modes if m.label == "roll")
    assert tp.peaks()["roll"]["FL"] == pytest.approx(roll.frequency_hz, rel=0.01)


def test_mode_geometry_signs(passive):
    ms = {m.label: m for m in modes(passive)}
    z, _xw = _mode_geometry(passive, ms["roll"])
    assert np.sign(z[0]) == -np.sign(z[1]) and np.sign(z[2]) == -np.sign(z[3])
    z, _ = _mode_geometry(passive, ms["pitch"])
    assert np.sign(z[0]) == np.sign(z[1]) == -np.sign(z[2])
    z, _ = _mode_geometry(passive, ms["bounce"])
    assert np.all(np.sign(z) == np.sign(z[0]))


@pytest.mark.slow
def test_cli_frf_two_setups(tmp_path, capsys):
    out = tmp_path / "frf"
    assert main(["frf", "bs19-passive", "bs19-his", "--out", str(out), "--points", "120",
                 "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["setups"] == ["bs19-passive", "bs19-his"]
    assert [p.rsplit("/", 1)[-1] for p in payload["files"]] == [
        "frf_body.png", "frf_wheel.png", "frf.csv"]
    for f in payload["files"]:
        assert (tmp_path / "frf" / f.rsplit("/", 1)[-1]).stat().st_size > 1000
    pk = payload["peak_frequency_hz"]["bs19-his"]
    assert set(pk) == {"bounce", "roll", "pitch", "wheel_road", "tyre_load"}
    assert 0.5 <= pk["bounce"]["FL"] <= 30.0
    table = np.loadtxt(out / "frf.csv", delimiter=",", skiprows=1)
    assert table.shape == (120, 1 + 2 * 5 * 4)
    assert main(["frf", "bs19-his", "bs19-his", "bs19-his", "--out", str(out)]) == 2
    assert main(["frf", "no-such-setup", "--out", str(out)]) == 2


def test_cli_modes_plot(tmp_path, capsys):
    png = tmp_path / "modes.png"
    assert main(["modes", "bs19-his", "--plot", str(png), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert len(payload["modes"]) == 7 and payload["plot"] == str(png)
    assert png.stat().st_size > 20_000
    assert main(["modes", "bs19-his", "--json"]) == 0
    assert "plot" not in json.loads(capsys.readouterr().out)  # the pinned output is unchanged


def test_plot_modes_writes(tmp_path, passive):
    assert plot_modes(passive, tmp_path / "m.png").stat().st_size > 20_000
