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


SETTINGS = settings(max_examples=30, deadline=None,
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
        err_lines = capsys.readouterr().err.strip().splitlines()
        assert err_lines == [f"hics: error: {msg}"] or (
            len(err_lines) == 1 and err_lines[0].startswith("hics: error:")), err_lines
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
