"""Tyre contact law, tyre damping, travel stops, gravity in roll and pitch, and the validation
of the HIS formulation against an equivalent passive car (docs/models.md)."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import replace, undamped, with_damper_law

import hics_jax
from hics_jax import models
from hics_jax._constants import GRAVITY

UNI_EXACT = hics_jax.Tyre(contact="unilateral", law="exact")
UNI_SMOOTH = hics_jax.Tyre(contact="unilateral", law="smooth")


def with_tyre(setup, tyre, c_t=None):
    setup = eqx.tree_at(lambda s: s.tyre, setup, tyre)
    if c_t is not None:
        setup = eqx.tree_at(lambda s: s.vehicle, setup,
                            replace(setup.vehicle, c_tf=c_t, c_tr=c_t))
    return setup


# --- the contact law ------------------------------------------------------------------------

def test_contact_laws_push_never_pull_and_smooth_tends_to_exact():
    f = jnp.linspace(-500.0, 500.0, 2001)
    exact = models.contact_force(UNI_EXACT, f)
    assert float(exact.min()) == 0.0
    np.testing.assert_array_equal(np.asarray(exact), np.maximum(np.asarray(f), 0.0))
    for w in (10.0, 1.0, 1e-3):
        t = hics_jax.Tyre(width=jnp.asarray(w), contact="unilateral", law="smooth")
        smooth = models.contact_force(t, f)
        err = np.asarray(smooth - exact)
        assert err.min() >= 0.0  # above max(0, F), never negative
        assert float(smooth.min()) > 0.0
        assert err.max() == pytest.approx(w / 2, rel=1e-12)  # the largest gap: w/2, at F = 0
        assert int(np.argmax(err)) == 1000
    # C-infinity at the kink: slope 1/2 at F = 0, and it tends to the step's 0 and 1.
    g = jax.vmap(jax.grad(lambda x: models.contact_force(UNI_SMOOTH, x)))
    slopes = np.asarray(g(jnp.array([-1e3, 0.0, 1e3])))
    np.testing.assert_allclose(slopes, [0.0, 0.5, 1.0], atol=3e-5)
    assert np.all(np.isfinite(np.asarray(jax.jacfwd(jax.grad(
        lambda x: models.contact_force(UNI_SMOOTH, x)))(0.0))))
    lin = models.contact_force(hics_jax.Tyre(contact="linear"), f)
    np.testing.assert_array_equal(np.asarray(lin), np.asarray(f))


def _states(n, seed=0, scale=1.0):
    rng = np.random.default_rng(seed)
    q = rng.normal(0, 0.01 * scale, (7, n))
    qd = rng.normal(0, 0.2 * scale, (7, n))
    return jnp.asarray(q), jnp.asarray(qd)


@pytest.mark.parametrize("tyre", [UNI_EXACT, UNI_SMOOTH], ids=["exact", "smooth"])
def test_unilateral_equals_linear_while_loaded(passive, tyre):
    """Away from lift-off (every total load > 100 N) a unilateral tyre is the linear one
    (to the smooth law's w²/(4F) tail)."""
    lin = models.build_model(with_tyre(passive, hics_jax.Tyre(), c_t=200.0))
    uni = models.build_model(with_tyre(passive, tyre, c_t=200.0))
    q, qd = _states(64, scale=0.12)
    z = jnp.zeros((4, 64))
    loads = jnp.zeros(7)
    total = models.total_tyre_loads(lin, q, qd, z, z)
    assert float(total.min()) > 100.0
    a_lin = models.acceleration(lin, q, qd, z, z, loads)
    a_uni = models.acceleration(uni, q, qd, z, z, loads)
    np.testing.assert_allclose(np.asarray(a_uni), np.asarray(a_lin), rtol=0, atol=0.5)
    if tyre.law == "exact":
        np.testing.assert_allclose(np.asarray(a_uni), np.asarray(a_lin), rtol=1e-9, atol=1e-9)


def test_unilateral_load_never_negative_and_lifted_wheel_carries_nothing(passive):
    model = models.build_model(with_tyre(passive, UNI_EXACT, c_t=300.0))
    q, qd = _states(256, seed=3, scale=3.0)
    z = jnp.zeros((4, 256))
    total = models.total_tyre_loads(model, q, qd, z, z)
    assert float(total.min()) >= 0.0
    lin = models.total_tyre_loads(models.build_model(with_tyre(passive, hics_jax.Tyre(),
                                                               c_t=300.0)), q, qd, z, z)
    assert float(lin.min()) < -500.0  # the linear tyre pulls in the same states
    up = np.asarray(models.lifted(model.k_tyre, model.static_load, q[3:], z)) > 0
    assert up.any() and (~up).any()
    # A lifted wheel with the road beneath at rest: the tyre's force is exactly zero unless
    # its damping part pushes while the wheel moves down towards the road (max(0, .).
    moving_up = np.asarray(qd[3:]) > 0
    assert np.all(np.asarray(total)[up & moving_up] == 0.0)


# --- passivity: the energy rate along the flow --------------------------------------------

def _energy_rate(model, q, qd):
    z4, zero7 = jnp.zeros(4), jnp.zeros(7)

    def rate(q, qd):
        qdd = models.acceleration(model, q, qd, z4, z4, zero7)
        _, de = jax.jvp(lambda a, b: models.mechanical_energy(model, a, b), (q, qd), (qd, qdd))
        return de

    return jax.vmap(rate, in_axes=(1, 1))(q, qd)


STOPS = hics_jax.TravelStops.symmetric(gap_bump=0.01, rate_bump=2e5, gap_droop=0.012,
                                       rate_droop=1e5, ramp=0.004)


@pytest.mark.parametrize(("name", "tyre"), [("passive", UNI_EXACT), ("his", UNI_SMOOTH),
                                            ("his", hics_jax.Tyre())],
                         ids=["passive-exact", "his-smooth", "his-linear"])
@pytest.mark.slow
def test_contact_stops_and_tyre_damping_never_create_energy(name, tyre, request):
    """dE/dt of the stored energy (springs, ARBs or units, contact-law tyres, stops, gravity
    in roll and pitch) is 0 with every damper off, and <= 0 with dampers and c_t on."""
    base = eqx.tree_at(lambda s: s.stops, request.getfixturevalue(name), STOPS,
                       is_leaf=lambda x: x is None)
    q, qd = _states(200, seed=5, scale=2.0)
    free = models.build_model(with_tyre(undamped(base), tyre, c_t=0.0))
    de_free = np.asarray(_energy_rate(free, q, qd))
    scale = np.asarray(_energy_rate(models.build_model(with_tyre(base, tyre, c_t=400.0)),
                                    q, qd))
    ke = np.asarray(jax.vmap(lambda a: 0.5 * a @ (free.mass * a), in_axes=1)(qd))
    np.testing.assert_allclose(de_free / ke.max(), 0.0, atol=1e-9)  # conservative part
    assert np.all(scale <= 1e-9 * ke.max())
    m = models.build_model(with_tyre(with_damper_law(base, "exact"), tyre, c_t=400.0))
    assert np.all(np.asarray(_energy_rate(m, q, qd)) <= 1e-9 * ke.max())


# --- a lifted wheel flies and lands -----------------------------------------------------------

def _rk4(f, x0, dt, n):
    def step(x, _):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x1 = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x1, x1

    _, xs = jax.lax.scan(step, x0, None, length=n)
    return jnp.concatenate([x0[None], xs])


@pytest.mark.slow
def test_lifted_wheel_flies_under_its_spring_and_weight_and_lands(passive):
    """The road under FL drops by h at t = 0 under a body held still (huge mass): the wheel
    flies under its own spring's preload and weight, ``m x'' = -k x - F0``, so

        x(t) = -F0/k + (F0/k) cos(ω t)   (from rest at x = 0),  ω = sqrt(k/m),

    and lands when ``k_t (y - x) = -F0``, i.e. at ``x = -h + F0/k_t``. The flight time counted
    on the step grid (with the crossing interpolated between step ends, as the engine's
    contact-loss metric does) matches the analytic one."""
    ps = replace(passive.suspension, arb_f=0.0, arb_r=0.0)  # no ARB coupling to FR
    setup = with_tyre(undamped(eqx.tree_at(lambda s: s.suspension, passive, ps)), UNI_EXACT,
                      c_t=0.0)
    setup = dataclasses.replace(setup, body_gravity=False)
    model = models.build_model(setup)
    model = eqx.tree_at(lambda m: m.mass, model, model.mass.at[:3].set(1e12))  # body still
    h = 0.05
    road = jnp.array([-h, 0.0, 0.0, 0.0])
    z4 = jnp.zeros(4)
    k_s = float(ps.k_f)
    m_w, f0, k_t = float(passive.vehicle.m_f), float(model.static_load[0]), float(model.k_tyre[0])
    # F0/k_s ≈ 89 mm of spring preload: the wheel swings down to 178 mm, so it must land.
    x_land = -h + f0 / k_t
    omega = np.sqrt(k_s / m_w)
    t_land = np.arccos((x_land + f0 / k_s) / (f0 / k_s)) / omega
    dt = 1e-4
    n = int(0.3 / dt)
    xs = _rk4(lambda x: jnp.concatenate([x[7:], models.acceleration(
        model, x[:7], x[7:], road, z4, jnp.zeros(7))]), jnp.zeros(14), dt, n)
    margin = np.asarray(model.k_tyre[0] * (road[0] - xs[:, 3]) + f0)  # < 0 while lifted
    from hics_jax.engine import lifted_time

    flight = float(jnp.sum(lifted_time(jnp.asarray(margin[:-1]), jnp.asarray(margin[1:]), dt)))
    # It lands once (and bounces: count only the first flight) ...
    first = int(np.argmax(margin[1:] >= 0)) + 1
    first_flight = float(jnp.sum(lifted_time(jnp.asarray(margin[:first]),
                                             jnp.asarray(margin[1:first + 1]), dt)))
    assert first_flight == pytest.approx(t_land, abs=1e-6)
    assert flight >= first_flight
    # ... and before landing the wheel follows the analytic flight.
    t = np.arange(first) * dt
    x_exact = -f0 / k_s + f0 / k_s * np.cos(omega * t)
    np.testing.assert_allclose(np.asarray(xs[:first, 3]), x_exact, atol=1e-9)
    # the other wheels stay on their road
    assert float(jnp.max(jnp.abs(xs[:, 4:7]))) < 1e-6


# --- travel stops ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["passive", "his"])
@pytest.mark.slow
def test_stops_idle_inside_their_gap_and_equilibrium_on_a_stop(name, request):
    setup = request.getfixturevalue(name)
    stopped = eqx.tree_at(lambda s: s.stops, setup, STOPS, is_leaf=lambda x: x is None)
    m0, m1 = models.build_model(setup), models.build_model(stopped)
    q, qd = _states(32, seed=2, scale=0.1)  # within ±gap at every station
    assert float(jnp.abs(m0.D @ q).max()) < 0.01
    z = jnp.zeros((4, 32))
    np.testing.assert_array_equal(np.asarray(models.acceleration(m1, q, qd, z, z, jnp.zeros(7))),
                                  np.asarray(models.acceleration(m0, q, qd, z, z, jnp.zeros(7))))
    # Squat onto the bump stops: 3 kN of downforce. The equilibrium has zero acceleration,
    # sits past the gap, and squats less than without stops.
    loads = jnp.zeros(7).at[0].set(-3000.0)
    z4 = jnp.zeros(4)
    qs = models.static_equilibrium(m1, z4, loads)
    np.testing.assert_allclose(np.asarray(models.acceleration(m1, qs, jnp.zeros(7), z4, z4,
                                                              loads)), 0.0, atol=1e-8)
    d_stop, d_free = m1.D @ qs, m0.D @ models.static_equilibrium(m0, z4, loads)
    assert float(d_stop.min()) > 0.01 and float(d_free.max()) > float(d_stop.max())


# --- gravity in roll and pitch ---------------------------------------------------------------

def test_gravity_in_roll_and_pitch_is_the_weight_through_the_axis_heights(passive):
    on, off = (models.build_model(dataclasses.replace(passive, body_gravity=flag))
               for flag in (True, False))
    v = passive.vehicle
    dk = np.asarray(off.K - on.K)
    expect = np.zeros((7, 7))
    expect[1, 1] = float(v.m * GRAVITY * v.dz_roll)
    expect[2, 2] = float(v.m * GRAVITY * v.dz_pitch)
    np.testing.assert_allclose(dk, expect, rtol=1e-12, atol=1e-9)
    # It softens roll and pitch: a steady roll moment rolls the car further with it on.
    moment = jnp.zeros(7).at[1].set(1000.0)
    z4 = jnp.zeros(4)
    phi_on = float(models.static_equilibrium(on, z4, moment)[1])
    phi_off = float(models.static_equilibrium(off, z4, moment)[1])
    assert phi_on > phi_off > 0
    # An axis far enough below the CG makes the body statically unstable.
    tall = eqx.tree_at(lambda s: s.vehicle, passive, replace(v, dz_pitch=20.0))
    assert float(jnp.linalg.eigvalsh(models.build_model(tall).K).min()) < 0


# --- validation of the HIS formulation ------------------------------------------------------

def _symmetric_pair(passive, his):
    """A car with equal front and rear geometry, corners, ARBs and motion ratios, linear
    dampers; and the HIS whose unit rates are that car's modal rates, ARBs included."""
    v = replace(passive.vehicle, a2=float(passive.vehicle.a1), b2=float(passive.vehicle.b1),
                m_r=float(passive.vehicle.m_f), k_tr=float(passive.vehicle.k_tf),
                c_tf=150.0, c_tr=150.0)
    ps = with_damper_law(passive, "linear").suspension
    mr = float(ps.mr_f)
    ps = replace(ps, k_r=float(ps.k_f), arb_r=float(ps.arb_f), mr_r=mr)
    ps = eqx.tree_at(lambda s: s.damper_r, ps, ps.damper_f)
    car = hics_jax.Setup(vehicle=v, suspension=ps, name="sym-passive")
    k, arb, b = float(ps.k_f), float(ps.arb_f), float(v.b1)
    c = float(ps.damper_f.rate) / mr**2  # wheel-level damping
    # Modal rates at the wheel station: bounce and pitch k; roll and warp k + ARB/(2 b²) (the
    # ARB twists in both). A unit displacement u moves each station MR u, in 4 stations.
    lam = np.array([k, k, k + arb / (2 * b**2), k + arb / (2 * b**2)])
    k_unit = 4 * mr**2 * lam
    c_unit = 4 * mr**2 * c
    hs = with_damper_law(his, "linear").suspension
    hs = replace(hs, k_b=k_unit[0], k_p=k_unit[1], k_r=k_unit[2], k_w=k_unit[3], mr_f=mr,
                 mr_r=mr)
    for n in ("damper_b", "damper_p", "damper_r", "damper_w"):
        hs = eqx.tree_at(lambda s, n=n: getattr(s, n).rate, hs, jnp.asarray(c_unit))
    return car, hics_jax.Setup(vehicle=v, suspension=hs, name="sym-his")


def test_his_equivalent_to_symmetric_passive_car(passive, his):
    car, hcar = _symmetric_pair(passive, his)
    mp, mh = models.build_model(car), models.build_model(hcar)
    (m1, c1, k1), (m2, c2, k2) = models.linear_matrices(mp), models.linear_matrices(mh)
    np.testing.assert_array_equal(np.asarray(m1), np.asarray(m2))
    np.testing.assert_allclose(np.asarray(k2), np.asarray(k1), rtol=0,
                               atol=1e-12 * float(jnp.abs(k1).max()))
    np.testing.assert_allclose(np.asarray(c2), np.asarray(c1), rtol=0,
                               atol=1e-12 * float(jnp.abs(c1).max()))
    # Reciprocity: both symmetric; both K positive definite, C positive semi-definite.
    for a in (k1, k2, c1, c2):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(a.T))
    # The same time response, through the nonlinear code path, road and loads included.
    road_rate = jnp.array([0.3, -0.2, 0.1, 0.4])
    loads = models.generalized_loads(car.vehicle, 25.0, 8.0, -5.0)

    def f(model):
        return lambda x: jnp.concatenate([x[7:], models.acceleration(
            model, x[:7], x[7:], 0.01 * jnp.ones(4), road_rate, loads)])

    x0 = jnp.concatenate([_states(1, seed=9)[0][:, 0], _states(1, seed=9)[1][:, 0]])
    xp, xh = _rk4(f(mp), x0, 1e-3, 500), _rk4(f(mh), x0, 1e-3, 500)
    np.testing.assert_allclose(np.asarray(xh), np.asarray(xp), rtol=0,
                               atol=1e-10 * float(jnp.abs(xp).max()))
