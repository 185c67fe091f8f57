"""Strict numerics for every test: float64, strict dtype promotion, no implicit rank promotion."""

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
