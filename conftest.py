"""Strict numerics for every test: float64, strict dtype promotion, no implicit rank promotion.

Also one persistent XLA compilation cache for the whole run, written by the notebook kernels
and every ``hics`` subprocess (they inherit the environment) and read by all: a solve that a
subprocess or a notebook compiled loads from disk in the next one. Equinox's runtime checks are
set to return NaN (which the engine flags per seed) instead of raising through a host callback,
since JAX cannot cache a program holding a callback.
"""

import os
import tempfile
from pathlib import Path

os.environ.setdefault("EQX_ON_ERROR", "nan")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      str(Path(tempfile.gettempdir()) / f"hics-jax-test-cache-{os.getuid()}"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

import jax

# This process only reads the cache; the notebook kernels and ``hics`` subprocesses (short
# lived) write it. A long-lived worker that has compiled hundreds of programs has twice
# crashed (SIGABRT, then SIGSEGV) inside jaxlib's ``executable.serialize()`` while writing an
# entry, which no isolated rerun reproduced; a compile time no program reaches turns the
# writes off here (the threshold gates writes only) and leaves the reads on.
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1e9)
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")

import pytest  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    """Free every compiled program after each test module.

    Each compiled solve holds about 1,800 memory mappings of JIT code, so a worker that runs
    many modules reaches the kernel's ``vm.max_map_count`` (65,530). XLA then aborts or
    segfaults inside a compile: a worker had 32,205 mappings at 85% of the suite. A module's
    tests still share their compiled functions (one xdist group per module).
    """
    yield
    import gc

    jax.clear_caches()
    gc.collect()


@pytest.fixture(scope="session")
def passive():
    import hics_jax

    return hics_jax.load_setup("bs19-passive")


@pytest.fixture(scope="session")
def his():
    import hics_jax

    return hics_jax.load_setup("bs19-his")


# Tests that share compiled functions or expensive module fixtures run on one xdist worker
# (``--dist loadgroup``): one group per module, so a module fixture is built once and its
# compiled solves stay in memory for the module's next test. Each notebook (its own kernel)
# is a group of its own.


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("xdist_group"):
            continue
        group = item.nodeid.split("::", 1)[0]
        if group == "tests/test_notebooks.py" and "[" in item.nodeid:
            stem = item.nodeid.rsplit("[", 1)[1].rstrip("]")
            group = f"notebook {stem}"
        item.add_marker(pytest.mark.xdist_group(group))
