"""Physical invariants of both 7-DOF models: symmetry, independent K, HIS mode decoupling,
energy conservation and dissipation, linearisation, equilibrium."""

import dataclasses

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import paper_reading, undamped, with_damper_law

from hics_jax import models
from hics_jax._constants import GRAVITY


def test_passive_stiffness_matches_hand_derivation(passive):
    """K from the potential ½Σk d² + ½K_arb((d_L-d_R)/2b)² + ½Σk_t x_i², written out by hand."""
    v, s = passive.vehicle, passive.suspension
    a1, a2, b1, b2 = (float(x) for x in (v.a1, v.a2, v.b1, v.b2))
    kf, kr, Af, Ar = (float(x) for x in (s.k_f, s.k_r, s.arb_f, s.arb_r))
    ktf, ktr = float(v.k_tf), float(v.k_tr)
    K = np.zeros((7, 7))
    K[0, 0] = 2 * kf + 2 * kr
    K[0, 2] = K[2, 0] = -2 * a1 * kf + 2 * a2 * kr
    K[1, 1] = 2 * b1**2 * kf + 2 * b2**2 * kr + Af + Ar
    K[2, 2] = 2 * a1**2 * kf + 2 * a2**2 * kr
    for i, (k, sb, b, A, sa, a) in enumerate(
        [(kf, 1, b1, Af, -1, a1), (kf, -1, b1, Af, -1, a1), (kr, 1, b2, Ar, 1, a2),
         (kr, -1, b2, Ar, 1, a2)]
    ):
        w = 3 + i
        K[0, w] = K[w, 0] = -k
        K[1, w] = K[w, 1] = -sb * (b * k + A / (2 * b))
        K[2, w] = K[w, 2] = -sa * a * k
        K[w, w] = k + (ktf if i < 2 else ktr) + A / (4 * b**2)
    K[3, 4] = K[4, 3] = -Af / (4 * b1**2)
    K[5, 6] = K[6, 5] = -Ar / (4 * b2**2)
    # the body weight's moment through the CG height above the roll and pitch axes
    K[1, 1] -= float(v.m) * GRAVITY * float(v.dz_roll)
    K[2, 2] -= float(v.m) * GRAVITY * float(v.dz_pitch)
    np.testing.assert_allclose(np.asarray(models.build_model(passive).K), K, rtol=1e-12)


@pytest.mark.parametrize("name", ["passive", "his"])
def test_stiffness_and_damping_symmetric_positive(name, request):
    setup = request.getfixturevalue(name)
    m, c, k = (np.asarray(a) for a in models.linear_matrices(models.build_model(setup)))
    np.testing.assert_array_equal(k, k.T)
    np.testing.assert_array_equal(c, c.T)
    assert np.linalg.eigvalsh(k).min() > 0  # supported in every direction
    assert np.linalg.eigvalsh(c).min() > -1e-9 * np.abs(c).max()
    assert np.all(np.diag(m) > 0)


def test_his_pure_modes_move_only_their_unit(his):
    s = his.suspension
    mr = np.asarray(models.his_unit_map(s))  # P = T^-1 diag(1/MR)
    signs = models.modal_signs()
    mrs = np.array([float(s.mr_f)] * 2 + [float(s.mr_r)] * 2)
    for j, unit in enumerate(models.UNITS):
        d = mrs * signs[:, j] * 0.01  # wheel-station motion of pure mode j
        u = np.asarray(models.unit_displacements(s, jnp.asarray(d)))
        expect = np.zeros(4)
        expect[j] = 0.01
        np.testing.assert_allclose(u, expect, atol=1e-15, err_msg=unit)
    assert mr.shape == (4, 4)


def test_his_stiffness_is_diagonal_in_modal_wheel_patterns(his):
    """Wᵀ K_d W = diag(k_b, k_p, k_r, k_w) with W the wheel patterns of unit strokes, for any
    area ratios (here perturbed): the units are decoupled."""
    rng = np.random.default_rng(0)
    setup = his
    s = setup.suspension

    s = eqx.tree_at(lambda x: x.area_ratios, s, jnp.asarray(rng.uniform(0.6, 1.4, (4, 4))))
    setup = eqx.tree_at(lambda x: x.suspension, setup, s)
    kd = np.asarray(models.suspension_stiffness(setup))
    mrs = np.array([float(s.mr_f)] * 2 + [float(s.mr_r)] * 2)
    w = mrs[:, None] * np.asarray(models.t_matrix(s))
    np.testing.assert_allclose(
        w.T @ kd @ w, np.diag(np.asarray(s.unit_stiffness())), atol=1e-6 * float(s.k_p)
    )


