"""Lawson RK4 (engine/_lawson.py): its order and accuracy on the stiff HIS against a tight
reference, exactness on a linear unforced model, and its gradient against differences."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hics_jax as h
from hics_jax.engine._accuracy import INTEGRALS

SC = h.ConstantSpeed(duration=0.5)


def lawson(dt):
    return h.SolverConfig(method="lawson4", dt=dt)


def worst(a, b):
    return max(float(np.max(np.abs(np.asarray(a.metrics[k]) / np.asarray(b.metrics[k]) - 1)))
               for k in INTEGRALS)


@pytest.fixture(scope="module")
def his_runs(his):
    ref = h.simulate(his, SC, 2, solver=h.SolverConfig(method="rk4", dt=1e-4))
    return ref, {dt: h.simulate(his, SC, 2, solver=lawson(dt)) for dt in (8e-3, 4e-3, 2e-3)}


@pytest.mark.slow
def test_lawson_is_accurate_and_converges_where_rk4_is_unstable(his_runs, his):
    ref, runs = his_runs
    err = {dt: worst(r, ref) for dt, r in runs.items()}
    # RK4 is unstable above 0.8 ms on this car; Lawson RK4 holds 0.1% at 4 ms ...
    assert all(r.ok.all() for r in runs.values())
    assert err[4e-3] < 1e-3
    # ... and converges, at an observed order near 1.5-2 rather than the formal 4: the road
    # rate (v times the C¹ interpolant's slope) has kinks at every node, 2 ms apart at
    # 25 m/s, which no fixed-step method of the road's grid can step over smoothly.
    assert err[8e-3] > 2.0 * err[4e-3] > 0 and err[8e-3] > 5.0 * err[2e-3]
    # 8 ms does not divide 0.5 s: the engine runs 63 equal steps of 0.5/63 s. With diffrax's
    # first step of dt0 and T/n after it, every step would recompute both exponentials.
    whole = h.simulate(his, SC, 2, solver=lawson(0.5 / 63))
    for k in INTEGRALS:
        np.testing.assert_array_equal(runs[8e-3].metrics[k], whole.metrics[k])


def test_lawson_is_exact_for_the_linear_part():
    import diffrax

    from hics_jax.engine._lawson import Lawson4

    a = jnp.array([[0.0, 1.0], [-4e6, -3.5e3]])  # stiff: a root near -3500 1/s

    # the solver carries its linear part and never opens args (None here)
    term = diffrax.ODETerm(lambda t, y, args: (a @ y[0], jnp.zeros(1), jnp.zeros(1)))
    y0 = (jnp.array([1e-3, 0.0]), jnp.zeros(1), jnp.zeros(1))
    sol = diffrax.diffeqsolve(term, Lawson4(linear_part=a), 0.0, 0.05, 0.01, y0, args=None,
                              saveat=diffrax.SaveAt(t1=True))
    exact = jax.scipy.linalg.expm(a * 0.05) @ y0[0]
    np.testing.assert_allclose(sol.ys[0][0], exact, rtol=1e-9, atol=1e-15)


def test_lawson_step_is_the_textbook_formula():
    # The step applies E as E2 E2 and carries g by its second half (q' = q̇ makes the first
    # vanish): on a nonlinear oscillator it must be Lawson RK4 as written in the module doc,
    # x+ = E x + h/6 (E G1 + 2 E2 (G2 + G3) + G4), with E = expm(A h).
    import diffrax

    from hics_jax.engine import Lawson4

    a = jnp.array([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0],
                   [-4e4, 1e4, -3.5e3, 50.0], [2e4, -3e4, 80.0, -900.0]])

    def f(t, x):
        return a @ x + jnp.concatenate([jnp.zeros(2), jnp.array([-3e6, 1e6]) * x[:2] ** 3
                                        + jnp.array([jnp.sin(40.0 * t), 0.0])])

    hstep, x0 = 0.004, jnp.array([1e-2, -5e-3, 0.3, -0.2])
    term = diffrax.ODETerm(lambda t, y, args: (f(t, y[0]), jnp.zeros(1), jnp.zeros(1)))
    y0 = (x0, jnp.zeros(1), jnp.zeros(1))
    sol = diffrax.diffeqsolve(term, Lawson4(linear_part=a), 0.0, hstep, hstep, y0, args=None,
                              saveat=diffrax.SaveAt(t1=True))
    e, e2 = jax.scipy.linalg.expm(a * hstep), jax.scipy.linalg.expm(a * hstep / 2)

    def g(t, x):
        return f(t, x) - a @ x

    g1 = g(0.0, x0)
    g2 = g(hstep / 2, e2 @ (x0 + hstep / 2 * g1))
    g3 = g(hstep / 2, e2 @ x0 + hstep / 2 * g2)
    g4 = g(hstep, e @ x0 + hstep * e2 @ g3)
    want = e @ x0 + hstep / 6 * (e @ g1 + 2 * e2 @ (g2 + g3) + g4)
    assert float(jnp.max(jnp.abs(g1[:2]))) == 0.0  # the structure the step relies on
    np.testing.assert_allclose(sol.ys[0][0], want, rtol=1e-12, atol=1e-16)


@pytest.mark.slow
def test_lawson_gradient_matches_finite_differences(his):
    sc = h.ConstantSpeed(duration=0.25)

    def objective(c_p):
        s = eqx.tree_at(lambda x: x.suspension.damper_p.rate, his, c_p)
        return jnp.mean(h.simulate(s, sc, 2, solver=lawson(5e-3)).metrics["pitch_std"])

    x0 = jnp.asarray(float(his.suspension.damper_p.rate))
    g = jax.grad(objective)(x0)
    eps = 1e-4 * float(x0)
    fd = (objective(x0 + eps) - objective(x0 - eps)) / (2 * eps)
    assert float(g) == pytest.approx(float(fd), rel=1e-4) and float(g) != 0.0


@pytest.mark.slow
def test_implicit_kvaerno5_runs_through_the_engine_wrapper(his_runs, his):
    """diffrax's implicit solvers are named methods too: the engine's contact-tracking wrapper
    must pass their root finder through (it once raised AttributeError), and on the stiff HIS
    Kvaerno5 agrees with the tight reference."""
    ref, _ = his_runs
    # the road's slope has kinks at every node (2 ms apart at 25 m/s), which hold an adaptive
    # method to short steps whatever its stability: give it the steps
    cfg = h.SolverConfig(method="kvaerno5", rtol=1e-6, atol=1e-9, max_steps_per_second=100_000)
    # one seed: an implicit solve is the slowest run of the module, and its batch costs
    # every lane the worst seed's steps
    res = h.simulate(his, SC, np.array([1]), solver=cfg)
    assert res.ok.all()
    assert max(float(np.max(np.abs(np.asarray(res.metrics[k]) / np.asarray(ref.metrics[k])[1:]
                                   - 1))) for k in INTEGRALS) < 1e-3


@pytest.mark.slow
def test_lawson_with_precomputed_propagators_fails_a_step_of_another_length(his):
    # The propagators of a fixed-step solve are computed once, for whole steps; a step of any
    # other length would apply the wrong exponentials, so it must fail, never pass silently.
    import diffrax

    from hics_jax.engine import Lawson4
    from hics_jax.models import build_model, state_space

    model = build_model(his)
    term = diffrax.ODETerm(lambda t, y, args: jax.tree_util.tree_map(jnp.zeros_like, y))
    y0 = (jnp.ones(14), jnp.zeros(2), jnp.zeros(1))
    h0 = jnp.asarray(0.004)
    bare = Lawson4(linear_part=state_space(model)[0])
    fixed = bare.with_step(h0)

    def result(solver, h):
        state = solver.init(term, 0.0, h, y0, None)
        return solver.step(term, jnp.asarray(0.0), h, y0, None, state, False)[-1]

    assert result(fixed, h0) == diffrax.RESULTS.successful
    assert result(fixed, jnp.asarray(0.005)) != diffrax.RESULTS.successful
    assert result(bare, jnp.asarray(0.005)) == diffrax.RESULTS.successful


@pytest.mark.slow
def test_a_driver_step_is_rounded_down_to_whole_steps(his):
    # A traced step that does not divide the duration runs as the next whole step, like a
    # user's dt: every step then has the length the Lawson propagators were computed for.
    from hics_jax.engine import BatchConfig, prepare, solve_batch

    setup, trace = prepare(his, SC)
    cfg = BatchConfig.for_trace(trace, solver=h.SolverConfig(method="lawson4"))
    run = eqx.filter_jit(lambda s, dt: solve_batch(s, trace, jnp.arange(2), jnp.asarray(0), cfg,
                                                   step=dt))
    odd, whole = run(setup, jnp.asarray(0.0049)), run(setup, jnp.asarray(0.5 / 103))
    assert odd.status.tolist() == [0, 0] and odd.num_steps.tolist() == [103, 103]
    for k in INTEGRALS:
        np.testing.assert_array_equal(odd.metrics[k], whole.metrics[k])
