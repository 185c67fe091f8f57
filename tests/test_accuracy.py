"""The accuracy-targeted step (engine/_accuracy.py): the pilot's rule and its bad inputs.

The end-to-end check (the default meets 0.1% against a tight reference, and reports an
honest bound) is tests/test_engine.py::test_default_solver_matches_tight_reference.
"""

import numpy as np
import pytest

import hics_jax as h
from hics_jax.engine._accuracy import INTEGRALS, pilot_step


@pytest.mark.parametrize("order", [2.0, 4.0])
def test_pilot_step_meets_the_tolerance_and_is_not_timid(order):
    calls = []

    def fake(hh):  # M(h) = 1 + c h^p, an exact order-p method
        calls.append(hh)
        return {k: np.array([1.0 + 3e3 ** (order / 2) * hh**order]) for k in INTEGRALS}

    tol = 1e-3
    c = pilot_step(fake, 0.01, tol)
    true = 3e3 ** (order / 2) * c.step**order
    assert true <= 0.7 * tol * 1.001 and c.error >= true * 0.999  # within; bound honest
    largest = (0.7 * tol / 3e3 ** (order / 2)) ** (1 / order)
    assert c.step > 0.5 * largest  # at worst one rung below the largest admissible step
    assert len(calls) <= 2 + 7 + 1


def test_pilot_step_refuses_non_finite_rungs():
    # an "unstable" method: NaN above 1 ms, exact below
    def fake(hh):
        return {k: np.array([np.nan if hh > 1e-3 else 1.0]) for k in INTEGRALS}

    c = pilot_step(fake, 8e-3, 1e-3)
    assert c.step <= 1e-3 and c.error == 0.0


def test_pilot_step_gives_up_on_a_diverging_setup():
    def fake(hh):
        return {k: np.array([np.nan]) for k in INTEGRALS}

    c = pilot_step(fake, 8e-3, 1e-3)
    assert c.step is None and c.rule == "pilot failed"


@pytest.mark.parametrize("tol", [0, -1e-3, 1, 1.5, True, float("nan")])
def test_bad_metric_tolerance_refused(tol):
    with pytest.raises(h.InputError, match="metric_tol"):
        h.SolverConfig(metric_tol=tol)


def test_metric_tolerance_of_the_wrong_type_refused():
    # The annotation refuses a string first where the tests' type checker runs; the
    # constructor's own check refuses it everywhere else, naming the key.
    with pytest.raises((h.InputError, TypeError), match="metric_tol"):
        h.SolverConfig(metric_tol="1e-3")


def test_unknown_solver_refused():
    with pytest.raises(h.InputError, match="unknown method"):
        h.SolverConfig(method="rk5")