def test_his_free_warp_and_passive_warp_stiffness(his, passive):
    warp = models.modal_signs()[:, 3]
    kd_his = np.asarray(models.suspension_stiffness(his))
    assert float(his.suspension.k_w) == 0.0
    np.testing.assert_allclose(kd_his @ warp, 0.0, atol=1e-9)
    # The ARBs of the passive car resist warp: that is what the HIS removes.
    kd_pas = np.asarray(models.suspension_stiffness(passive))
    assert warp @ kd_pas @ warp > 1e4


@pytest.mark.parametrize("name", ["passive", "his"])
def test_linearisation_matches_jacobian_of_dynamics(name, request):
    # Bilateral tyres: the smooth unilateral law's slope at the static load is 1 - O(w²/F0²),
    # not 1, so only the paper's tyre is exactly linear (tests/test_contact.py covers the law).
    setup = with_damper_law(paper_reading(request.getfixturevalue(name)), "linear")
    model = models.build_model(setup)
    m, c, k = models.linear_matrices(model)
    z4, z7 = jnp.zeros(4), jnp.zeros(7)
    jq = jax.jacfwd(lambda q: models.acceleration(model, q, z7, z4, z4, z7))(z7)
    jv = jax.jacfwd(lambda qd: models.acceleration(model, z7, qd, z4, z4, z7))(z7)
    minv = 1.0 / np.diag(np.asarray(m))
    np.testing.assert_allclose(jq, -minv[:, None] * np.asarray(k), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(jv, -minv[:, None] * np.asarray(c), rtol=1e-12, atol=1e-9)


def _trajectory(model, y0, t1=1.5):
    def rhs(t, y, args):
        q, qd = y[:7], y[7:]
        z4 = jnp.zeros(4)
        return jnp.concatenate([qd, models.acceleration(model, q, qd, z4, z4, jnp.zeros(7))])

    ts = jnp.linspace(0.0, t1, 301)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(rhs), diffrax.Kvaerno5(), 0.0, t1, 1e-4, y0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=1e-11, atol=1e-13),
        max_steps=200_000,
    )
    e = jax.vmap(lambda y: models.mechanical_energy(model, y[:7], y[7:]))(sol.ys)
    return sol.ys, np.asarray(e)


Y0 = jnp.array([0.01, 0.004, -0.003, 0.002, -0.004, 0.003, 0.001,
                0.05, -0.1, 0.08, 0.3, -0.2, 0.1, 0.25])


@pytest.mark.parametrize("name", ["passive", "his"])
@pytest.mark.slow
def test_undamped_energy_is_conserved(name, request):
    model = models.build_model(undamped(request.getfixturevalue(name)))
    _, e = _trajectory(model, Y0)
    assert np.max(np.abs(e - e[0])) / e[0] < 1e-7


