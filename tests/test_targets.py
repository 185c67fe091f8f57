"""The like-for-like built-ins: recomputed modes and gradients, and the shipped TOML files
equal to what their functions derive (docs/parameters.md, "Like-for-like setups")."""

import tomllib

import numpy as np
import pytest

import hics_jax
from hics_jax import _registry as registry
from hics_jax._config import BUILTIN_SETUPS, config_dir
from hics_jax.models import modes
from hics_jax.optimize._constraints import roll_gradient
from hics_jax.study import _targets as T


def body(setup):
    """Own modal analysis: the first mode of each body label, (f_n, zeta)."""
    out = {}
    for m in modes(setup):
        out.setdefault(m.label, (m.frequency_hz, m.damping_ratio))
    return {k: out[k] for k in ("bounce", "pitch", "roll")}


@pytest.fixture(scope="module")
def derived():
    return {name: fn() for name, (_, fn, _, _) in T.DERIVED.items()}


def test_matched_his_has_the_passive_cars_body_modes():
    p, h = body(hics_jax.load_setup("bs19-passive")), body(hics_jax.load_setup("bs19-his-matched"))
    for k in p:
        for i in (0, 1):  # frequency and damping ratio, within 1%
            assert h[k][i] == pytest.approx(p[k][i], rel=0.01), (k, i)
    assert float(hics_jax.load_setup("bs19-his-matched").suspension.k_w) == 0.0  # warp free


def test_target_cars_meet_the_targets():
    # T.gradients is roll_gradient and pitch_gradient, compiled once for both cars
    his, passive = (hics_jax.load_setup(n) for n in ("bs19-his-targets", "bs19-passive-targets"))
    for s in (his, passive):
        assert T.gradients(s)[0] == pytest.approx(0.5, rel=1e-6)
        assert body(s)["bounce"][0] == pytest.approx(2.0, rel=1e-6)
    assert T.gradients(his)[1] == pytest.approx(0.75, rel=1e-6)
    # The passive car cannot hold pitch too: its springs are fixed by the bounce target.
    assert T.gradients(passive)[1] > 2.0
    # and the compiled pair is the plain functions
    assert float(roll_gradient(his)) == pytest.approx(T.gradients(his)[0], rel=1e-12)


def test_target_dampings_are_eq30_per_mode():
    s = hics_jax.load_setup("bs19-his-targets")
    m_roll = T.unit_modal_mass(s, "roll")
    v = s.vehicle
    # Roll unit stroke per radian of body roll: (b1 + b2) / (2 MR), by hand.
    assert m_roll == pytest.approx(float(v.I_r) * (2 * 2.0 / (float(v.b1) + float(v.b2))) ** 2)
    c_r = float(registry.get_value(s, "c_r"))
    k_r = float(registry.get_value(s, "k_r"))
    assert c_r == pytest.approx(T.ZETA_TARGET * 2 * np.sqrt(k_r * m_roll), rel=1e-12)


@pytest.mark.slow
def test_shipped_tomls_are_what_the_functions_derive(derived):
    for name, (base, _, keys, _) in T.DERIVED.items():
        assert name in BUILTIN_SETUPS
        raw = tomllib.loads((config_dir() / f"{name}.toml").read_text())
        assert raw["extends"] == base and raw["name"] == name
        shipped = hics_jax.load_setup(name)
        for k in keys:
            assert float(registry.get_value(shipped, k)) == pytest.approx(
                float(registry.get_value(derived[name], k)), rel=1e-6), (name, k)


def test_the_paper_c_r_is_eq30_with_an_n_per_mm_roll_stiffness():
    rows = {r["unit"]: r for r in T.stiffness_reading_table()}
    assert rows["roll"]["zeta_n_per_mm"] == pytest.approx(0.63, rel=0.004)
    c_at_063 = 0.63 * 2 * np.sqrt(587510e3 * 228.0)
    assert 459740.0 / c_at_063 == pytest.approx(1.0, abs=0.0031)
    # no single rule fits the others: their ratios scatter by two orders of magnitude
    assert rows["bounce"]["zeta_n_per_mm"] < 0.01 and rows["pitch"]["zeta_n_per_m"] > 4
