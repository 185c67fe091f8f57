"""Signs and balances of aero and weight transfer (docs/models.md), at steady state, both models."""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import paper_reading

from hics_jax import models
from hics_jax._constants import GRAVITY as G


def steady(setup, v=0.0, a_lat=0.0, a_long=0.0):
    model = models.build_model(setup)
    loads = models.generalized_loads(setup.vehicle, v, a_lat, a_long)
    q = models.static_equilibrium(model, jnp.zeros(4), loads)
    fz = models.tyre_loads(model, q, jnp.zeros(7), jnp.zeros(4), jnp.zeros(4))
    return np.asarray(q), np.asarray(fz)


@pytest.mark.parametrize("name", ["passive", "his"])
def test_right_turn_loads_outside_and_rolls_outside(name, request):
    q, fz = steady(request.getfixturevalue(name), a_lat=-1.2 * G)  # right turn: a_lat < 0
    assert fz[0] > 0 and fz[2] > 0  # FL, RL (outside) gain load
    assert fz[1] < 0 and fz[3] < 0
    assert q[1] < 0  # phi < 0: left side down, the body rolls to the outside


@pytest.mark.parametrize("name", ["passive", "his"])
def test_braking_dives_and_loads_front(name, request):
    q, fz = steady(request.getfixturevalue(name), a_long=-1.5 * G)
    assert q[2] > 0  # nose down
    assert fz[0] > 0 and fz[1] > 0 and fz[2] < 0 and fz[3] < 0


@pytest.mark.parametrize("name", ["passive", "his"])
def test_transfer_keeps_total_load(name, request):
    # On bilateral tyres: at 1.4 g combined the HIS's inside rear wheel lifts, and a
    # unilateral tyre then carries less than the transfer asks of it.
    _, fz = steady(paper_reading(request.getfixturevalue(name)), a_lat=0.9 * G, a_long=-1.1 * G)
    assert abs(fz.sum()) < 1e-9


@pytest.mark.parametrize("name", ["passive", "his"])
def test_total_lateral_and_longitudinal_transfer(name, request):
    # Eqs. (2)-(9) are the rigid-body transfer: the paper's reading (linear tyres, no moment
    # of the rolled body's weight, which adds m g dz_roll phi to the roll moment).
    setup = paper_reading(request.getfixturevalue(name), gravity=False)
    v = setup.vehicle
    a = 1.3 * G
    _, fz = steady(setup, a_lat=-a)
    b1, b2 = float(v.b1), float(v.b2)
    moment = b1 * (fz[0] - fz[1]) + b2 * (fz[2] - fz[3])
    wd = float(v.sprung_front_share)
    m, mu = float(v.m), float(v.unsprung_mass)
    # Exact for the model: elastic about the roll axis + geometric at the roll centres + unsprung.
    h_rc = wd * float(v.h_rc_f) + (1 - wd) * float(v.h_rc_r)
    exact = a * (m * (float(v.dz_roll) + h_rc)
                 + 2 * float(v.m_f) * float(v.h_nsm_f) + 2 * float(v.m_r) * float(v.h_nsm_r))
    assert moment == pytest.approx(exact, rel=1e-9)
    # docs/models.md: (SM h_SMCG + m_u h_NSM) a_lat / track, up to the per-axle split; BS19's roll
    # axis data agree with h_SMCG to 0.2 %.
    spec = a * (m * float(v.h_smcg) + mu * float(v.h_nsm_t))
    assert moment == pytest.approx(spec, rel=5e-3)
    # Longitudinal: the front gains exactly (SM h_SMCG + m_u h_NSM) a / wheelbase.
    _, fz = steady(setup, a_long=-a)
    expect = a * (m * float(v.h_smcg) + mu * float(v.h_nsm_t)) / float(v.wheelbase)
    assert fz[:2].sum() == pytest.approx(expect, rel=1e-9)


def test_aero_is_eq10_and_split(passive):
    v = passive.vehicle
    f = float(models.aero_downforce(v, 25.0))
    assert f == pytest.approx(0.5 * 1.23 * 2.0 * 1.3 * 25.0**2)
    q = np.asarray(models.generalized_loads(v, 25.0, 0.0, 0.0))
    assert q[0] == pytest.approx(-f)
    # With the default split a2/(a1+a2), downforce adds no pitch moment.
    assert abs(q[2]) < 1e-9 * f
    np.testing.assert_array_equal(q[3:], 0.0)
