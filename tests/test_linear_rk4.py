"""RK4 in propagator form (engine/_linear_rk4.py): RK4's states, a defensible quadrature,
gradients, and a clear refusal where the car is not exactly linear."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hics_jax as h
from hics_jax._errors import InputError
from hics_jax.engine import CONTACT_METRICS, METRICS
from hics_jax.engine._linear_rk4 import is_exactly_linear, rk4_maps
from hics_jax.engine._solver import _RK4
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

    term = h.engine._simulate.diffrax.ODETerm(lambda t, x, _: a @ x + b @ v(t))
    want, *_ = _RK4().step(term, t0, t0 + h_step, x0, None, None, False)
    px, pv = rk4_maps(a, b, h_step)
    got = px @ x0 + pv @ jnp.concatenate([v(t0), v(t0 + h_step / 2), v(t0 + h_step)])
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)


def test_which_setups_are_exactly_linear():
    linear = {n: is_exactly_linear(build_model(h.load_setup(n)))
              for n in ("bs19-passive-linear", "bs19-his-linear", "bs19-passive", "bs19-his")}
    assert linear == {"bs19-passive-linear": True, "bs19-his-linear": True,
                      "bs19-passive": False, "bs19-his": False}


def test_a_car_that_is_not_exactly_linear_is_refused_before_any_solve(passive, monkeypatch):
    from hics_jax.engine import _simulate

    def never(*_a, **_k):
        raise AssertionError("compiled a solve before refusing")

    monkeypatch.setattr(_simulate, "choose_step", never)
    monkeypatch.setattr(_simulate, "_run_chunks", never)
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
