"""Configs: units, built-ins, inheritance, refusal of bad input (one line, exit 2), pytrees."""

import dataclasses
import math
import shutil
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hics_jax
from hics_jax import ConfigError, load_setup
from hics_jax._config import config_dir
from hics_jax.cli import main

CFG = config_dir()


@pytest.mark.parametrize("name", hics_jax.BUILTIN_SETUPS)
def test_builtins_load(name):
    s = load_setup(name)
    assert s.name == name
    assert s.model == ("his" if "his" in name else "passive")
    laws = {d.law for d in jax.tree_util.tree_leaves(
        s.suspension, is_leaf=lambda x: isinstance(x, hics_jax.Damper))
        if isinstance(d, hics_jax.Damper)}
    assert laws == ({"linear"} if name.endswith("-linear") else {"smooth"})


def test_units_are_converted_to_si(passive, his):
    v = passive.vehicle
    assert float(v.h_smcg) == pytest.approx(0.36)
    assert float(v.rho) == pytest.approx(1.23)
    assert float(passive.suspension.arb_f) == pytest.approx(3407 * 180 / math.pi)
    assert float(passive.suspension.c_f) == pytest.approx(794.0)
    # C_D at the piston is the wheel rate times MR².
    assert float(passive.suspension.damper_f.rate) == pytest.approx(794.0 * 4.0)
    assert float(his.suspension.damper_r.rate) == pytest.approx(459740.0)
    assert float(his.suspension.damper_b.asymmetry) == pytest.approx(1 - 1 / math.sqrt(3))
    assert float(his.suspension.damper_p.asymmetry) == 0.0
    assert float(v.I_r) == pytest.approx(28.4 + 228 * 0.295**2)
    assert float(v.I_p) == pytest.approx(103.2 + 228 * 0.397**2)


