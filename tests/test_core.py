"""The engine's pure core and its driver: jit keys, transformations, solver objects, x64."""

import dataclasses

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import run_python

import hics_jax as h
from hics_jax import _xla as hics_jax_xla
from hics_jax.engine import BatchConfig, solve_batch
from hics_jax.engine import _core as C

# 1 s, 2 seeds of the passive car: the fast tier's one compiled solve, shared with
# tests/test_engine.py and the doctests (see conftest.py).
SHORT = h.ConstantSpeed(duration=1.0)


def test_import_leaves_jax_config_alone_and_float64_is_asked_for():
    code = (
        "import jax, hics_jax as h\n"
        "import hics_jax.engine, hics_jax.laptime, hics_jax.optimize, hics_jax.study\n"
        "from jax._src import xla_bridge\n"
        "print(not xla_bridge._backends)\n"  # no backend started: its options are still open
        "print(jax.config.jax_enable_x64)\n"
        "s = h.load_setup('bs19-passive')\n"
        "try:\n    h.simulate(s, h.ConstantSpeed(duration=0.1), 1)\n"
        "except h.InputError as e:\n    print(e)\n"
    )
    no_backend, x64, message = run_python(code).strip().splitlines()
    assert no_backend == "True" and x64 == "False"
    assert "enable_x64" in message and "float32" in message


def test_library_programs_ask_for_their_cpu_build_unless_the_user_says(monkeypatch):
    # the classic emitters and products on the calling thread; an option the user's
    # XLA_FLAGS sets is left to them, the other still asked for
    choose = hics_jax_xla.compiler_options.__wrapped__  # uncached: it reads XLA_FLAGS again
    monkeypatch.delenv("XLA_FLAGS")
    both = {"xla_cpu_use_fusion_emitters": False, "xla_cpu_multi_thread_eigen": False}
    assert choose() == both
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=true")
    assert choose() == {"xla_cpu_multi_thread_eigen": False}
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true "
                                    "--xla_cpu_use_fusion_emitters=true")
    assert choose() == {}
    # an option this jaxlib refused would be dropped alone, the others kept
    monkeypatch.delenv("XLA_FLAGS")
    monkeypatch.setattr(hics_jax_xla, "_accepted", lambda o: "xla_cpu_multi_thread_eigen" not in o)
    assert choose() == {"xla_cpu_use_fusion_emitters": False}


def test_library_jit_reads_its_options_at_first_use_not_at_import():
    made = []

    def make(fun, **kwargs):
        made.append(kwargs)
        return fun

    lazy = hics_jax_xla._LazyJit(make, lambda x: x + 1, {"static_argnums": ()})
    assert made == []  # nothing built (no backend started) until the first call
    assert lazy(1) == 2 and lazy(2) == 3
    assert made == [{"compiler_options": hics_jax_xla.compiler_options(), "static_argnums": ()}]


def test_a_library_jit_inside_another_program_is_staged_without_options(monkeypatch):
    # A user's process (no XLA_FLAGS) gets the classic-emitter option on every library
    # program; JAX refuses options on a jit inside another, so a library jit called inside
    # one (the optimiser's step holds the constraints' jit) must drop them there. The
    # tests' own XLA_FLAGS hid this: `hics optimize` failed for every user.
    import math

    monkeypatch.setattr(hics_jax_xla, "compiler_options",
                        lambda: {"xla_cpu_use_fusion_emitters": False})
    inner = hics_jax_xla.filter_jit(lambda x: jnp.sin(x) * x)
    x = jnp.asarray(0.3)
    value, slope = math.sin(0.3) * 0.3, math.cos(0.3) * 0.3 + math.sin(0.3)
    assert float(hics_jax_xla.jit(lambda y: inner(y) + 1.0)(x)) == pytest.approx(value + 1.0)
    assert float(hics_jax_xla.jit(jax.grad(inner))(x)) == pytest.approx(slope)
    assert float(jax.jit(jax.jacfwd(inner))(x)) == pytest.approx(slope)
    assert float(inner(x)) == pytest.approx(value)  # and alone, with its options


