"""Strict numerics for every test: float64, strict dtype promotion, no implicit rank promotion.

Also one persistent XLA compilation cache for the whole run, shared by this process, the
notebook kernels and every ``hics`` subprocess (they inherit the environment): the same solve
compiled by two tests, or by a test and a notebook, compiles once. Equinox's runtime checks are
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

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def passive():
    import hics_jax

    return hics_jax.load_setup("bs19-passive")


@pytest.fixture(scope="session")
def his():
    import hics_jax

    return hics_jax.load_setup("bs19-his")