def write(tmp_path: Path, text: str, name="setup.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_extends_and_zeta_alternative(tmp_path):
    p = write(tmp_path, 'extends = "bs19-passive"\n[passive]\nk_f = "8 N/mm"\n')
    s = load_setup(p)
    assert float(s.suspension.k_f) == pytest.approx(8000.0)
    assert float(s.suspension.k_r) == pytest.approx(9172.0)
    assert s.name == "setup"
    # Eq. (30): c = zeta 2 sqrt(k m), m the sprung corner mass.
    text = (CFG / "bs19-passive.toml").read_text().replace('c_f = "794 N*s/m"', "zeta_f = 0.5")
    s = load_setup(write(tmp_path, text.replace('vehicle = "bs19"', 'vehicle = "bs19"'), "z.toml"))
    m_corner = 228 * 0.732 / (0.793 + 0.732) / 2
    assert float(s.suspension.c_f) == pytest.approx(0.5 * 2 * math.sqrt(7138 * m_corner))


def test_vehicle_path_relative_to_setup(tmp_path):
    shutil.copy(CFG / "vehicles" / "bs19.toml", tmp_path / "car.toml")
    text = (CFG / "bs19-his.toml").read_text().replace('vehicle = "bs19"', 'vehicle = "car.toml"')
    s = load_setup(write(tmp_path, text))
    assert float(s.vehicle.m) == 228.0


BAD_CASES = [
    # (edit to the passive file, words the message must contain)
    (('k_f = "7138 N/m"', 'k_f = "7138 kg"'), ["k_f", "dimension"]),
    (('k_f = "7138 N/m"', 'k_f = "7138 N/m"\nk_q = 3'), ["unknown key", "k_q"]),
    (('k_r = "9172 N/m"\n', ""), ["missing key", "k_r"]),
    (('k_f = "7138 N/m"', 'k_f = "-7138 N/m"'), ["k_f", "> 0"]),
    (('k_f = "7138 N/m"', "k_f = nan"), ["k_f", "finite"]),
    (('motion_ratio_f = 2.0', 'motion_ratio_f = "two"'), ["motion_ratio_f", "parse"]),
    (('motion_ratio_f = 2.0', "motion_ratio_f = true"), ["motion_ratio_f"]),
    (('law = "smooth"', 'law = "magic"'), ["law", "magic"]),
    (('knee_velocity = "0.2 m/s"', 'knee_velocity = "0.2 m"'), ["knee_velocity", "dimension"]),
    (('model = "passive"', 'model = "semi-active"'), ["model"]),
    (('c_f = "794 N*s/m"', 'c_f = "794 N*s/m"\nzeta_f = 0.6'), ["c_f", "zeta_f"]),
    # so large that the damper's asymmetry, 1 - 1/sqrt(ratio), rounds to 1 (found by the fuzz):
    # now outside the physical range of a dimensionless value, refused before that
    (("rebound_ratio = 3.0", "rebound_ratio = 1e33"), ["rebound_ratio", "physical range"]),
    # the registry's physical ranges: absurd magnitudes name their key
    (('k_f = "7138 N/m"', 'k_f = "1e300 N/m"'), ["k_f", "physical range", "1e+14 N/m"]),
    (('k_f = "7138 N/m"', 'k_f = "2e14 N/m"'), ["k_f", "physical range"]),
    (('c_f = "794 N*s/m"', 'c_f = "1e13 N*s/m"'), ["c_f", "physical range"]),
    (('motion_ratio_f = 2.0', 'motion_ratio_f = 1e-3'), ["motion_ratio_f", "physical range"]),
    (('c_f = "794 N*s/m"', 'zeta_f = 1e12'), ["zeta_f", "physical range"]),
]


@pytest.mark.parametrize("edit,words", BAD_CASES)
def test_bad_setup_refused_with_one_line(tmp_path, capsys, edit, words):
    text = (CFG / "bs19-passive.toml").read_text()
    assert edit[0] in text
    p = write(tmp_path, text.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError) as exc:
        load_setup(p)
    msg = str(exc.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg
    assert main(["modes", str(p), "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("hics: error:")


VEHICLE_BAD = [
    (('m = "228 kg"', 'm = "0 kg"'), ["[mass] m", "> 0"]),
    (('I_xx = "28.4 kg*m^2"', 'I_xx = "-28.4 kg*m^2"'), ["I_xx"]),
    (('k_tf = "85000 N/m"', 'k_tf = "85000 N"'), ["k_tf", "dimension"]),
    (('rho = "1.23 kg/m^3"', 'rho = "nan kg/m^3"'), ["rho", "finite"]),
    (('front_share = 0.48', "front_share = 1.5"), ["front_share"]),
    (('[tyres]', '[tyre]'), ["tyre"]),
]


@pytest.mark.parametrize("edit,words", VEHICLE_BAD)
def test_bad_vehicle_refused(tmp_path, edit, words):
    vt = (CFG / "vehicles" / "bs19.toml").read_text()
    assert edit[0] in vt
    (tmp_path / "car.toml").write_text(vt.replace(edit[0], edit[1], 1))
    text = (CFG / "bs19-passive.toml").read_text()
    text = text.replace('vehicle = "bs19"', 'vehicle = "car.toml"')
    with pytest.raises(ConfigError) as exc:
        load_setup(write(tmp_path, text))
    for w in words:
        assert w in str(exc.value)


def test_his_bad_area_ratios_and_stiffness(tmp_path):
    text = (CFG / "bs19-his.toml").read_text()
    with pytest.raises(ConfigError, match="area_ratios"):
        load_setup(write(tmp_path, text.replace("[1.0, 1.0, 1.0, 1.0]]", "[1.0, 1.0, 1.0]]")))
    with pytest.raises(ConfigError, match="k_b"):
        load_setup(write(tmp_path, text.replace('k_b = "324000 N/m"', 'k_b = "0 N/m"')))
    # k_w = 0 is the paper's free warp and is allowed; a negative one is not.
    with pytest.raises(ConfigError, match="k_w"):
        load_setup(write(tmp_path, text.replace('k_w = "0 N/m"', 'k_w = "-1 N/m"')))


def test_missing_file_and_bad_toml(tmp_path, capsys):
    with pytest.raises(ConfigError, match="not found"):
        load_setup(tmp_path / "nope.toml")
    p = write(tmp_path, "model = \n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_setup(p)
    assert main(["modes", "no-such-setup"]) == 2
    assert "no-such-setup" in capsys.readouterr().err


def test_setup_is_immutable_pytree_that_grad_reaches(passive):
    with pytest.raises(dataclasses.FrozenInstanceError):
        passive.suspension.k_f = 1.0
    leaves = jax.tree_util.tree_leaves(passive)
    # float64 leaves whatever JAX's x64 mode: the loader keeps full precision, runs cast
    assert all(eqx.is_inexact_array(x) and x.dtype == np.float64 for x in leaves)

    from hics_jax.models import build_model

    def bounce_stiffness(setup):
        return build_model(setup).K[0, 0]

    g = jax.grad(bounce_stiffness)(passive)
    assert float(g.suspension.k_f) == pytest.approx(2.0)
    assert float(g.suspension.k_r) == pytest.approx(2.0)
    assert float(g.vehicle.m) == 0.0
    s32 = passive.astype(jnp.float32)
    assert all(x.dtype == jnp.float32 for x in jax.tree_util.tree_leaves(s32))


DEEP = {
    "arrays": "a = " + "[" * 5000 + "]" * 5000 + "\n",
    "inline tables": "a = " + "{b = " * 3000 + "1" + "}" * 3000 + "\n",
}


@pytest.mark.parametrize("kind", sorted(DEEP))
@pytest.mark.parametrize("command", [
    ["modes", "{f}"],                               # a setup
    ["lap", "bs19", "--track", "{f}"],              # a track
    ["sweep", "{f}", "--out", "{d}/o"],             # a sweep study
    ["optimize", "bs19-passive", "--config", "{f}"],  # an optimize config
])
def test_deeply_nested_toml_is_bad_input_not_a_crash(tmp_path, capsys, kind, command):
    f = tmp_path / "deep.toml"
    f.write_text(DEEP[kind])
    argv = [a.format(f=f, d=tmp_path) for a in command]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hics: error: deep.toml: invalid ")
    assert err[0].endswith("(arrays or tables nested too deeply)")


def test_his_stiffness_of_1e300_is_refused_naming_the_key(tmp_path, capsys):
    """The issue's case: k_p = 1e300 gave 150-digit frequencies and numpy warnings."""
    text = (CFG / "bs19-his.toml").read_text()
    import re

    new = re.sub(r'(?m)^k_p = .*$', 'k_p = "1e300 N/m"', text, count=1)
    assert new != text
    p = write(tmp_path, new)
    assert main(["modes", str(p)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert "k_p" in err and "physical range" in err and "Warning" not in err


def test_atypical_value_warns_once_naming_the_key(tmp_path, capsys):
    """Inside the physical range but outside the typical one: loaded, with one warning line."""
    import warnings

    from hics_jax._registry import UnusualValueWarning

    text = (CFG / "bs19-passive.toml").read_text().replace('k_f = "7138 N/m"', 'k_f = "5e6 N/m"')
    p = write(tmp_path, text)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s = load_setup(p)
    assert float(s.suspension.k_f) == 5e6
    unusual = [w for w in caught if issubclass(w.category, UnusualValueWarning)]
    assert len(unusual) == 1 and "k_f" in str(unusual[0].message)
    assert main(["modes", str(p), "--json"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hics: warning: ") and "k_f" in err[0], err
    assert "typical range" in err[0]


def test_builtins_load_without_a_warning():
    """The ranges were chosen so that every built-in setup is typical."""
    import warnings

    from hics_jax._config import BUILTIN_SETUPS

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in BUILTIN_SETUPS:
            load_setup(name)
