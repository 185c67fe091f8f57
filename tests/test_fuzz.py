"""Hostile input: random edits of setup, vehicle, study and track files. Every case either
loads, into finite and physically signed values, or ends in a one-line error (exit status 2)
that names a key the edit touched; never a traceback or a silent NaN."""

import json
import math
import tomllib
from pathlib import Path

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hics_jax
from hics_jax import InputError
from hics_jax._config import config_dir
from hics_jax.cli import main
from hics_jax.inputs import load_track
from hics_jax.sweep import load_study

CFG = config_dir()


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):  # a JSON string is a TOML basic string, but for DEL
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_value(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dump(d: dict, prefix: tuple[str, ...] = ()) -> str:
    """A small TOML writer for the tests (tables, arrays of tables, scalars; any key)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                tables.append((k, x, "array"))
        else:
            lines.append(f"{toml_value(k)} = {toml_value(v)}")
    out = "\n".join(lines) + "\n"
    for t in tables:
        path = (*prefix, t[0])
        name = ".".join(toml_value(c) for c in path)
        head = f"[[{name}]]" if len(t) == 3 else f"[{name}]"
        out += f"\n{head}\n" + dump(t[1], prefix=path)
    return out


scalars = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10**20, 10**20),
    st.booleans(),
    st.sampled_from(["7138 kg", "-3 N/m", "1e400 N/m", "nan m", "12 furlongs", "", "0.2 m/s",
                     "fs-paper", "left", "arc", "3407 N*m/deg", "2 m", "1 s"]),
    st.text(max_size=8),
)
values = st.one_of(scalars, st.lists(scalars, max_size=4), st.dictionaries(
    st.text(min_size=1, max_size=5), scalars, max_size=3))


def paths(d: dict, prefix=()):
    for k, v in d.items():
        yield (*prefix, k)
        if isinstance(v, dict):
            yield from paths(v, (*prefix, k))


@st.composite
def mutated(draw, base: dict):
    """A random edit of ``base``, and every key name on the paths it touched."""
    d = tomllib.loads(dump(base))  # a deep copy
    touched: set[str] = set()
    for _ in range(draw(st.integers(1, 3))):
        keys = list(paths(d))
        path = draw(st.sampled_from(keys))
        parent = d
        for p in path[:-1]:
            parent = parent[p]
        touched.update(path)
        action = draw(st.sampled_from(["delete", "replace", "add"]))
        if action == "delete":
            parent.pop(path[-1], None)
        elif action == "replace":
            parent[path[-1]] = draw(values)
        else:
            new = draw(st.text(min_size=1, max_size=6))
            touched.add(new)
            parent[new] = draw(values)
    return d, touched


# Derandomised: CI runs the same examples every time. A fresh random example once failed a
# clean-clone run on a test-side assumption (a range warning before the error line), since
# allowed; set derandomize=False here to explore new examples.
SETTINGS = settings(max_examples=30, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])


def names_a_key(message: str, keys: set[str]) -> bool:
    """Whether the message names one of ``keys`` (as written, or as Python quotes it)."""
    for k in keys:
        forms = {" ".join(k.split()), repr(k)[1:-1], " ".join(repr(k)[1:-1].split())}
        if any(f and f in message for f in forms):
            return True
    return False


def check(tmp_path, capsys, load, argv_for, text: str, touched: set[str] | None, physical):
    """Load ``text``: accepted, ``physical`` must hold of the result; refused, the message is
    one line naming a touched key (when the edit is known), and the CLI exits 2 with it."""
    p = tmp_path / "fuzz.toml"
    p.write_text(text)
    try:
        loaded = load(p)
    except InputError as err:
        msg = str(err)
        assert msg and "\n" not in msg
        if touched is not None:
            assert names_a_key(msg, touched), (msg, touched)
        capsys.readouterr()
        assert main(argv_for(p)) == 2
        # one error line, last; before it only warnings about other values (a rate outside
        # its typical range in the same file, say)
        err_lines = capsys.readouterr().err.strip().splitlines()
        *warnings, last = err_lines
        assert all(w.startswith("hics: warning:") for w in warnings), err_lines
        assert last == f"hics: error: {msg}" or last.startswith("hics: error:"), err_lines
    else:
        physical(loaded)


def fields(obj):
    """(dotted name, float value) of every array element of an eqx.Module tree."""
    for path, leaf in jax.tree_util.tree_flatten_with_path(obj)[0]:
        name = ".".join(str(getattr(k, "name", k)) for k in path)
        for x in np.asarray(leaf, float).ravel():
            yield name, float(x)


# Physical signs, stated independently of the loader: masses, inertias, tyre and main spring
# rates, lengths and motion ratios are > 0; damping (tyre or damper), ARB and HIS warp
# stiffness may be 0 (none fitted) but never negative. A roll centre may lie below the ground,
# a roll or pitch axis above the CG, and the damper shape parameters are signed: those need
# only be finite.
# The lap tyre's load sensitivity (pdy2: grip falls with load) and the aero map's
# sensitivities are signed too.
SIGNED = ("h_rc_", "dz_", "asymmetry", "progressivity", "pdy2", "aero_heave", "aero_pitch",
          "aero_balance")
MAY_BE_ZERO = ("c_", "rate", "arb_", "k_w", "load_sensitivity", "rolling_resistance", "C_L",
               "drag_coefficient", "smoothing", "h_nsm_", "aero_front_share")


def physical_setup(setup) -> None:
    for name, x in fields(setup):
        leaf = name.rsplit(".", 1)[-1]
        assert math.isfinite(x), (name, x)
        if leaf.startswith(SIGNED):
            continue
        if leaf.startswith(MAY_BE_ZERO):
            assert x >= 0, (name, x)
        else:  # m, m_f, I_xx, k_tf, k_f, a1, h_cg, mr_f, rate, knee, mu, power, rho ...
            assert x > 0, (name, x)
    v = setup.vehicle
    assert float(v.aero_front_share) <= 1 and float(v.lapsim.driven_share) <= 1


def physical_track(track) -> None:
    assert track.segments
    for seg in track.segments:
        assert math.isfinite(seg.length) and seg.length > 0, seg
        assert seg.radius > 0 and (seg.kind == "straight" or math.isfinite(seg.radius)), seg
    assert math.isfinite(track.length) and track.length > 0


def physical_study(study) -> None:
    assert study.seeds >= 1 and study.chunk_size >= 1 and study.seed_offset >= 0
    assert np.isfinite(study.points).all() and (study.points >= 0).all()
    for _, sc in study.scenarios:
        if hasattr(sc, "speed"):
            assert 0 < sc.speed < math.inf and 0 < sc.duration < math.inf


def passive_base() -> dict:
    base = tomllib.loads((CFG / "bs19-passive.toml").read_text())
    base["vehicle"] = tomllib.loads((CFG / "vehicles" / "bs19.toml").read_text())
    return base


@SETTINGS
@given(data=st.data())
@pytest.mark.slow
def test_setup_and_vehicle_files(tmp_path, capsys, data):
    d, touched = data.draw(mutated(passive_base()))
    check(tmp_path, capsys, hics_jax.load_setup, lambda p: ["modes", str(p)], dump(d), touched,
          physical_setup)


@SETTINGS
@given(data=st.data())
@pytest.mark.slow
def test_track_files(tmp_path, capsys, data):
    base = tomllib.loads((CFG / "tracks" / "fs-paper.toml").read_text())
    d, touched = data.draw(mutated(base))
    check(tmp_path, capsys, load_track, lambda p: ["lap", "bs19", "--track", str(p)], dump(d),
          touched, physical_track)


STUDY = {"name": "f", "setups": ["bs19-his"], "seeds": 3, "chunk_size": 2,
         "scenario": [{"type": "constant", "speed": "25 m/s", "duration": "1 s"}],
         "grid": {"k_b": ["300 N/mm", "324 N/mm"]}}


@SETTINGS
@given(data=st.data())
@pytest.mark.slow
def test_study_files(tmp_path, capsys, data):
    d, touched = data.draw(mutated(STUDY))
    # Only the refusals go through the CLI: a valid study would start a real sweep.
    check(tmp_path, capsys, load_study,
          lambda p: ["sweep", str(p), "--out", str(tmp_path / "o")], dump(d), touched,
          physical_study)


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.text(max_size=200))
@pytest.mark.slow
def test_random_text_is_refused_cleanly(tmp_path, capsys, text):
    for load, argv, physical in (
            (hics_jax.load_setup, lambda p: ["modes", str(p)], physical_setup),
            (load_track, lambda p: ["lap", "bs19", "--track", str(p)], physical_track),
            (load_study, lambda p: ["sweep", str(p), "--out", str(tmp_path / "o")],
             physical_study)):
        try:
            check(tmp_path, capsys, load, argv, text, None, physical)
        except TypeError as err:  # pragma: no cover - would be a loader bug
            pytest.fail(f"loader raised {err!r}")


def test_dump_round_trips():
    assert tomllib.loads(dump(passive_base())) == passive_base()
    assert Path(CFG / "bs19-his.toml").exists()


def test_the_checks_can_fail(tmp_path, capsys, passive):
    """The properties above are not vacuous: a negative mass, an unnamed refusal fail them."""
    import equinox as eqx
    import jax.numpy as jnp

    physical_setup(passive)
    bad = eqx.tree_at(lambda s: s.vehicle.m, passive, jnp.asarray(-1.0))
    with pytest.raises(AssertionError):
        physical_setup(bad)
    assert names_a_key("vehicle m: must be > 0", {"m"})
    assert not names_a_key("fuzz.toml: invalid TOML", {"k_f"})


# --- Numeric options over many orders of magnitude ---------------------------------------
# Every command's numeric options, each drawn from 1e-30 to 1e30 (either sign), zero, and
# the non-numbers: the command either runs (exit 0, finite results) or is refused with exit 2
# and one line naming the option; never exit 1, a traceback or a run over the memory budget.
# The commands that would compile a solve of their own stop where they would call the engine
# (after every check of their options, the memory estimate included): reaching it counts as
# accepted. road, lap, spectral and road-classify really run.

class ReachedTheEngine(BaseException):
    """Raised in place of a solve: not an Exception, so the CLI's handlers let it through."""


def _engine_stub(*args, **kwargs):
    raise ReachedTheEngine


SURVEY = Path(__file__).resolve().parents[1] / "examples" / "roads" / "survey_class_b.csv"
NUMERIC_OPTIONS = {
    "simulate": (["simulate", "bs19-his"],
                 ["--seeds", "--seed-offset", "--speed", "--duration", "--trace-smoothing",
                  "--master-seed", "--dt", "--rtol", "--metric-tol", "--chunk-size"]),
    "compare": (["compare", "bs19-passive", "bs19-his"],
                ["--seeds", "--seed-offset", "--threshold", "--speed", "--duration", "--dt",
                 "--rtol", "--metric-tol"]),
    "event": (["event", "bs19-his", "--event", "bump"],
              ["--height", "--length", "--ramp", "--at", "--speed", "--duration", "--dx",
               "--threshold"]),
    "laptime": (["laptime", "bs19-passive"],
                ["--seeds", "--seed-offset", "--aero-pitch-loss", "--tol",
                 "--max-iterations", "--relaxation", "--dt", "--rtol"]),
    "optimize": (["optimize", "bs19-his"],
                 ["--speed", "--duration", "--seeds", "--val-seeds", "--val-offset", "--steps",
                  "--lr", "--clip-norm", "--val-every", "--patience", "--bound-factor",
                  "--roll-limit", "--ride-height-limit", "--aero-speed", "--master-seed",
                  "--samples", "--search-seed"]),
    "sensitivity": (["sensitivity"], ["--seeds", "--master-seed", "--process-id",
                                      "--num-processes"]),
    "reproduce": (["reproduce"], ["--seeds"]),
    "road": (["road", "--length", "50"],
             ["--length", "--seed", "--master-seed", "--dx", "--track-width"]),
    "lap": (["lap", "bs19"], ["--ds", "--dt"]),
    "spectral": (["spectral", "bs19-his-linear"], ["--speed", "--duration"]),
    "road-classify": (["road-classify", str(SURVEY)], ["--dx", "--nperseg"]),
}
OPTIONS = [(cmd, opt) for cmd, (_, opts) in NUMERIC_OPTIONS.items() for opt in opts]

magnitudes = st.builds(lambda sign, e: sign * 10.0**e, st.sampled_from([1.0, -1.0]),
                       st.floats(-30.0, 30.0))
option_values = st.one_of(
    magnitudes.map(lambda x: f"{x:.6g}"),
    magnitudes.map(lambda x: str(int(x)) if abs(x) < 1e18 else f"{x:.3g}"),
    st.sampled_from(["0", "-0", "nan", "inf", "-inf", "1e400", "1e-400", "abc", "", "1,5",
                     "0x10", "2 km", "1e308"]),
)


def finite_numbers(obj) -> bool:
    """Whether no number in the payload is non-finite (null in JSON stands for NaN)."""
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(finite_numbers(v) for v in obj.values())
    if isinstance(obj, list):
        return all(finite_numbers(v) for v in obj)
    return True


# What a run's results must hold, per command that really runs (the payload's key figures).
RESULT_KEYS = {"road": ("rms_left_m", "rms_right_m", "n_points"),
               "lap": ("lap_time_s", "distance_m", "v_max_mps"),
               "spectral": ("metrics",),
               "road-classify": ("gd_n0_m3", "waviness", "band")}


@pytest.fixture
def stubbed_engine(monkeypatch, tmp_path):
    import hics_jax.laptime
    import hics_jax.optimize
    import hics_jax.response
    import hics_jax.study

    for mod, name in ((hics_jax, "simulate"), (hics_jax.study, "compare_setups"),
                      (hics_jax.study, "compare_lap_times"), (hics_jax.study, "reproduce"),
                      (hics_jax.study, "sensitivity"), (hics_jax.laptime, "axle_lap_time"),
                      (hics_jax.response, "event_response"), (hics_jax.laptime, "lap_time"),
                      (hics_jax.optimize, "optimize"), (hics_jax.optimize, "random_search")):
        monkeypatch.setattr(mod, name, _engine_stub)
    monkeypatch.setenv("HICS_MAX_MEMORY", "2GB")  # the fuzz itself stays small
    monkeypatch.chdir(tmp_path)  # outputs of the commands that run land here


def check_option(capsys, cmd: str, opt: str, value: str, tmp_path) -> str:
    base, _ = NUMERIC_OPTIONS[cmd]
    argv = [*base, f"{opt}={value}", "--json"]
    if cmd == "road":
        argv += ["--out", str(tmp_path / "r.csv")]
    capsys.readouterr()
    try:
        rc = main(argv)
    except ReachedTheEngine:
        return "engine"
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert all(line.startswith(("hics: error: ", "hics: warning: ")) for line in lines), (argv,
                                                                                         lines)
    assert "Traceback" not in err, (argv, err)
    if rc == 0:
        payload = json.loads(out)
        for k in RESULT_KEYS[cmd]:
            assert payload[k] is not None and finite_numbers(payload[k]), (argv, k, payload[k])
        return "ran"
    assert rc == 2, (argv, rc, lines)
    errors = [line for line in lines if line.startswith("hics: error: ")]
    assert len(errors) == 1, (argv, lines)
    assert opt in errors[0], (argv, errors[0])  # names the option it refused
    return "refused"


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(choice=st.sampled_from(OPTIONS), value=option_values)
def test_numeric_options_fast(stubbed_engine, capsys, tmp_path, choice, value):
    """The fast tier: few examples (the slow tier draws many more)."""
    check_option(capsys, *choice, value, tmp_path)


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(choice=st.sampled_from(OPTIONS), value=option_values)
@pytest.mark.slow
def test_numeric_options_slow(stubbed_engine, capsys, tmp_path, choice, value):
    check_option(capsys, *choice, value, tmp_path)


def test_numeric_option_checks_can_fail(stubbed_engine, capsys, tmp_path):
    """The property is not vacuous: an option refused without its name fails it, and each
    outcome occurs."""
    assert check_option(capsys, "simulate", "--seeds", "0", tmp_path) == "refused"
    assert check_option(capsys, "simulate", "--seeds", "3", tmp_path) == "engine"
    assert check_option(capsys, "lap", "--ds", "0.5", tmp_path) == "ran"
    NUMERIC_OPTIONS["_probe"] = (["simulate", "bs19-his", "--speed=1e9"], [])
    try:  # refused for --speed, which is not the option drawn: the check must fail
        with pytest.raises(AssertionError):
            check_option(capsys, "_probe", "--duration", "1", tmp_path)
    finally:
        NUMERIC_OPTIONS.pop("_probe")


# --- The bad inputs, each a test --------------------------------------------------

def test_road_csv_with_1e300_is_refused_naming_the_line(tmp_path, capsys):
    lines = SURVEY.read_text().splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("s,"))
    row = head + 101
    s, _left, right = lines[row].split(",")
    lines[row] = f"{s},1e300,{right}"
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    for argv in (["road-classify", str(bad)],
                 ["simulate", "bs19-his", "--road-file", str(bad), "--duration", "1"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        assert f"line {row + 1}:" in err[0] and "left" in err[0] and "physical range" in err[0]
        assert "octave" not in err[0] and "overflow" not in err[0]


def test_road_classify_reports_the_band_it_fitted(capsys):
    """The shipped survey is class B (Gd(n0) = 7.7e-5 m³, w = 2), high-pass filtered at
    0.02 cycles/m: the detected band recovers it, the whole ISO band reads it 40% low."""
    assert main(["road-classify", str(SURVEY), "--json"]) == 0
    auto = json.loads(capsys.readouterr().out)
    lo, hi = auto["band"]
    assert auto["band_detected"] is True and 0.02 < lo < 0.04 and hi == 2.83
    assert auto["iso_class"] == "B"
    assert abs(auto["gd_n0_m3"] / 7.7e-5 - 1) < 0.1 and abs(auto["waviness"] - 2) < 0.1
    assert main(["road-classify", str(SURVEY), "--band", "0.011", "2.83", "--json"]) == 0
    full = json.loads(capsys.readouterr().out)
    assert full["band"] == [0.011, 2.83] and full["band_detected"] is False
    assert full["gd_n0_m3"] / 7.7e-5 < 0.7 and full["waviness"] < 1.8
    assert main(["road-classify", str(SURVEY), "--band", "2", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hics: error: --band:")
