"""Measured road profiles: reading, validation with line numbers, resampling, the engine hook."""

import numpy as np
import pytest

import hics_jax
from hics_jax import InputError, RoadSpec
from hics_jax.cli import main
from hics_jax.engine._metrics import CONTACT_METRICS
from hics_jax.inputs import iso8608_road, load_profile, profile_from_arrays, read_profile_csv

DURATION = 1.0  # 25 m at 25 m/s; the engine's road is 25 + 10 m (margin)


def _write(path, rows, header="s,left,right"):
    lines = [header] + [",".join(str(v) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _good_rows(n=10, dx=0.1):
    return [(i * dx, 0.001 * np.sin(i), 0.0) for i in range(n)]


@pytest.mark.parametrize(
    "case, line, words",
    [
        ("nan", 5, "left is nan"),
        ("nonmonotonic", 7, "does not increase"),
        ("repeated_s", 4, "does not increase"),
        ("missing_column", 1, "missing column(s) right"),
        ("bad_header", 2, "bad header 's,left,height'"),
        ("too_few_rows", 4, "too short"),
        ("fields", 6, "expected 3 fields"),
        ("not_a_number", 3, "not a number"),
        ("inf", 9, "right is inf"),
    ],
)
def test_bad_profile_exit_2_with_line(tmp_path, capsys, case, line, words):
    rows = _good_rows()
    header = "s,left,right"
    body = None
    if case == "nan":
        rows[3] = (rows[3][0], "nan", 0.0)
    elif case == "nonmonotonic":
        rows[5] = (0.2, 0.0, 0.0)
    elif case == "repeated_s":
        rows[2] = (rows[1][0], 0.0, 0.0)
    elif case == "missing_column":
        header = "s,left"
    elif case == "bad_header":
        header = "# a survey\ns,left,height"
    elif case == "too_few_rows":
        rows = rows[:3]
    elif case == "fields":
        body = [header] + [",".join(map(str, r)) for r in rows]
        body[5] += ",1.0"
    elif case == "not_a_number":
        rows[1] = (rows[1][0], "0.0x1", 0.0)
    elif case == "inf":
        rows[7] = (rows[7][0], 0.0, "inf")
    p = tmp_path / f"{case}.csv"
    if body is not None:
        p.write_text("\n".join(body) + "\n")
    else:
        _write(p, rows, header)
    assert main(["road-classify", str(p), "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1, err  # one line, no traceback
    assert f"line {line}:" in err and words in err, err
    assert p.name in err
    # The same refusal through the Python API, as an InputError.
    with pytest.raises(InputError, match=f"line {line}:"):
        RoadSpec(file=str(p))


def test_profile_too_short_for_the_run(tmp_path, capsys):
    road = iso8608_road(0, length=20.0)
    p = tmp_path / "short.csv"
    h = np.asarray(road.heights)
    np.savetxt(p, np.column_stack([road.s, h[0], h[1]]), delimiter=",", header="s,left,right",
               comments="")
    # 25 m driven at 25 m/s for 1 s, plus the wheelbase: 20 m is not enough. No compile needed.
    rc = main(["simulate", "bs19-passive", "--duration", "1", "--road-file", str(p), "--json"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "line 401:" in err and "too short" in err and "wheelbase" in err, err
    assert main(["simulate", "bs19-passive", "--detrend", "--json"]) == 2


def test_uniform_file_kept_and_mean_removed(tmp_path):
    s = np.arange(0.0, 30.0, 0.05)
    left, right = 0.02 + 0.003 * np.sin(s), -0.01 + 0.002 * np.cos(2 * s)
    p = tmp_path / "u.csv"
    np.savetxt(p, np.column_stack([s, left, right]), delimiter=",", header="s,left,right",
               comments="", fmt="%.17g")
    prof = load_profile(p)
    assert not prof.resampled and prof.n_points == s.size and prof.dx == pytest.approx(0.05)
    np.testing.assert_allclose(prof.heights[0], left - left.mean(), atol=1e-15)
    np.testing.assert_allclose(prof.removed_mean, [left.mean(), right.mean()], rtol=1e-12)
    # The slopes are the spline's: close to the exact derivative of the smooth profile.
    np.testing.assert_allclose(prof.slopes[0][5:-5], 0.003 * np.cos(s[5:-5]), atol=2e-8)
    # Column order in the header does not matter.
    q = tmp_path / "swapped.csv"
    np.savetxt(q, np.column_stack([right, s, left]), delimiter=",", header="right,s,left",
               comments="", fmt="%.17g")
    assert load_profile(q) == prof


def test_nonuniform_file_resampled_by_cubic_spline():
    rng = np.random.default_rng(1)
    s = np.sort(np.concatenate([[0.0, 40.0], rng.uniform(0.0, 40.0, 1500)]))
    prof = profile_from_arrays(s, 0.01 * np.sin(0.7 * s), 0.01 * np.cos(0.3 * s))
    assert prof.resampled
    assert prof.dx == pytest.approx(np.median(np.diff(s)))
    x = prof.s
    truth = 0.01 * np.sin(0.7 * x)
    np.testing.assert_allclose(prof.heights[0], truth - truth.mean(), atol=1e-7)
    # Asking for a step resamples a uniform file too.
    fine = profile_from_arrays(x, prof.heights[0], prof.heights[1], dx=0.01)
    assert fine.resampled and fine.dx == 0.01


def test_detrend_removes_a_grade():
    s = np.arange(0.0, 50.0, 0.05)
    bumps = 0.002 * np.sin(3 * s)
    prof = profile_from_arrays(s, 0.5 + 0.03 * s + bumps, bumps, detrend=True)
    assert prof.detrended
    assert prof.removed_slope[0] == pytest.approx(0.03, rel=1e-3)
    assert np.max(np.abs(prof.heights[0] - prof.heights[1])) < 1e-4  # only the bumps remain
    plain = profile_from_arrays(s, 0.5 + 0.03 * s + bumps, bumps)
    assert np.max(np.abs(plain.heights[0])) > 0.5  # without it the grade stays


def test_profile_is_hashable_by_content():
    s = np.arange(0.0, 20.0, 0.05)
    a = profile_from_arrays(s, np.sin(s), np.cos(s), path="a.csv")
    b = profile_from_arrays(s, np.sin(s), np.cos(s), path="b.csv")
    c = profile_from_arrays(s, np.sin(s), 1.001 * np.cos(s))
    assert a == b and hash(a) == hash(b) and a != c
    assert hash(RoadSpec(profile=a)) == hash(RoadSpec(profile=b))


def test_read_profile_keeps_line_numbers(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("# survey 2026\n\ns, left, right\n0,0,0\n\n0.1,1e-3,0\n0.2,0,0\n0.3,0,0\n")
    _s, left, _, lines = read_profile_csv(p)
    assert lines.tolist() == [4, 6, 7, 8] and left[1] == 1e-3


@pytest.mark.slow
def test_engine_drives_a_road_file_like_the_generated_road(tmp_path, passive, capsys):
    """A generated road written to CSV and driven from the file gives the same metrics."""
    seed, iso = 3, "C"
    road = iso8608_road(seed, length=25.0 * DURATION + 10.0, iso_class=iso)
    h = np.asarray(road.heights)
    p = tmp_path / "iso_c.csv"
    np.savetxt(p, np.column_stack([road.s, h[0], h[1]]), delimiter=",", header="s,left,right",
               comments="", fmt="%.17g")
    sc = hics_jax.ConstantSpeed(duration=DURATION)
    one = hics_jax.SolverConfig(metric_tol=None)  # one step for both roads (no pilot per road)
    ref = hics_jax.simulate(passive, sc, seeds=np.array([seed]), road=RoadSpec(iso_class=iso),
                            solver=one)
    fil = hics_jax.simulate(passive, sc, seeds=1, road=RoadSpec(file=str(p)), solver=one)
    assert bool(ref.ok.all()) and bool(fil.ok.all())
    for k in ref.metrics:
        a, b = float(ref.metrics[k][0]), float(fil.metrics[k][0])
        # Heights agree at the nodes; only the slopes differ (the file's come from a cubic
        # spline, the generated road's from the FFT), by < 0.4% at the top of the band. The
        # extrema on the step grid (contact metrics) follow the slopes a little more closely.
        tol = 1e-4 if k in CONTACT_METRICS else 2e-5
        assert b == pytest.approx(a, rel=tol), k
    # The same run through the CLI (same compiled function).
    assert main(["simulate", "bs19-passive", "--duration", str(DURATION), "--road-file", str(p),
                 "--json"]) == 0
    import json

    payload = json.loads(capsys.readouterr().out)
    assert payload["seeds"] == 1 and payload["road_file"] == str(p)
    assert payload["metrics"]["bounce_rms"]["mean"] == pytest.approx(
        float(ref.metrics["bounce_rms"][0]), rel=2e-5)


def test_sweep_road_file(tmp_path):
    from hics_jax import ConfigError
    from hics_jax.sweep import load_study

    road = iso8608_road(0, length=60.0)
    h = np.asarray(road.heights)
    np.savetxt(tmp_path / "survey.csv", np.column_stack([road.s, h[0], h[1]]), delimiter=",",
               header="s,left,right", comments="")
    study = tmp_path / "study.toml"
    study.write_text('setups = ["bs19-passive"]\nseeds = 1\n[road]\nfile = "survey.csv"\n'
                     'detrend = true\n')
    st = load_study(study)
    assert st.road.profile is not None and st.road.detrend
    assert st.road.file == str((tmp_path / "survey.csv").resolve())
    (tmp_path / "survey.csv").write_text("s,left,right\n0,0,0\n0.1,0,0\n0.05,0,0\n0.2,0,0\n")
    with pytest.raises(ConfigError, match=r"\[road\] file: .*line 4: s = 0.05"):
        load_study(study)
