"""Eq. (29): exact form against the paper's branches, smooth form's limit and gradients."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hics_jax import Damper
from hics_jax.models import damper_force, damper_force_exact, damper_force_smooth

E_D = 1.0 - 1.0 / np.sqrt(3.0)  # rebound/compression = 3


def make(law="exact", rate=2000.0, e=E_D, knee=0.2, lam=1.0, r=2.0, eps=0.005):
    f = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
    return Damper(rate=f(rate), asymmetry=f(e), knee=f(knee), progressivity=float(lam),
                  high_speed_ratio=f(r), smoothing=f(eps), law=law)


def paper_eq29(v, c, e, l, lam, r):
    """Eq. (29) branch by branch, with the rebound branches' signs read as odd symmetry."""
    if 0 <= v <= l:
        return c * (1 - e) * v**lam
    if v > l:
        return c * (1 - e) * (l**lam * (1 - 1 / r) + v**lam / r)
    if -l <= v < 0:
        return -c / (1 - e) * (-v) ** lam
    return -c / (1 - e) * (l**lam * (1 - 1 / r) + (-v) ** lam / r)


@pytest.mark.parametrize("lam", [0.5, 1.0, 2.0])
def test_exact_form_matches_paper_branches(lam):
    d = make(lam=lam)
    for v in [-0.9, -0.3, -0.2, -0.05, 0.01, 0.2, 0.25, 1.1]:
        expect = paper_eq29(v, 2000.0, E_D, 0.2, lam, 2.0)
        assert float(damper_force_exact(d, v)) == pytest.approx(expect, rel=1e-12)


def test_rebound_to_compression_ratio_is_three():
    d = make()
    assert float(-damper_force_exact(d, -0.1) / damper_force_exact(d, 0.1)) == pytest.approx(3.0)


def test_linear_law_is_exactly_linear():
    d = make(law="linear", e=0.4, r=3.0, lam=2.0)
    v = jnp.linspace(-1.0, 1.0, 101)
    np.testing.assert_array_equal(np.asarray(damper_force(d, v)), 2000.0 * np.asarray(v))


@pytest.mark.parametrize("lam", [0.0, 1.0, 2.0])
def test_smooth_tends_to_exact_as_eps_to_zero(lam):
    v = jnp.concatenate([jnp.linspace(-1.0, 1.0, 2001), jnp.array([-0.2, 0.0, 0.2])])
    exact = np.asarray(damper_force_exact(make(lam=lam), v))
    errs = []
    for eps in [1e-2, 1e-3, 1e-4, 1e-5]:
        smooth = np.asarray(damper_force_smooth(make(law="smooth", lam=lam, eps=eps), v))
        # Away from v = 0 (the Coulomb jump) the error shrinks with eps everywhere.
        mask = np.abs(np.asarray(v)) > 20 * eps if lam == 0.0 else np.ones(v.shape, bool)
        errs.append(np.max(np.abs(smooth - exact)[mask]))
    assert all(b < a for a, b in itertools.pairwise(errs))
    assert errs[-1] < 1e-3 * 2000.0 * 0.2  # below 0.1% of the knee force


def test_smooth_error_at_default_eps_is_small():
    # Default smoothing 0.005 m/s: worst error is at the knee and at the compression/rebound
    # switch; bounded by a few per cent of the knee force, and documented in docs/models.md.
    d_s, d_e = make(law="smooth"), make()
    v = jnp.linspace(-1.0, 1.0, 40001)
    err = np.abs(np.asarray(damper_force_smooth(d_s, v) - damper_force_exact(d_e, v)))
    knee_force = float(damper_force_exact(d_e, -0.2))
    assert err.max() < 0.03 * abs(knee_force)
    far = np.abs(np.asarray(v) - 0.2) > 0.05
    far &= np.abs(np.asarray(v) + 0.2) > 0.05
    far &= np.abs(np.asarray(v)) > 0.05
    assert err[far].max() < 1e-3 * abs(knee_force)


def _central_fd(f, x, h):
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.parametrize("lam", [0.0, 1.0, 2.0])
@pytest.mark.parametrize("v0", [0.0, 0.2, -0.2, 0.05])
def test_smooth_gradients_finite_and_match_fd(lam, v0):
    d = make(law="smooth", lam=lam)
    f = lambda v: damper_force_smooth(d, v)  # noqa: E731
    g = float(jax.grad(f)(jnp.asarray(v0)))
    assert np.isfinite(g)
    assert g == pytest.approx(float(_central_fd(f, jnp.asarray(v0), 1e-7)), rel=1e-5, abs=1e-6)

    def by_params(p):
        dd = Damper(rate=p[0], asymmetry=p[1], knee=p[2], progressivity=lam,
                    high_speed_ratio=p[3], smoothing=p[4], law="smooth")
        return damper_force_smooth(dd, jnp.asarray(v0))

    p0 = jnp.array([2000.0, E_D, 0.2, 2.0, 0.005])
    grad = np.asarray(jax.grad(by_params)(p0))
    assert np.all(np.isfinite(grad))
    for i in range(5):
        h = 1e-6 * max(1.0, abs(float(p0[i])))
        e = jnp.zeros(5).at[i].set(h)
        fd = float((by_params(p0 + e) - by_params(p0 - e)) / (2 * h))
        assert grad[i] == pytest.approx(fd, rel=1e-4, abs=1e-5)


def test_smooth_coulomb_is_smooth_at_zero():
    d = make(law="smooth", lam=0.0, e=0.0)
    g = float(jax.grad(lambda v: damper_force_smooth(d, v))(0.0))
    # F = C [s(v)/r + (1 - 1/r) s(clip(v))] with s(x) = x/sqrt(x² + ε²), so at 0
    # dF/dv = (C/ε) [1/r + (1 - 1/r) clip'(0)] and clip'(0) = l / sqrt(l² + ε²).
    clip0 = 0.2 / np.sqrt(0.2**2 + 0.005**2)
    assert g == pytest.approx(2000.0 / 0.005 * (0.5 + 0.5 * clip0), rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    v=st.floats(-3, 3),
    e=st.floats(0.0, 0.7),
    lam=st.floats(0.0, 2.0),
    r=st.floats(0.5, 4.0),
    knee=st.floats(0.01, 1.0),
    law=st.sampled_from(["exact", "smooth", "linear"]),
)
def test_damper_is_passive(v, e, lam, r, knee, law):
    """F(v) v >= 0: a damper never puts energy in."""
    d = make(law=law, e=e, lam=lam, r=r, knee=knee)
    assert float(damper_force(d, v)) * v >= 0.0
