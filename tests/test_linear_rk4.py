"""RK4 in propagator form (engine/_linear_rk4.py): RK4's states, a defensible quadrature,
gradients, and a clear refusal where the car is not exactly linear."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hics_jax as h
from hics_jax._errors import InputError
from hics_jax.engine import CONTACT_METRICS, METRICS, RK4
from hics_jax.engine._linear_rk4 import is_exactly_linear, rk4_maps
from hics_jax.models import build_model

INTEGRALS = tuple(k for k in METRICS if k not in CONTACT_METRICS)


def test_maps_are_one_rk4_step_of_a_forced_linear_system():
    """``Pₓ x + P_v [v(t), v(t+h/2), v(t+h)]`` is the engine's RK4 step on ``x' = A x + B v``."""
    rng = np.random.default_rng(3)
    a = jnp.asarray(rng.normal(size=(5, 5)) - 3.0 * np.eye(5))
    b = jnp.asarray(rng.normal(size=(5, 2)))
    x0 = jnp.asarray(rng.normal(size=5))
    t0, h_step = 0.3, 0.05

    def v(t):
        return jnp.stack([jnp.sin(7.0 * t), jnp.cos(3.0 * t) + t * t])

    term = h.engine._core.diffrax.ODETerm(lambda t, x, _: a @ x + b @ v(t))
    want, *_ = RK4().step(term, t0, t0 + h_step, x0, None, None, False)
    px, pv = rk4_maps(a, b, h_step)
    got = px @ x0 + pv @ jnp.concatenate([v(t0), v(t0 + h_step / 2), v(t0 + h_step)])
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)


def test_which_setups_are_exactly_linear():
    linear = {n: is_exactly_linear(build_model(h.load_setup(n)))
              for n in ("bs19-passive-linear", "bs19-his-linear", "bs19-passive", "bs19-his")}
    assert linear == {"bs19-passive-linear": True, "bs19-his-linear": True,
                      "bs19-passive": False, "bs19-his": False}


def test_a_car_that_is_not_exactly_linear_is_refused_before_any_solve(passive, monkeypatch):
    from hics_jax.engine import _plan, _simulate

    def never(*_a, **_k):
        raise AssertionError("compiled a solve before refusing")

    monkeypatch.setattr(_plan, "choose_step", never)
    monkeypatch.setattr(_simulate, "run_chunks", never)
    with pytest.raises(InputError, match="linear-rk4 takes exactly linear setups only"):
        h.simulate(passive, h.ConstantSpeed(duration=1.0), 2,
                   solver=h.SolverConfig(method="linear-rk4"))


def test_cli_refuses_linear_rk4_for_a_nonlinear_car_with_exit_2(capsys):
    from hics_jax.cli import main

    assert main(["simulate", "bs19-passive", "--seeds", "2", "--solver", "linear-rk4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "linear-rk4" in err[0] and "bs19-passive" in err[0]


@pytest.fixture(scope="module")
def linear():
    return h.load_setup("bs19-passive-linear")


@pytest.mark.slow
def test_states_are_rk4s_and_integrals_hold_the_tolerance(linear):
    """At one step: the step-end extrema (tracking, from the states alone) equal RK4's to
    rounding; the integrals differ by the quadrature only, and both sit within 0.1% of a
    0.25 ms reference."""
    sc = h.ConstantSpeed(duration=2.0)
    prop = h.simulate(linear, sc, 3, solver=h.SolverConfig(method="linear-rk4", dt=5e-3))
    rk4 = h.simulate(linear, sc, 3, solver=h.SolverConfig(method="rk4", dt=5e-3))
    ref = h.simulate(linear, sc, 3, solver=h.SolverConfig(method="rk4", dt=2.5e-4))
    assert prop.solver == "linear-rk4" and prop.ok.all()
    for k in ("tyre_load_FL_min", "tyre_load_RR_min", "travel_FL_max", "travel_RL_max"):
        np.testing.assert_allclose(prop.metrics[k], rk4.metrics[k], rtol=1e-11, err_msg=k)
    for run in (prop, rk4):
        err = max(float(np.max(np.abs(run.metrics[k] / ref.metrics[k] - 1))) for k in INTEGRALS)
        assert err < 1e-3, (run.solver, err)
    # the quadratures differ, so this is no rounding check: it would fail on equal numbers
    diff = max(float(np.max(np.abs(prop.metrics[k] / rk4.metrics[k] - 1))) for k in INTEGRALS)
    assert 1e-9 < diff < 2e-3


@pytest.mark.slow
def test_gradient_through_linear_rk4_matches_finite_differences(linear):
    sc = h.ConstantSpeed(duration=1.0)
    cfg = h.SolverConfig(method="linear-rk4", dt=4e-3)

    def mean_bounce(k_f):
        s = eqx.tree_at(lambda x: x.suspension.k_f, linear, k_f)
        return jnp.mean(h.simulate(s, sc, 2, solver=cfg).metrics["bounce_rms"])

    k0 = jnp.asarray(linear.suspension.k_f)
    g = jax.grad(mean_bounce)(k0)
    eps = 1e-4 * k0
    fd = (mean_bounce(k0 + eps) - mean_bounce(k0 - eps)) / (2 * eps)
    assert float(g) != 0.0
    np.testing.assert_allclose(float(g), float(fd), rtol=1e-5)


@pytest.mark.slow
def test_auto_under_a_trace_takes_linear_rk4_for_the_linear_car(linear):
    """Linearity is structural, so ``auto`` knows it under ``jax.grad`` too: the gradient is
    that of ``linear-rk4`` at the a-priori step, the same stability rule as RK4's."""
    from functools import partial

    from hics_jax.engine._stability import stable_step

    sc = h.ConstantSpeed(duration=1.0)
    seen = []

    def mean_bounce(k_f, solver):
        s = eqx.tree_at(lambda x: x.suspension.k_f, linear, k_f)
        res = h.simulate(s, sc, 2, solver=solver)
        seen.append(res.solver)
        return jnp.mean(res.metrics["bounce_rms"])

    k0 = jnp.asarray(linear.suspension.k_f)
    g_auto = jax.grad(partial(mean_bounce, solver=h.SolverConfig()))(k0)
    dt = float(stable_step(build_model(linear), h.SolverConfig(method="linear-rk4")))
    pinned = h.SolverConfig(method="linear-rk4", dt=dt)
    g_pinned = jax.grad(partial(mean_bounce, solver=pinned))(k0)
    assert seen == ["linear-rk4", "linear-rk4"]
    np.testing.assert_allclose(float(g_auto), float(g_pinned), rtol=1e-9)


