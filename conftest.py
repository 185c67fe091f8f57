"""Strict numerics for every test: float64, strict dtype promotion, no implicit rank promotion.

Also one persistent XLA compilation cache for the whole run, written and read by the test
workers, the notebook kernels and every ``hics`` subprocess (they inherit the environment): a
solve that one process compiled loads from disk in the next. Equinox's runtime checks are
set to return NaN (which the engine flags per seed) instead of raising through a host callback,
since JAX cannot cache a program holding a callback.
"""

import functools
import os
import tempfile
from pathlib import Path

os.environ.setdefault("EQX_ON_ERROR", "nan")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      str(Path(tempfile.gettempdir()) / f"hics-jax-test-cache-{os.getuid()}"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
# The ``hics`` command's own cache (the pilot's step choices, beside its compiled solves):
# the run's, next to the XLA cache, never the user's ~/.cache. Its XLA cache stays the one
# above, which the command does not override.
os.environ.setdefault("HICS_CACHE_DIR", os.environ["JAX_COMPILATION_CACHE_DIR"] + "-hics/xla")
# The benchmarks' Numba peer (benchmarks/_problem.py), compiled in a test and again in the
# smoke run's subprocess: cached on disk beside the XLA cache, it is built once per run.
os.environ.setdefault("HICS_NUMBA_CACHE", "1")
os.environ.setdefault("NUMBA_CACHE_DIR", os.environ["JAX_COMPILATION_CACHE_DIR"] + "-numba")
# ... and called, not inlined, in its RK4 loop: the same arithmetic, compiled in 5 s, not 27.
os.environ.setdefault("HICS_NUMBA_INLINE", "never")
# The tests' programs are small and run briefly, so building them is most of their time: XLA's
# cheaper build (no LLVM -O2) takes a quarter less. Metrics agree with the default build to
# rounding (1e-12 relative); every process of the run builds alike, so bitwise checks hold.
os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")
# XLA's classic CPU emitters, which the library asks for in its own programs
# (hics_jax/_xla.py): the tests' own jits and every subprocess build the same way. They halve
# the build time of a solve against the newer emitters.
# And, as the library asks too, matrix products on the calling thread, not Eigen's pool.
for _flag in ("xla_cpu_use_fusion_emitters", "xla_cpu_multi_thread_eigen"):
    if _flag not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" --{_flag}=false").strip()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")

import pytest  # noqa: E402

# Below this fraction of the kernel's vm.max_map_count a worker keeps its compiled programs
# across modules (the library's own driver frees them past half the limit).
KEEP_BELOW = 0.45


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    """Free every compiled program after a test module once the process holds many mappings.

    Each compiled solve holds about 1,800 memory mappings of JIT code, so a worker that runs
    many modules reaches the kernel's ``vm.max_map_count`` (65,530). XLA then aborts or
    segfaults inside a compile: a worker had 32,205 mappings at 85% of the suite. Below
    :data:`KEEP_BELOW` of the limit the programs are kept, so the next module reuses what an
    earlier one compiled.
    """
    yield
    from hics_jax.engine._mappings import release_if_crowded

    release_if_crowded(KEEP_BELOW)


@pytest.fixture(scope="session", autouse=True)
def _one_step_cache():
    """One step cache for a worker's tests that pass none, as a study or the CLI keeps one
    for its runs: a test that runs a case another test ran takes its step without a pilot.
    (Outside such a block each run pilots for itself; the tests of that rule run in a fresh
    ``contextvars`` context.)"""
    from hics_jax.engine import StepCache

    with StepCache():
        yield


# ``HICS_TEST_COMPILE_NAMES=<prefix>``: each worker appends the name of every program XLA
# builds (a persistent-cache hit included) to ``<prefix>.<worker>.txt``, one a line with its
# seconds and the test that asked for it (the test is empty in a subprocess), so that the
# suite's distinct compiled solves can be counted (``grep -c solve_chunk``) and attributed.
_COMPILE_NAMES = os.environ.get("HICS_TEST_COMPILE_NAMES")
if _COMPILE_NAMES:

    def _on_compile(event: str, seconds: float, fun_name: str = "", **_kwargs) -> None:
        if event == "/jax/core/compile/backend_compile_duration":
            worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
            test = os.environ.get("PYTEST_CURRENT_TEST", "").rsplit(" ", 1)[0]
            with open(f"{_COMPILE_NAMES}.{worker}.txt", "a") as fh:
                fh.write(f"{fun_name}\t{seconds:.3f}\t{test}\n")

    jax.monitoring.register_event_duration_secs_listener(_on_compile)


