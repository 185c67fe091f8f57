"""Hostile input: random edits of setup, vehicle, study and track files. Every case either
loads or ends in a one-line error (exit status 2), never a traceback or a silent NaN."""

import math
import tomllib
from pathlib import Path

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
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f'"{k}" = {toml_value(x)}' for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dump(d: dict, prefix: str = "") -> str:
    """A small TOML writer for the tests (tables, arrays of tables, scalars)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                tables.append((k, x, "array"))
        else:
            lines.append(f'"{k}" = {toml_value(v)}')
    out = "\n".join(lines) + "\n"
    for t in tables:
        name = f"{prefix}{t[0]}"
        head = f"[[{name}]]" if len(t) == 3 else f"[{name}]"
        out += f"\n{head}\n" + dump(t[1], prefix=f"{name}.")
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
    d = tomllib.loads(dump(base))  # a deep copy
    for _ in range(draw(st.integers(1, 3))):
        keys = list(paths(d))
        path = draw(st.sampled_from(keys))
        parent = d
        for p in path[:-1]:
            parent = parent[p]
        action = draw(st.sampled_from(["delete", "replace", "add"]))
        if action == "delete":
            parent.pop(path[-1], None)
        elif action == "replace":
            parent[path[-1]] = draw(values)
        else:
            parent[draw(st.text(min_size=1, max_size=6))] = draw(values)
    return d


SETTINGS = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])


def check_refusal(tmp_path, capsys, load, argv_for, text: str):
    p = tmp_path / "fuzz.toml"
    p.write_text(text)
    try:
        load(p)
    except InputError as err:
        assert "\n" not in str(err) and str(err)
        capsys.readouterr()
        assert main(argv_for(p)) == 2
        err_lines = capsys.readouterr().err.strip().splitlines()
        assert len(err_lines) == 1 and err_lines[0].startswith("hics: error:"), err_lines


def passive_base() -> dict:
    base = tomllib.loads((CFG / "bs19-passive.toml").read_text())
    base["vehicle"] = tomllib.loads((CFG / "vehicles" / "bs19.toml").read_text())
    return base


@SETTINGS
@given(data=st.data())
def test_setup_and_vehicle_files(tmp_path, capsys, data):
    d = data.draw(mutated(passive_base()))
    check_refusal(tmp_path, capsys, hics_jax.load_setup, lambda p: ["modes", str(p)], dump(d))


@SETTINGS
@given(data=st.data())
def test_track_files(tmp_path, capsys, data):
    base = tomllib.loads((CFG / "tracks" / "fs-paper.toml").read_text())
    d = data.draw(mutated(base))
    check_refusal(tmp_path, capsys, load_track,
                  lambda p: ["lap", "bs19", "--track", str(p)], dump(d))


STUDY = {"name": "f", "setups": ["bs19-his"], "seeds": 3, "chunk_size": 2,
         "scenario": [{"type": "constant", "speed": "25 m/s", "duration": "1 s"}],
         "grid": {"k_b": ["300 N/mm", "324 N/mm"]}}


@SETTINGS
@given(data=st.data())
def test_study_files(tmp_path, capsys, data):
    d = data.draw(mutated(STUDY))
    # Only the refusals go through the CLI: a valid study would start a real sweep.
    check_refusal(tmp_path, capsys, load_study,
                  lambda p: ["sweep", str(p), "--out", str(tmp_path / "o")], dump(d))


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.text(max_size=200))
def test_random_text_is_refused_cleanly(tmp_path, capsys, text):
    for load, argv in ((hics_jax.load_setup, lambda p: ["modes", str(p)]),
                       (load_track, lambda p: ["lap", "bs19", "--track", str(p)]),
                       (load_study, lambda p: ["sweep", str(p), "--out", str(tmp_path / "o")])):
        try:
            check_refusal(tmp_path, capsys, load, argv, text)
        except TypeError as err:  # pragma: no cover - would be a loader bug
            pytest.fail(f"loader raised {err!r}")


def test_dump_round_trips():
    assert tomllib.loads(dump(passive_base())) == passive_base()
    assert Path(CFG / "bs19-his.toml").exists()