@pytest.mark.parametrize("name", ["passive", "his"])
@pytest.mark.parametrize("law", ["smooth", "exact"])
@pytest.mark.slow
def test_damped_energy_dissipates(name, law, request):
    # The dampers' power balance on linear tyres (whose potential is ½ k_t x² inside K); the
    # contact law's own passivity is tested in tests/test_contact.py.
    setup = with_damper_law(paper_reading(request.getfixturevalue(name)), law)
    model = models.build_model(setup)
    ys, e = _trajectory(model, Y0, t1=1.0)
    assert np.all(np.diff(e) <= 1e-9 * e[0])  # never rises
    assert e[-1] < 0.05 * e[0]  # and most of it is gone after a second
    # Power balance: dE/dt along the flow equals minus the damper power, at every sample.
    for y in ys[::50]:
        q, qd = y[:7], y[7:]
        z4 = jnp.zeros(4)
        qdd = models.acceleration(model, q, qd, z4, z4, jnp.zeros(7))
        de_dt = qd @ (model.mass * qdd) + qd @ (model.K @ q)
        p = models.dissipated_power(model, qd)
        assert float(p) >= 0
        assert float(de_dt) == pytest.approx(-float(p), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("name", ["passive", "his"])
def test_static_equilibrium_under_aero_and_road(name, request):
    # The paper's reading (no weight moment in pitch): then the downforce, which makes no
    # pitch moment, splits between the axles exactly as its front share says.
    setup = dataclasses.replace(request.getfixturevalue(name), body_gravity=False)
    model = models.build_model(setup)
    veh = setup.vehicle
    loads = models.generalized_loads(veh, 25.0, 0.0, 0.0)
    road = jnp.full(4, 0.012)
    q0 = models.static_equilibrium(model, road, loads)
    z4 = jnp.zeros(4)
    acc = models.acceleration(model, q0, jnp.zeros(7), road, z4, loads)
    np.testing.assert_allclose(acc, 0.0, atol=1e-9)
    fz = models.tyre_loads(model, q0, jnp.zeros(7), road, z4)
    down = float(models.aero_downforce(veh, 25.0))
    assert float(fz.sum()) == pytest.approx(down, rel=1e-10)
    assert float(fz[:2].sum()) == pytest.approx(float(veh.aero_front_share) * down, rel=1e-10)
    assert float(q0[0]) < 0.012  # the car squats under downforce
    # A road raised uniformly just lifts everything by that amount.
    q_flat = models.static_equilibrium(model, z4, loads)
    lift = np.asarray(q0 - q_flat)[np.array([0, 3, 4, 5, 6])]
    np.testing.assert_allclose(lift, 0.012, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(q0 - q_flat)[1:3], 0.0, atol=1e-12)


@pytest.mark.parametrize("name", ["passive", "his"])
def test_batch_last_dynamics_equal_per_seed(name, request):
    # The engine's fixed-step batch runs acceleration and tyre_loads on (7, B) states;
    # every column must be the one-seed result.
    model = models.build_model(request.getfixturevalue(name))
    rng = np.random.default_rng(11)
    q, qd = (jnp.asarray(rng.normal(scale=0.01, size=(7, 6))) for _ in range(2))
    y, yr = (jnp.asarray(rng.normal(scale=0.005, size=(4, 6))) for _ in range(2))
    loads = jnp.asarray(rng.normal(scale=100.0, size=7))
    acc = models.acceleration(model, q, qd, y, yr, loads)
    tl = models.tyre_loads(model, q, qd, y, yr)
    one = jax.vmap(lambda a, b, c, d: models.acceleration(model, a, b, c, d, loads),
                   in_axes=1, out_axes=1)(q, qd, y, yr)
    one_tl = jax.vmap(lambda a, b, c, d: models.tyre_loads(model, a, b, c, d),
                      in_axes=1, out_axes=1)(q, qd, y, yr)
    np.testing.assert_allclose(np.asarray(acc), np.asarray(one), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(tl), np.asarray(one_tl), rtol=1e-13, atol=1e-9)


@pytest.mark.parametrize("name", ["passive", "his"])
def test_element_forces_of_one_law_equal_each_damper_alone(name, request):
    # element_forces evaluates four dampers of one law as one stacked call: each row must be
    # that damper's own force, bitwise, and dampers of different laws take the row-by-row path.
    setup = request.getfixturevalue(name)
    e_dot = jnp.asarray(np.random.default_rng(3).normal(scale=0.3, size=(4, 5)))

    def each(model):
        return np.stack([np.asarray(models.damper_force(d, e_dot[i]))
                         for i, d in enumerate(model.dampers)])

    model = models.build_model(setup)
    np.testing.assert_array_equal(np.asarray(models.element_forces(model, e_dot)), each(model))
    other = "linear" if model.dampers[0].law != "linear" else "smooth"
    first = models.build_model(with_damper_law(setup, other)).dampers[0]
    mixed = eqx.tree_at(lambda m: m.dampers, model, (first, *model.dampers[1:]))
    assert mixed.dampers[0].law != mixed.dampers[1].law
    np.testing.assert_array_equal(np.asarray(models.element_forces(mixed, e_dot)), each(mixed))