@pytest.mark.slow
def test_precomputed_maps_fail_a_step_of_another_length_and_a_bare_solver_recomputes(linear):
    """The engine's maps are for its whole steps: a step of another length must fail, never
    apply the wrong matrices; one without maps recomputes them for that step instead."""
    import diffrax

    from hics_jax.engine import BatchConfig, make_roads, prepare, solver_for, track_start
    from hics_jax.engine import _core as S

    setup, trace = prepare(linear, h.ConstantSpeed(duration=1.0))
    cfg = BatchConfig.for_trace(trace, solver=h.SolverConfig(method="linear-rk4"))
    table = make_roads(jnp.arange(2), jnp.asarray(0), cfg)
    model = build_model(setup)
    x0, ref = S.initial_batch(model, setup.vehicle, trace, table)
    args = (model, setup.vehicle, trace, table, ref)
    y0 = (x0, jnp.zeros((2, 15, 2)), track_start(S.observe_contact(jnp.zeros(()), x0, args)))
    term = diffrax.ODETerm(S.vector_field)
    h4, h5 = jnp.asarray(0.004), jnp.asarray(0.005)

    def step(solver, h):
        state = solver.init(term, jnp.asarray(0.0), h, y0, args)
        return solver.step(term, jnp.asarray(0.0), h, y0, args, state, False)

    cfg = cfg.solver
    fixed = solver_for(cfg, model, h4)
    assert step(fixed, h4)[-1] == diffrax.RESULTS.successful
    assert step(fixed, h5)[-1] != diffrax.RESULTS.successful
    bare, pinned = step(solver_for(cfg, model), h5), step(solver_for(cfg, model, h5), h5)
    assert bare[-1] == diffrax.RESULTS.successful
    np.testing.assert_array_equal(bare[0][0], pinned[0][0])
    assert not np.allclose(bare[0][0], step(fixed, h5)[0][0])  # the h4 maps would be wrong
    # A step starts from the road, loads and outputs the last step ended on (carried in the
    # solver state): the same numbers as reading them afresh, unless a jump says they are
    # stale, when they are read again.
    s0 = fixed.init(term, jnp.asarray(0.0), h4, y0, args)
    y1, _, _, s1, _ = fixed.step(term, jnp.asarray(0.0), h4, y0, args, s0, False)
    t1, t2 = h4, 2 * h4
    fresh = fixed.init(term, t1, t2, y1, args)
    carried = fixed.step(term, t1, t2, y1, args, s1, False)[0]
    again = fixed.step(term, t1, t2, y1, args, fresh, False)[0]
    for a, b in zip(carried, again, strict=True):
        np.testing.assert_array_equal(a, b)
    stale = (s1[0], jax.tree_util.tree_map(jnp.zeros_like, s1[1]))
    assert not np.allclose(fixed.step(term, t1, t2, y1, args, stale, False)[0][0], carried[0])
    jumped = fixed.step(term, t1, t2, y1, args, stale, jnp.asarray(True))[0]
    for a, b in zip(jumped, again, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
