"""Solvers as objects: a configuration holds diffrax solver and controller objects, the
engine compares their types, not names, and the engine's solvers carry their data (never
reading the problem's ``args``), so one compiled program serves every setup."""

import ast
import pathlib

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hics_jax as h
from hics_jax._errors import InputError
from hics_jax.engine import (
    RK4,
    FixedStepMethod,
    FixedTsit5,
    Heun,
    Lawson4,
    LinearRK4,
    SolverConfig,
    choose_solver,
    solver_for,
)
from hics_jax.models import build_model, state_space

ENGINE = pathlib.Path(h.__file__).parent / "engine"
NAMES = ("auto", "tsit5", "dopri5", "dopri8", "bosh3", "kvaerno5", "kvaerno3", "rk4", "heun",
         "midpoint", "ralston", "tsit5-fixed", "lawson4", "linear-rk4")


def test_a_name_becomes_its_objects_once_and_keeps_its_name():
    for name in NAMES:
        cfg = SolverConfig(method=name)
        assert cfg.name == name  # what Results.solver and the JSON report
        assert isinstance(cfg.solver, diffrax.AbstractSolver)
        assert isinstance(cfg.stepsize_controller, diffrax.AbstractStepSizeController)
    assert type(SolverConfig(method="tsit5").stepsize_controller) is diffrax.PIDController
    fixed = SolverConfig(method="tsit5-fixed")
    assert isinstance(fixed.solver, FixedTsit5) and not fixed.adaptive
    assert fixed.stability_limit == 3.5 == fixed.solver.stability_limit
    kv = SolverConfig(method="kvaerno5", rtol=1e-7, atol=1e-9).solver
    assert (kv.root_finder.rtol, kv.root_finder.atol) == (1e-7, 1e-9)


def test_configurations_compare_by_their_objects():
    # a name and the object it stands for are one configuration: one compiled program
    assert SolverConfig(method="rk4") == SolverConfig(method=RK4())
    assert hash(SolverConfig(method="rk4")) == hash(SolverConfig(method=RK4()))
    assert SolverConfig(method="tsit5") == SolverConfig(method="tsit5")  # the PID's norm too
    assert SolverConfig(method="rk4") != SolverConfig(method="heun")
    assert SolverConfig() != SolverConfig(method="rk4")  # auto is not yet a choice
    assert SolverConfig(method=Lawson4()).name == "lawson4"
    # each fixed-step method knows its own stability limit; a user's diffrax object knows
    # none, and so needs its step
    assert [c().stability_limit for c in (RK4, Heun, LinearRK4, Lawson4)] == [
        2.785, 2.0, 2.785, None]
    assert SolverConfig(method=diffrax.Heun(), dt=1e-3).stability_limit is None
    with pytest.raises(InputError, match="needs an explicit step dt"):
        SolverConfig(method=diffrax.Heun())
    assert SolverConfig(method=Heun()).chooses_step  # the engine's own: a step is chosen


def test_choose_solver_maps_structure_and_stiffness_to_an_object():
    linear = eqx.filter_eval_shape(build_model, h.load_setup("bs19-passive-linear"))
    passive = eqx.filter_eval_shape(build_model, h.load_setup("bs19-passive"))
    assert isinstance(choose_solver(linear, 5e-3), LinearRK4)
    assert isinstance(choose_solver(passive, 5e-3), RK4)
    assert isinstance(choose_solver(passive, 1e-3), Lawson4)  # held by stability: stiff
    assert isinstance(choose_solver(passive, None), RK4)  # traced: no values, no stiffness
    assert all(isinstance(choose_solver(m, s), FixedStepMethod)
               for m in (linear, passive) for s in (None, 1e-3, 5e-3))


def test_no_engine_module_compares_a_method_name():
    # names are converted once, in SolverConfig; the engine compares objects and types
    offenders = []
    for f in sorted(ENGINE.glob("*.py")):
        if f.name == "_solver.py":
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Compare):
                for side in (node.left, *node.comparators):
                    if isinstance(side, ast.Constant) and side.value in NAMES:
                        offenders.append(f"{f.name}:{node.lineno}")
    assert offenders == []


def _other_his(his, factor):
    # the pitch mode's hydraulic damping scaled: another linear part, one model structure
    rate = his.suspension.damper_p.rate
    return eqx.tree_at(lambda x: x.suspension.damper_p.rate, his, factor * rate)


def _fake_args_step(solver, y0, term, h_step):
    # args=None: a solver that opened the problem's args would fail here
    state = solver.init(term, jnp.asarray(0.0), h_step, y0, None)
    return solver.step(term, jnp.asarray(0.0), h_step, y0, None, state, False)[0]


def test_a_lawson_solver_carries_its_setup_as_data():
    # One compiled step, two setups: the solver's linear part and propagators are array
    # fields, arguments of the program, so the second setup reuses it and gets its own
    # exact answer (that of a program compiled for it alone).
    his = h.load_setup("bs19-his")
    stiffer = _other_his(his, 1.5)
    cfg = SolverConfig(method="lawson4")
    term = diffrax.ODETerm(lambda t, y, args: (-y[0], jnp.zeros(1), jnp.zeros(1)))
    y0 = (jnp.linspace(-1e-2, 1e-2, 14), jnp.zeros(1), jnp.zeros(1))
    h_step = jnp.asarray(4e-3)
    traces = []

    @eqx.filter_jit
    def step(solver, y0):
        traces.append(1)
        return _fake_args_step(solver, y0, term, h_step)

    a, b = (solver_for(cfg, build_model(s), h_step) for s in (his, stiffer))
    assert isinstance(a, Lawson4) and a.linear_part is not None
    np.testing.assert_array_equal(b.linear_part, state_space(build_model(stiffer))[0])
    ya, yb = step(a, y0), step(b, y0)
    assert len(traces) == 1  # one program for both setups
    alone = jax.jit(lambda y: _fake_args_step(b, y, term, h_step))(y0)  # b's own program
    np.testing.assert_array_equal(yb[0], alone[0])
    assert not np.allclose(ya[0], yb[0])


def test_a_lawson_run_of_another_setup_reuses_the_program_and_gets_its_own_numbers():
    his = h.load_setup("bs19-his")
    softer = _other_his(his, 0.7)
    sc = h.ConstantSpeed(duration=0.25)
    from hics_jax.engine import BatchConfig, Executor, prepare

    s1, trace = prepare(his, sc)
    s2, _ = prepare(softer, sc)
    ex = Executor(BatchConfig.for_trace(trace, solver=SolverConfig(method="lawson4")))
    roads = ex.roads(jnp.arange(2))
    compiles = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda e, s, **k: compiles.append(e) if e.endswith("backend_compile_duration") else None)
    first = ex(s1, trace, roads, step=4e-3)
    compiles.clear()
    second = ex(s2, trace, roads, step=4e-3)
    assert compiles == []  # the propagators are data: another setup compiles nothing
    # the softer car's numbers are its own: those of a run of it alone
    alone = h.simulate(softer, sc, 2, solver=SolverConfig(method="lawson4", dt=4e-3),
                       devices=1)
    assert np.all(first.metrics["pitch_rms"] != second.metrics["pitch_rms"])
    np.testing.assert_allclose(second.metrics["pitch_rms"], alone.metrics["pitch_rms"],
                               rtol=1e-12)
