"""The accuracy-targeted step (engine/_accuracy.py): the pilot's rule, the per-seed check
of the seeds the pilot does not speak for, and their bad inputs.

The end-to-end check (the default meets 0.1% against a tight reference, and reports an
honest bound) is tests/test_engine.py::test_default_solver_matches_tight_reference.
"""

import numpy as np
import pytest

import hics_jax as h
from hics_jax.engine._accuracy import (
    INTEGRALS,
    SAFETY,
    check_seeds,
    coarser_check,
    pilot_step,
    seed_ladder,
)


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


def _seeds_of(c, order=2.0, noise=None):
    """A fake per-seed solve: seed i has M_i(h) = 1 + c_i h^p (plus a step-dependent kick
    ``noise(i, h)`` that no step resolves, for a seed that never converges)."""
    calls = []

    def solve(rows, hh):
        calls.append((tuple(int(r) for r in rows), hh))
        m = 1.0 + c[rows] * hh**order
        if noise is not None:
            m = m + np.array([noise(int(r), hh) for r in rows])
        return {k: m for k in INTEGRALS}

    return solve, calls


@pytest.mark.parametrize("order", [2.0, 4.0])
def test_a_checked_seed_is_refined_until_its_own_error_holds(order):
    # Seed 0 is like the pilot's; seeds 1 and 2 have 30 and 300 times its error constant,
    # as a seed with far longer flights can (the HIS lap's seed 4: 5% at the pilot's step).
    h0, tol = 4e-3, 1e-3
    c = np.array([0.1, 15.0, 150.0]) * (0.3 * tol / h0**order)
    solve, calls = _seeds_of(c, order)
    out = check_seeds(solve, solve(np.arange(3), h0), h0, 2 * h0, tol)
    true = c * out.step**order  # each seed's true error at the step it keeps
    assert out.converged.all() and (true <= SAFETY * tol).all()
    assert out.step[0] == h0 and out.step[1] < h0 and out.step[2] < out.step[1]
    # The estimate is honest (it assumes order 2: at order 4 it is 5 times the truth; the
    # 1% is the relative differences' denominators) and not timid by more than the rungs
    # that overestimate costs (one at order 2, two at order 4).
    assert (out.error >= 0.99 * true).all()
    rungs = 2.0 if order == 2.0 else 4.0
    assert (c * (rungs * out.step) ** order > SAFETY * tol)[1:].all()
    # the run's solve is not repeated, the coarser check is one solve of all three, and
    # each finer rung solves only the seeds still missing
    sizes = [len(r) for r, _ in calls[1:]]
    assert sizes[0] == 3 and sizes[1] == 2 and sizes == sorted(sizes, reverse=True)
    assert sizes.count(1) == round(np.log2(out.step[1] / out.step[2]))


def test_a_seed_that_never_converges_keeps_its_finest_solve_and_says_so():
    h0, tol = 4e-3, 1e-3
    c = np.array([1.0, 1.0])
    kick = lambda i, hh: 0.01 * i * (1 if round(np.log2(h0 / hh)) % 2 else -1)  # noqa: E731
    solve, _ = _seeds_of(c, noise=kick)
    out = check_seeds(solve, solve(np.arange(2), h0), h0, 2 * h0, tol,
                      finer=(h0 / 2, h0 / 4, h0 / 8))
    assert out.converged.tolist() == [True, False]
    assert out.step.tolist() == [h0, h0 / 8] and out.error[1] > tol


def test_a_seed_check_without_a_coarser_step_starts_finer():
    # Near the pilot's first rung no coarser step is safe: h/1.5 is solved (1.5 solves at h
    # for every checked seed, not 2) and, where it holds against h, kept; the rest halve on.
    h0, tol = 3e-3, 1e-3
    c = np.array([1.0, 200.0])
    solve, calls = _seeds_of(c)
    finer = seed_ladder(h0, False, 6.0)
    assert finer == (2e-3, 1e-3, 5e-4, 2.5e-4)
    out = check_seeds(solve, solve(np.arange(2), h0), h0, None, tol, finer)
    assert calls[1] == ((0, 1), 2e-3) and out.converged.all()
    assert out.step.tolist()[0] == 2e-3 and out.step[1] < 2e-3
    assert (c * out.step**2 <= SAFETY * tol).all() and (out.error >= 0.99 * c * out.step**2).all()


def test_the_coarser_check_stays_two_rungs_below_the_pilots_first():
    # 2h at most half the first rung: the HIS lap (0.4534 ms under 8 ms) checks at 2h, and
    # so does a step of exactly a quarter of it; the paper case's 4 and 4.89 ms go finer
    assert coarser_check(0.4534e-3, 8e-3, 19.62) == pytest.approx(0.9068e-3, rel=1e-3)
    assert coarser_check(2e-3, 8e-3, 24.0) == 4e-3
    assert coarser_check(4e-3, 8e-3, 24.0) is None
    assert coarser_check(4.89e-3, 8e-3, 24.0) is None
    # a run of one step has no coarser whole step: it goes finer too
    assert coarser_check(1.0, 8.0, 1.0) is None


def test_unconverged_seeds_are_warned_about():
    from hics_jax.engine._results import Results
    from hics_jax.engine._simulate import _warn_unconverged_seeds

    def res(n):
        return Results("bs19-his", "his", {}, np.arange(5), 0, {}, np.zeros(5),
                       step={"step": 4e-3, "tolerance": 1e-3, "seeds_unconverged": n})

    with pytest.warns(RuntimeWarning, match="2 of 5 seeds did not hold the metric tolerance"):
        _warn_unconverged_seeds(res(2))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _warn_unconverged_seeds(res(0))


def test_a_failed_refinement_never_replaces_a_finite_solve():
    h0, tol = 4e-3, 1e-3
    c = np.array([300.0])

    def solve(rows, hh):
        return {k: (np.full(len(rows), np.nan) if hh < h0 else 1.0 + c[rows] * hh**2)
                for k in INTEGRALS}

    out = check_seeds(solve, solve(np.arange(1), h0), h0, 2 * h0, tol)
    assert out.step.tolist() == [h0] and not out.converged[0]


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
