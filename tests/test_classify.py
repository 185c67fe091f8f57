"""ISO 8608 classification: known roads of every class and of other waviness come out right."""

import json

import numpy as np
import pytest

from hics_jax.cli import main
from hics_jax.inputs import (
    classify_profile,
    eq32_class_of,
    iso8608_road,
    iso_class_of,
    iso_level,
    power_law_profile,
    profile_from_arrays,
)

LENGTH = 1000.0  # m: eight ISO octaves, seven of them with >= 2 Welch bins at 204.8 m


@pytest.mark.parametrize("k, cls", list(enumerate("ABCDEFGH")))
def test_every_class_classified_within_tolerance(k, cls):
    """Roads at the geometric mean of each class: class right, Gd(n0) within 25%, w within 0.15."""
    road = iso8608_road(k, length=LENGTH, iso_class=cls, level="geometric_mean", master_seed=7)
    res = classify_profile(road)
    truth = iso_level(cls, "geometric_mean")
    for fit in (res.overall, res.left, res.right):
        assert fit.iso_class == cls
        assert abs(fit.gd_n0_m3 / truth - 1) < 0.25, (cls, fit.gd_n0_m3 / truth)
        assert abs(fit.waviness - 2.0) < 0.15, (cls, fit.waviness)
        lo, hi = fit.gd_n0_ci95
        assert lo < fit.gd_n0_m3 < hi
    # Measured over 5 seeds x 8 classes at 1000 m: |Gd error| <= 7%, |w - 2| <= 0.04.
    assert abs(res.overall.gd_n0_m3 / truth - 1) < 0.12


@pytest.mark.parametrize("w", [1.5, 2.5])
def test_waviness_other_than_two_recovered(w):
    s, h = power_law_profile(300e-6, w, length=LENGTH, seed=11)
    res = classify_profile(profile_from_arrays(s, h[0], h[1]))
    for fit in (res.overall, res.left, res.right):
        assert abs(fit.waviness - w) < 0.15, fit.waviness
        assert abs(fit.gd_n0_m3 / 300e-6 - 1) < 0.25, fit.gd_n0_m3
        assert fit.iso_class == "C"
    # A w = 2 fit would be far off: the test tells the two apart.
    assert abs(res.overall.waviness - 2.0) > 0.35


def test_upper_level_roads_sit_on_the_limit_and_eq32_class_names_them():
    """Eq. 32 roads (the default) sit on their class's upper limit; eq32_class names them."""
    for k, cls in enumerate("ABCDEFGH"):
        res = classify_profile(iso8608_road(k, length=LENGTH, iso_class=cls))
        assert res.overall.eq32_class == cls
        assert res.overall.iso_class in (cls, "ABCDEFGH"[min(k + 1, 7)])
        if cls != "H":  # H is open above: its Eq. 32 level is two octaves above G/H
            assert res.overall.class_margin < 0.2  # within a fifth of an octave of a limit


def test_class_limits():
    assert [iso_class_of(x) for x in (1e-6, 31.9e-6, 32e-6, 8191e-6, 8192e-6, 1.0)] == list(
        "AABEFH")
    assert [eq32_class_of(iso_level(c)) for c in "ABCDEFGH"] == list("ABCDEFGH")


def test_resampled_profile_classifies_alike():
    road = iso8608_road(2, length=LENGTH, iso_class="D", level="geometric_mean")
    h = np.asarray(road.heights)
    keep = np.sort(np.random.default_rng(0).choice(road.n_points, road.n_points // 2,
                                                   replace=False))
    keep[0] = 0
    uneven = profile_from_arrays(road.s[keep], h[0, keep], h[1, keep])
    assert uneven.resampled
    a, b = classify_profile(road).overall, classify_profile(uneven).overall
    assert b.iso_class == a.iso_class == "D"
    assert b.gd_n0_m3 == pytest.approx(a.gd_n0_m3, rel=0.1)


def test_cli_road_classify_json_and_plot(tmp_path, capsys):
    csv, png = tmp_path / "road.csv", tmp_path / "psd.png"
    assert main(["road", "--iso-class", "E", "--level", "geometric_mean", "--length", "1000",
                 "--seed", "4", "--out", str(csv), "--json"]) == 0
    capsys.readouterr()
    assert main(["road-classify", str(csv), "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"iso_class", "gd_n0_m3", "waviness"} <= set(out)
    assert out["iso_class"] == "E" and abs(out["gd_n0_m3"] / 4096e-6 - 1) < 0.25
    assert set(out["tracks"]) == {"left", "right"}
    assert out["method"]["window"] == "hann" and out["method"]["overlap"] == 0.5
    assert png.stat().st_size > 10_000


def test_too_short_to_classify(tmp_path, capsys):
    csv = tmp_path / "short.csv"
    assert main(["road", "--length", "60", "--out", str(csv), "--json"]) == 0
    capsys.readouterr()
    assert main(["road-classify", str(csv)]) == 2
    err = capsys.readouterr().err
    assert "too short" in err and err.count("\n") == 1
    assert main(["road-classify", str(csv), "--dx", "-1"]) == 2
    assert "--dx: must be a finite number > 0" in capsys.readouterr().err
    assert main(["road-classify", str(csv), "--nperseg", "4"]) == 2
    assert "--nperseg" in capsys.readouterr().err