# ``HICS_TEST_COMPILE_LOG=<prefix>``: each worker writes, per test, the seconds JAX spent
# tracing, lowering and compiling (a persistent-cache hit counts as a compile), so that the
# suite's time can be split into compile and run. Off by default.
_COMPILE_LOG = os.environ.get("HICS_TEST_COMPILE_LOG")
if _COMPILE_LOG:
    import json
    import time

    _compile_seconds: dict[str, float] = {}

    def _on_duration(event: str, seconds: float, **_kwargs) -> None:
        key = event.rsplit("/", 1)[-1]
        _compile_seconds[key] = _compile_seconds.get(key, 0.0) + seconds

    jax.monitoring.register_event_duration_secs_listener(_on_duration)

    # The step pilot's solves too (their run time, which the compile events do not show).
    import hics_jax.engine._accuracy as _accuracy

    _pilot_step = _accuracy.pilot_step

    @functools.wraps(_pilot_step)  # its doctest is still collected
    def _timed_pilot_step(*args, **kwargs):
        start = time.perf_counter()
        try:
            return _pilot_step(*args, **kwargs)
        finally:
            _on_duration("pilot_step", time.perf_counter() - start)

    _accuracy.pilot_step = _timed_pilot_step

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        _compile_seconds.clear()
        start = time.perf_counter()
        yield
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        with open(f"{_COMPILE_LOG}.{worker}.jsonl", "a") as fh:
            fh.write(json.dumps({"test": item.nodeid, "wall": time.perf_counter() - start,
                                 **_compile_seconds}) + "\n")


@pytest.fixture(scope="session")
def passive():
    import hics_jax

    return hics_jax.load_setup("bs19-passive")


@pytest.fixture(scope="session")
def his():
    import hics_jax

    return hics_jax.load_setup("bs19-his")


# Doctests that compile a solve, an optimisation or a lap of their own: the slow tier, with
# the tests marked ``slow`` (docs/testing.md describes the two tiers).
SLOW_DOCTESTS = frozenset({
    "hics_jax.engine._lawson.Lawson4",
    "hics_jax.engine._linear_rk4.LinearRK4",
    "hics_jax.engine._core.solve_batch",
    "hics_jax.engine._executor.Executor",
    "hics_jax.engine._roads.make_roads",
    "hics_jax.engine._simulate.simulate",
    "hics_jax.engine._simulate.simulate_setups",
    "hics_jax.engine._spec.RoadSpec",
    "hics_jax.inputs._classify.plot_classification",
    "hics_jax.inputs._plots.plot_lap",
    "hics_jax.laptime._lapsim.build_mesh",
    "hics_jax.laptime._lapsim.run_lap",
    "hics_jax.optimize._objective.evaluate_terms",
    "hics_jax.optimize._objective.terms_from_metrics",
    "hics_jax.optimize._train.OptimizeResult",
    "hics_jax.optimize._train.optimize",
    "hics_jax.optimize._train.random_search",
    "hics_jax.response._transient.event_response",
    "hics_jax.response._transient.plot_event_response",
    "hics_jax.study._compare.compare_setups",
    "hics_jax.study._targets.derived_toml",
    "hics_jax.study._targets.his_matched",
    "hics_jax.sweep._run.assemble",
    "hics_jax.sweep._run.run_sweep",
})


# Tests that share compiled functions or expensive module fixtures run on one xdist worker
# (``--dist loadgroup``): one group per module, so a module fixture is built once and its
# compiled solves stay in memory for the module's next test. Each notebook (its own kernel)
# is a group of its own. Modules whose fast tests run the same compiled solve share a
# worker, so it is built once.
SHARED_GROUPS = {"tests/test_core.py": "tests/test_engine.py"}


# The heaviest groups, longest first, as measured in a whole run (their workers' seconds,
# HICS_TEST_COMPILE_LOG): they are handed out first and the many short groups fill in after
# them, so that both workers finish together (longest-processing-time-first scheduling).
# xdist's own order, by the number of tests in a group, had left one worker 50 s of tail.
HEAVY_GROUPS_FIRST = (
    "tests/test_engine.py", "benchmarks/test_smoke.py", "laptime-axle-gradient",
    "tests/test_laptime.py", "tests/test_laptime_axle.py", "tests/test_study.py",
    "tests/test_sweep.py", "tests/test_optimize.py", "notebook 03_setup_optimisation",
    "tests/test_solver.py", "notebook 02_seed_sweeps", "tests/test_sensitivity.py",
    "tests/test_models.py", "tests/test_linear_rk4.py", "tests/test_targets.py",
    "notebook 05_laptime", "tests/test_fuzz.py",
)


def pytest_configure(config):
    # the order below, not xdist's by group size
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def _group_of(item) -> str:
    return item.get_closest_marker("xdist_group").args[0]


def pytest_collection_modifyitems(config, items):
    _mark_slow_and_group(items)
    rank = {g: k for k, g in enumerate(HEAVY_GROUPS_FIRST)}
    items.sort(key=lambda item: rank.get(_group_of(item), len(rank)))  # stable


def _mark_slow_and_group(items):
    for item in items:
        if item.nodeid.rsplit("::", 1)[-1] in SLOW_DOCTESTS:
            item.add_marker(pytest.mark.slow)
        if item.get_closest_marker("xdist_group"):
            continue
        group = item.nodeid.split("::", 1)[0]
        group = SHARED_GROUPS.get(group, group)
        if group == "tests/test_notebooks.py" and "[" in item.nodeid:
            stem = item.nodeid.rsplit("[", 1)[1].rstrip("]")
            group = f"notebook {stem}"
        item.add_marker(pytest.mark.xdist_group(group))
