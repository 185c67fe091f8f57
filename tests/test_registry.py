"""One registry of parameters: loader, writer, optimiser, sweeps and the CLI read it alike."""

import dataclasses
import tomllib

import numpy as np
import pytest

import hics_jax as h
from hics_jax import _registry as registry
from hics_jax._config import HIS_SCHEMA, PASSIVE_SCHEMA
from hics_jax.optimize import get_values, parse_free, set_values
from hics_jax.optimize._io import setup_toml
from hics_jax.sweep import load_study


@pytest.mark.parametrize("model", registry.MODELS)
def test_every_registered_parameter_reads_and_writes_its_setup(model, passive, his):
    setup = passive if model == "passive" else his
    for p in registry.parameters(model):
        value = np.asarray(p.get(setup))
        changed = p.set(setup, 1.25 * value + (p.name == "k_w"))
        np.testing.assert_allclose(np.asarray(p.get(changed)), 1.25 * value + (p.name == "k_w"),
                                   rtol=1e-14)
        others = [q for q in registry.parameters(model) if q.name not in (p.name, "c_f", "c_r")]
        for q in others:  # wheel damping follows the motion ratio; nothing else moves
            np.testing.assert_array_equal(np.asarray(q.get(changed)), np.asarray(q.get(setup)),
                                          err_msg=f"setting {p.name} moved {q.name}")


def test_config_schema_and_toml_writer_follow_the_registry(passive, his):
    toml_keys = {m: {p.toml_key for p in registry.parameters(m) if p.scope == "suspension"}
                 for m in registry.MODELS}
    assert set(PASSIVE_SCHEMA) == toml_keys["passive"] | {"zeta_f", "zeta_r"}
    assert set(HIS_SCHEMA) == toml_keys["his"] - {"area_ratios"}
    for setup in (passive, his):
        table = tomllib.loads(setup_toml(setup))[setup.model]
        for p in registry.parameters(setup.model):
            if p.scope == "suspension":  # c_t lives on the vehicle's tyres (round trip below)
                assert p.toml_key in table, p.qualified


def test_written_setup_loads_back_bit_for_bit(his, tmp_path):
    from hics_jax.optimize._io import write_setup_toml

    path = write_setup_toml(his, tmp_path / "his.toml")
    back = h.load_setup(path)
    for p in registry.parameters("his"):
        np.testing.assert_array_equal(np.asarray(p.get(back)), np.asarray(p.get(his)))


def test_k_r_and_c_r_are_unambiguous_where_models_meet(tmp_path):
    with pytest.raises(h.InputError, match=r"ambiguous.*passive.k_r.*his.k_r"):
        registry.lookup("k_r", ["passive", "his"])
    assert registry.lookup("mr_f", ["passive", "his"]).keys() == {"passive", "his"}
    study = tmp_path / "study.toml"
    study.write_text('setups = ["bs19-passive", "bs19-his"]\nseeds = 2\n[grid]\n'
                     'c_r = [1000, 2000]\n')
    with pytest.raises(h.ConfigError, match=r"c_r.*ambiguous"):
        load_study(study)
    study.write_text('setups = ["bs19-passive", "bs19-his"]\nseeds = 2\n[grid]\n'
                     '"his.c_r" = [1000, 2000]\n')
    assert load_study(study).param_names == ("his.c_r",)


def test_optimiser_names_come_from_the_registry(passive):
    assert parse_free("k_f,passive.c_r", "passive") == ("k_f", "c_r")
    with pytest.raises(h.InputError, match="'k_b': unknown for the passive model"):
        parse_free("k_b", "passive")
    v = get_values(passive, ["c_f", "mr_f"])
    s = set_values(passive, {"mr_f": 2 * v["mr_f"]})  # wheel damping held, piston rate x4
    assert float(s.suspension.c_f) == pytest.approx(float(v["c_f"]), rel=1e-14)
    assert float(s.suspension.damper_f.rate) == pytest.approx(
        4 * float(passive.suspension.damper_f.rate), rel=1e-14)


def test_modules_built_in_python_are_validated_like_configs(passive):
    with pytest.raises(h.InputError, match="Vehicle m: must be > 0"):
        dataclasses.replace(passive.vehicle, m=np.float64(-1.0))
    with pytest.raises(h.InputError, match="PassiveSuspension k_f: must be > 0"):
        dataclasses.replace(passive.suspension, k_f=np.float64(0.0))
    with pytest.raises(h.InputError, match="Damper knee"):
        dataclasses.replace(passive.suspension.damper_f, knee=np.float64(np.nan))


def test_written_toml_has_no_arithmetic_rounding_noise(his):
    """``hics optimize --out`` wrote ``rebound_ratio = 2.999999999999999`` and ``h_cg =
    "0.35000000000000003 m"`` (350 mm through pint): the shortest decimal within a few ulps."""
    import re
    import tomllib

    text = setup_toml(his)
    t = tomllib.loads(text)
    assert t["vehicle"]["geometry"]["h_cg"] == "0.35 m"
    assert t["his"]["damper_b"]["rebound_ratio"] == 3.0
    longest = max(len(m.group().lstrip("-").replace(".", "").lstrip("0"))
                  for m in re.finditer(r"-?\d+\.\d+", text))
    assert longest <= 15, longest
    # and it still loads back, to within the rounding taken out
    import tempfile
    from pathlib import Path

    import jax

    from hics_jax.optimize._io import write_setup_toml

    p = write_setup_toml(his, Path(tempfile.mkdtemp()) / "s.toml")
    for leaf_a, leaf_b in zip(jax.tree_util.tree_leaves(his),
                              jax.tree_util.tree_leaves(h.load_setup(p)), strict=True):
        np.testing.assert_allclose(np.asarray(leaf_b), np.asarray(leaf_a), rtol=1e-14, atol=0)