@pytest.mark.parametrize(("name", "method"), [("bs19-passive", "rk4"), ("bs19-his", "lawson4")])
def test_the_vector_field_is_traced_once_per_program(name, method, monkeypatch):
    # The RK4 stages, the initial state, the contact tracking and the saved outputs each
    # call the car's dynamics: a nested jit traces them once (XLA inlines it, so the
    # program is unchanged; only the trace is cheaper).
    calls = []
    real = C.acceleration

    def counted(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(C, "acceleration", counted)
    setup, trace = C.prepare(h.load_setup(name), SHORT)
    cfg = BatchConfig.for_trace(trace, None, h.SolverConfig(method=method, metric_tol=None))
    seeds = jnp.arange(7)  # a batch no other test traces, so that nothing is cached yet
    jax.jit(lambda s: solve_batch(s, trace, seeds, jnp.asarray(0), cfg)).trace(setup)
    # once, and once more in diffrax's shape probe of the step (an eval_shape of its own);
    # each stage traced it anew before: 9 times for RK4, 13 for Lawson RK4
    assert len(calls) <= 2


def test_driver_checks_compile_one_program_per_model_not_a_hundred():
    # The driver's method choice and stability checks run before any solve. Built op by op,
    # the model and its linearisation cost a fresh process about a hundred one-op programs
    # (3 s); now they are one program per model structure. A fresh process, so that no
    # earlier test has compiled them.
    code = (
        "import jax, hics_jax as h\n"
        "h.enable_x64()\n"
        "from hics_jax.engine._plan import resolve_method\n"
        "n = []\n"
        "jax.monitoring.register_event_duration_secs_listener(\n"
        "    lambda e, s, **k: n.append(e) if e.endswith('backend_compile_duration') else None)\n"
        "m = [resolve_method(h.load_setup(x), h.SolverConfig()).name\n"
        "     for x in ('bs19-passive', 'bs19-his', 'bs19-passive-linear')]\n"
        "print(m, len(n))\n"
    )
    methods, _, count = run_python(code).strip().rpartition(" ")
    assert methods == "['rk4', 'lawson4', 'linear-rk4']"
    assert int(count) <= 6, count  # the three models' programs, and a few conversions


def test_the_driver_stability_bound_is_the_models():
    from hics_jax.engine._stability import setup_stability_bound, stability_bound
    from hics_jax.models import build_model

    for name in ("bs19-passive", "bs19-his"):
        s = h.load_setup(name)
        for cfg in (h.SolverConfig(method="rk4"), h.SolverConfig(method="heun")):
            # one compiled program against the op-by-op one: reassociation only
            np.testing.assert_allclose(setup_stability_bound(s, cfg),
                                       float(stability_bound(build_model(s), cfg)), rtol=1e-13)


_TRACES: list[str] = []  # traces of the engine's chunk solve (engine/_executor.py)


def _on_trace(event, seconds, fun_name="", **_):
    if event == "/jax/core/compile/jaxpr_trace_duration" and fun_name == "solve_chunk":
        _TRACES.append(fun_name)


jax.monitoring.register_event_duration_secs_listener(_on_trace)


def test_renamed_setup_does_not_recompile(passive):
    jax.clear_caches()  # JAX keeps the engine's programs: start from none
    _TRACES.clear()
    first = h.simulate(passive, SHORT, 2, devices=1)
    # the run's 2 seeds are padded to the step pilot's batch of 4: one trace serves both
    assert len(_TRACES) == 1
    renamed = dataclasses.replace(
        passive, name="my-variant", vehicle=dataclasses.replace(passive.vehicle, name="car2")
    )
    second = h.simulate(renamed, SHORT, 2, devices=1)
    assert second.setup_name == "my-variant"
    assert len(_TRACES) == 1  # the trace served both names
    np.testing.assert_array_equal(first.metrics["pitch_rms"], second.metrics["pitch_rms"])
    # Another road class is another road, not another solve: the roads are its input.
    rough = h.simulate(passive, SHORT, 2, devices=1, road=h.RoadSpec(iso_class="C"))
    assert len(_TRACES) == 1
    assert np.all(rough.metrics["pitch_rms"] > first.metrics["pitch_rms"])
    # A step the user fixes is a run-time argument too: a convergence check over steps
    # compiles nothing more.
    fixed = [h.simulate(passive, SHORT, 2, devices=1, solver=h.SolverConfig(method="rk4", dt=dt))
             for dt in (4e-3, 2e-3)]
    assert len(_TRACES) == 1
    assert [r.step["rule"] for r in fixed] == ["fixed", "fixed"]
    assert [r.step["step"] for r in fixed] == [4e-3, 2e-3]
    assert np.all(fixed[0].metrics["pitch_rms"] != fixed[1].metrics["pitch_rms"])
    # Parameters are data: another speed, another duration (the road table and the trace
    # padded to one shape, the duration an argument) and another stiffness reuse the one
    # program, and each gives its own numbers.
    stiffer = dataclasses.replace(passive, suspension=dataclasses.replace(
        passive.suspension, k_f=1.3 * passive.suspension.k_f))
    others = [h.simulate(passive, h.ConstantSpeed(speed=20.0, duration=1.0), 2, devices=1),
              h.simulate(passive, h.ConstantSpeed(speed=25.0, duration=0.8), 2, devices=1),
              h.simulate(stiffer, SHORT, 2, devices=1)]
    assert len(_TRACES) == 1
    for r in others:
        assert r.ok.all() and np.all(r.metrics["pitch_rms"] != first.metrics["pitch_rms"])
    assert others[1].step["step"] is not None and others[1].scenario["duration_s"] == 0.8


@pytest.mark.slow
def test_solve_batch_is_pure_under_jit_vmap_and_grad(passive):
    trace = SHORT.trace()
    # the a-priori step on both sides: the core under a trace has no values for a pilot
    solver = h.SolverConfig(metric_tol=None)
    cfg = BatchConfig.for_trace(trace, None, solver)
    ms = jnp.asarray(0)
    direct = h.simulate(passive, SHORT, 2, devices=1, solver=solver)  # the driver's chunk

    @jax.jit
    def bounce(kf):  # the core over a traced stiffness: no Python-side value needed
        s = dataclasses.replace(passive, suspension=dataclasses.replace(passive.suspension,
                                                                        k_f=kf))
        return solve_batch(s, trace, jnp.arange(2), ms, cfg).metrics["bounce_rms"]

    k0 = jnp.asarray(passive.suspension.k_f)
    np.testing.assert_allclose(bounce(k0), direct.metrics["bounce_rms"], rtol=1e-12)
    both = jax.vmap(bounce)(jnp.stack([k0, 1.3 * k0]))  # each variant equals its own solve
    np.testing.assert_allclose(both[0], direct.metrics["bounce_rms"], rtol=1e-12)
    np.testing.assert_allclose(both[1], bounce(1.3 * k0), rtol=1e-12)
    assert float(both[1, 0]) != float(both[0, 0])

    g = jax.grad(lambda kf: jnp.mean(bounce(kf)))(k0)
    eps = 1e-4 * k0
    fd = (jnp.mean(bounce(k0 + eps)) - jnp.mean(bounce(k0 - eps))) / (2 * eps)
    assert float(g) == pytest.approx(float(fd), rel=1e-4)


@pytest.mark.slow
def test_solver_config_takes_diffrax_objects(passive):
    named = h.simulate(passive, SHORT, 2, solver=h.SolverConfig(method="tsit5", rtol=1e-9,
                                                               atol=1e-11))
    obj = h.SolverConfig(method=diffrax.Tsit5(),
                         controller=diffrax.PIDController(rtol=1e-9, atol=1e-11))
    own = h.simulate(passive, SHORT, 2, solver=obj)
    assert own.solver == "Tsit5"
    np.testing.assert_allclose(own.metrics["bounce_rms"], named.metrics["bounce_rms"],
                               rtol=1e-6)
    fixed = h.SolverConfig(method=diffrax.Heun(), dt=2e-4,
                           adjoint=diffrax.RecursiveCheckpointAdjoint())
    res = h.simulate(passive, SHORT, 2, solver=fixed)
    np.testing.assert_allclose(res.metrics["bounce_rms"], named.metrics["bounce_rms"],
                               rtol=1e-3)
    with pytest.raises(h.InputError, match="dt"):
        h.SolverConfig(method=diffrax.Heun())
    with pytest.raises(h.InputError, match="controller"):
        h.SolverConfig(controller="pid")


@pytest.mark.slow
def test_grad_through_a_lap_matches_finite_differences(passive, tmp_path):
    track = tmp_path / "short.toml"
    track.write_text('name = "short"\nstart = "flying"\n'
                     '[[segment]]\ntype = "straight"\nlength = "6 m"\n'
                     '[[segment]]\ntype = "arc"\nradius = "12 m"\nlength = "10 m"\n'
                     'direction = "left"\n')
    lap = h.Lap(track=str(track))

    def roll(setup):
        # the step pinned: a traced setup has no values for the step pilot to run on
        solver = h.SolverConfig(method="rk4", dt=2e-3)
        return jnp.mean(h.simulate(setup, lap, 2, solver=solver).metrics["roll_rms"])

    g = jax.grad(roll)(passive)  # raised ConcretizationTypeError in the lap simulator before
    assert np.isfinite(float(g.vehicle.m))  # the lap itself is held fixed under grad
    arb = float(passive.suspension.arb_f)
    eps = 1e-4 * arb

    def at(x):
        s = dataclasses.replace(passive, suspension=dataclasses.replace(
            passive.suspension, arb_f=np.float64(x)))
        return float(roll(s))

    fd = (at(arb + eps) - at(arb - eps)) / (2 * eps)
    assert float(g.suspension.arb_f) == pytest.approx(fd, rel=1e-4)
    assert fd < 0  # a stiffer front bar rolls less


def test_cli_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    from hics_jax.cli._app import cache_dir

    monkeypatch.setenv("HICS_CACHE_DIR", str(tmp_path))
    assert cache_dir() == str(tmp_path)
    monkeypatch.setenv("HICS_CACHE_DIR", "off")
    assert cache_dir() is None
    monkeypatch.delenv("HICS_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == str(tmp_path / "xdg" / "hics_jax" / "xla")


def test_the_cli_keeps_its_steps_with_its_compiled_solves(monkeypatch, tmp_path):
    # HICS_CACHE_DIR holds all of a run's caches (two benchmark runs with folders of their
    # own never share a step); the default keeps steps.json beside ~/.cache/hics_jax/xla
    from hics_jax.cli._app import _step_cache

    monkeypatch.setenv("HICS_CACHE_DIR", str(tmp_path / "run"))
    assert _step_cache().path == tmp_path / "run" / "steps.json"
    monkeypatch.setenv("HICS_CACHE_DIR", "off")
    assert _step_cache().path is None
    monkeypatch.delenv("HICS_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert _step_cache().path == tmp_path / "xdg" / "hics_jax" / "steps.json"


def test_the_step_store_holds_a_study_and_drops_its_oldest_half(tmp_path, monkeypatch):
    from hics_jax.engine import StepCache, StepChoice
    from hics_jax.engine import _step_cache as SC

    monkeypatch.setattr(SC, "FILE_ENTRIES", 8)
    store = tmp_path / "steps.json"
    writer = StepCache(store)
    for i in range(8):
        writer.put((f"setup{i}", "config", 0), StepChoice(1e-3 * (i + 1), 1e-4, "pilot", 1e-3))
    reader = StepCache(store)  # another process
    assert [reader.get((f"setup{i}", "config", 0)).step for i in (0, 7)] == [1e-3, 8e-3]
    writer.put(("setup8", "config", 0), StepChoice(9e-3, 1e-4, "pilot", 1e-3))
    fresh = StepCache(store)
    kept = [i for i in range(9) if fresh.get((f"setup{i}", "config", 0)) is not None]
    assert kept == [4, 5, 6, 7, 8]  # the newest, not nothing (a study's first half)
    # a write by another process is seen by a cache that read the file before
    other = StepCache(store)
    other.put(("late", "config", 0), StepChoice(5e-4, 1e-4, "pilot", 1e-3))
    assert fresh.get(("late", "config", 0)).step == 5e-4


@pytest.mark.slow
def test_a_stored_step_spares_another_process_the_pilot(passive, tmp_path, monkeypatch):
    """The CLI keeps the pilot's choices on disk: a second process (here: a fresh cache on
    the same file) takes the same step without a pilot, and the same numbers."""
    from hics_jax.engine import StepCache
    from hics_jax.engine import _accuracy as A

    store = tmp_path / "steps.json"
    first = h.simulate(passive, SHORT, 2, devices=1, step_cache=StepCache(store))
    assert first.step["rule"] == "pilot"
    assert store.is_file()

    def no_pilot(*args, **kwargs):
        raise AssertionError("the pilot ran again")

    monkeypatch.setattr(A, "pilot_step", no_pilot)
    again = h.simulate(passive, SHORT, 2, devices=1, step_cache=StepCache(store))
    assert again.step == first.step
    np.testing.assert_array_equal(again.metrics["pitch_rms"], first.metrics["pitch_rms"])
    # time histories do not change the dynamics: the same step, no pilot of their own
    assert h.simulate(passive, SHORT, 2, devices=1, n_save=11,
                      step_cache=StepCache(store)).step == first.step
    # a damaged store is no store: the pilot measures again
    store.write_text("{not json")
    monkeypatch.undo()
    assert h.simulate(passive, SHORT, 2, devices=1,
                      step_cache=StepCache(store)).step == first.step


def test_the_step_store_is_keyed_by_the_sources_content_not_their_times(tmp_path):
    import os

    from hics_jax.engine._step_cache import source_fingerprint

    (tmp_path / "a.py").write_text("x = 1\n")
    before = source_fingerprint(tmp_path)
    os.utime(tmp_path / "a.py", (1, 1))  # a checkout, a copy: new times, the same code
    assert source_fingerprint(tmp_path) == before
    (tmp_path / "a.py").write_text("x = 2\n")  # an edit
    assert source_fingerprint(tmp_path) != before
