"""The engine: accuracy against a tight reference, reproducibility, dtypes, failures, grads."""

import dataclasses
import json
import os
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import run_python, xla_flags_with_devices

import hics_jax as h
from hics_jax.cli import main
from hics_jax.engine import CONTACT_METRICS, METRICS

SHORT = h.ConstantSpeed(duration=2.0)
REFERENCE = h.SolverConfig(method="dopri8", rtol=1e-11, atol=1e-13, dt=1e-4,
                           max_steps_per_second=400_000)


LAWSON = h.SolverConfig(method="lawson4", dt=4e-3)
# 1 s of the passive car on up to 4 seeds: the fast tier's one compiled solve, shared with
# tests/test_core.py and the doctests.
ONE_SECOND = h.ConstantSpeed(duration=1.0)


def stack(res, keys=METRICS):
    return np.stack([np.asarray(res.metrics[k]) for k in keys])


INTEGRALS = tuple(k for k in METRICS if k not in CONTACT_METRICS)  # the *_rms, *_std


def check_contact_metrics(got, want):
    """The contact metrics are kept on each run's own step grid (docs/models.md §9.7), so
    two solvers agree on them to the grid's resolution, not to the integrals' 0.1%. The
    bars were set at a 2 ms grid; an extremum sampled on a grid of step h misses the true
    one by O(h²), and a time above a margin by O(h), so they scale with the run's step."""
    step = (got.step or {}).get("step") or 2e-3
    r = max(1.0, step / 2e-3)
    for k in CONTACT_METRICS:
        a, b = np.asarray(got.metrics[k], float), np.asarray(want.metrics[k], float)
        tol = {"contact": 2e-3 * r, "bump_st": 2e-3 * r, "tyre_lo": 6.0 * r * r,
               "travel_": 1e-4 * r * r}[k[:7]]
        np.testing.assert_allclose(a, b, rtol=0, atol=tol, err_msg=k)


@pytest.fixture(scope="module")
def default_setups(passive, his):
    return {"passive": passive, "his": his,
            "passive-linear": h.load_setup("bs19-passive-linear")}


@pytest.fixture(scope="module")
def default_runs(default_setups):
    return {m: h.simulate(s, SHORT, 3) for m, s in default_setups.items()}


DEFAULT_METHOD = {"passive": "rk4", "his": "lawson4", "passive-linear": "linear-rk4"}


@pytest.mark.parametrize("model", ["passive", "his", "passive-linear"])
@pytest.mark.slow
def test_default_solver_matches_tight_reference(model, default_runs, default_setups):
    ref = h.simulate(default_setups[model], SHORT, 3, solver=REFERENCE)
    err = np.abs(stack(default_runs[model], INTEGRALS) / stack(ref, INTEGRALS) - 1)
    check_contact_metrics(default_runs[model], ref)
    assert err.max() < 1e-3, f"worst metric error {err.max():.2e} (bar: 0.1%, docs/solver.md)"
    assert default_runs[model].ok.all()
    # The step was measured for the setup (a pilot on these very seeds), and its recorded
    # error bound is honest: the true worst error is within it.
    step = default_runs[model].step
    assert step["rule"] == "pilot" and step["tolerance"] == 1e-3
    assert err.max() <= step["error"] * 1.2 + 1e-9 and step["error"] <= 0.7e-3
    # All above the old fixed 2 ms cap; the HIS on Lawson RK4, which its stiffness (RK4
    # stable below 0.8 ms) does not hold back; the exactly linear car on RK4 in propagator
    # form.
    assert step["step"] > 2e-3
    assert default_runs[model].solver == DEFAULT_METHOD[model]
    # seeds 0-2 are the pilot's own: none is checked again; a smooth car never is
    assert step["seeds_checked"] == 0 and step["seeds_unconverged"] == 0


def test_checked_seeds_past_the_whole_chunks_are_padded_to_the_runs_chunk(monkeypatch):
    # The per-seed check's rest past a run's whole chunks is solved as one more chunk (the
    # run's compiled program) while padding costs less than a compile, in a run of many
    # chunks too; where padding would cost more, in a multiple of an eighth of a chunk. (The
    # 20-seed study's chunks of 4 had compiled a program for each rest of 1-3 seeds.)
    from hics_jax.engine import BatchConfig
    from hics_jax.engine import _seed_check as C
    from hics_jax.engine._core import BatchSolution
    from hics_jax.engine._executor import Job
    from hics_jax.engine._plan import RunLayout

    widths = []

    def fake_run_chunks(jobs, seeds, master_seed, n_dev, chunk, *args, **kwargs):
        widths.append((len(seeds), chunk))
        n = len(seeds)
        return [BatchSolution({"x": jnp.asarray(seeds, float)}, jnp.zeros(n, jnp.int32),
                              jnp.zeros(n, jnp.int32), None)]

    monkeypatch.setattr(C, "run_chunks", fake_run_chunks)
    cfg = BatchConfig.for_trace(h.ConstantSpeed(duration=20.0).trace())
    job = Job(None, None, cfg, 4.5e-4)  # 44k steps
    small = RunLayout(np.arange(20), 0, 1, 4, None, False, False)
    seeds = np.array([0, 2, 3, 5, 7, 11, 13])
    out = C._solve_seeds(job, seeds, small)
    assert widths == [(4, 4), (3, 4)]  # the rest of 3 on the run's chunk of 4
    np.testing.assert_array_equal(out.metrics["x"], seeds)
    widths.clear()
    big = RunLayout(np.arange(8192), 0, 1, 4096, None, False, False)
    C._solve_seeds(job._replace(step=20.0 / 9000), np.arange(344), big)
    assert widths == [(344, 512)]  # 3,752 padded seeds x 9,000 steps: a compile is cheaper


@pytest.mark.slow
def test_seeds_the_pilot_does_not_speak_for_are_checked_one_by_one(his):
    # Seeds 5 and 6 of the HIS's 2 s run spend longer with a wheel lifted than any of the
    # pilot's seeds 0-3: each is solved again at a finer step (2.667 ms: the run's 4 ms is
    # within a factor 2 of the pilot's first rung, 8 ms), holds there, and keeps that solve.
    res = h.simulate(his, SHORT, np.array([0, 5, 6]))
    step = res.step
    assert step["rule"] == "pilot" and step["step"] == 4e-3
    assert (step["seeds_checked"], step["seeds_refined"], step["seeds_unconverged"]) == (2, 2, 0)
    assert np.asarray(res.num_steps).tolist() == [500, 750, 750]
    ref = h.simulate(his, SHORT, np.array([0, 5, 6]), solver=REFERENCE)
    err = np.abs(stack(res, INTEGRALS) / stack(ref, INTEGRALS) - 1)
    assert err.max() < 1e-3, f"worst metric error {err.max():.2e}"
    # a seed's numbers are its own, whichever seeds run beside it
    alone = h.simulate(his, SHORT, np.array([6]))
    assert alone.step["seeds_checked"] == 1
    np.testing.assert_allclose(stack(alone, INTEGRALS)[:, 0], stack(res, INTEGRALS)[:, 2],
                               rtol=1e-12, atol=0)


@pytest.mark.slow
def test_a_coarse_seed_check_takes_every_seed_on_a_kink(passive):
    # On a class E road the passive car's step (1.57 ms, 2 s) is a quarter of the pilot's
    # first rung or less, so a seed check compares with twice the step, at half a solve a
    # seed: every seed whose wheels lift is then checked, seeds 4-6 too, which lift for
    # less of the run than the pilot's most exposed seed (the exposure sorts seeds only
    # roughly), while the pilot's own seeds 0-3 never are.
    from hics_jax.engine._accuracy import seed_exposure

    road = h.RoadSpec(iso_class="E")
    res = h.simulate(passive, SHORT, 8, road=road)
    exposure = seed_exposure({k: np.asarray(v) for k, v in res.metrics.items()}, True, False)
    step = res.step
    assert step["rule"] == "pilot" and step["step"] < 2e-3
    assert (exposure[4:] > 0).all() and (exposure[4:7] < step["exposure"]).all()
    assert step["seeds_checked"] == 4 and step["seeds_unconverged"] == 0
    # (the check's estimate against a tight reference: the test above); a refined seed
    # keeps its finer solve, and only checked seeds are refined
    steps = np.asarray(res.num_steps)
    assert (steps[:4] == steps[0]).all() and (steps[4:] >= steps[0]).all()
    assert np.sum(steps > steps[0]) == step["seeds_refined"]


@pytest.mark.slow
def test_auto_takes_rk4_where_lawson_holds_no_step(his, default_runs):
    # On a class E road the HIS's front tyres are off the ground most of the time and its
    # dampers past their knees: Lawson RK4's explicit rest is stiff, and no rung of its
    # pilot holds 0.1%, while RK4 at its stability bound does.
    road = h.RoadSpec(iso_class="E")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # neither a failure nor an unmet tolerance
        res = h.simulate(his, SHORT, 3, road=road)
    assert res.solver == "rk4" and res.step["rule"] == "pilot" and res.ok.all()
    ref = h.simulate(his, SHORT, 3, road=road, solver=REFERENCE)
    err = np.abs(stack(res, INTEGRALS) / stack(ref, INTEGRALS) - 1)
    assert err.max() < 1e-3, f"worst metric error {err.max():.2e}"
    # Lawson RK4 asked for by name keeps it, and says that the tolerance was not met, as it
    # was not: the a-priori step it falls back to is off by more than 0.1%.
    with pytest.warns(RuntimeWarning, match="halving ladder held the metric tolerance"):
        forced = h.simulate(his, SHORT, 3, road=road, solver=h.SolverConfig(method="lawson4"))
    assert forced.solver == "lawson4" and forced.step["rule"] == "pilot failed"
    assert np.abs(stack(forced, INTEGRALS) / stack(ref, INTEGRALS) - 1).max() > 1e-3


def test_roads_written_into_the_last_table_are_make_roads(monkeypatch, passive):
    # Group by group, into a donated table or a new one: bitwise the roads of all seeds at
    # once, for a chunk of several groups (18 seeds: two of 9) and of one (5: prime).
    from hics_jax.engine import _executor as E
    from hics_jax.engine import _roads as R
    from hics_jax.engine import _shapes
    from hics_jax.inputs import road_batch

    cfg = h.engine.BatchConfig.for_trace(ONE_SECOND.trace())
    ms = jnp.asarray(0)
    per_seed = 4 * 721 * 8  # 1 s: 35 m of road, 721 nodes of 4 values, generated in float64
    # groups of at most 9 seeds (the paper's road gets 16 at the default size)
    monkeypatch.setattr(R, "ROAD_GROUP_BYTES", 9 * per_seed)
    for n in (18, 5):
        idx = jnp.arange(n) + 3
        # padded to the solve's shape ladder (engine/_shapes.py): 720 nodes in a 1,024 table
        want = road_batch(jax.vmap(lambda i: R.make_road(i, ms, cfg, jnp.float64))(idx),
                          _shapes.bucket(720))
        old = jax.tree_util.tree_map(jnp.zeros_like, want)
        got = jax.jit(lambda t, i: R.make_roads_into(t, i, ms, cfg), donate_argnums=0)(old, idx)
        fresh = R.make_roads(idx, ms, cfg)
        assert got.nodes.shape == want.nodes.shape == fresh.nodes.shape
        assert bool(jnp.all(got.nodes == want.nodes)), n
        assert bool(jnp.all(fresh.nodes == want.nodes)), n
    assert [R.road_group(n, per_seed) for n in (18, 5, 9, 10, 11)] == [9, 5, 9, 5, 1]
    monkeypatch.undo()
    paper = 4 * 12289 * 8  # the paper's 610 m road, generated in float64
    assert [R.road_group(n, paper) for n in (256, 128, 20, 6)] == [16, 16, 20, 6]
    # The driver: every chunk after the first writes into the last one's table, and the
    # seeds' metrics are bitwise those of runs of one chunk each (the same batch shape).
    calls = []
    into = E.compiled_roads_into

    def counted(st, n_dev, dtype):
        calls.append(n_dev)
        return into(st, n_dev, dtype)

    monkeypatch.setattr(E, "compiled_roads_into", counted)
    fixed = h.SolverConfig(method="rk4", dt=4e-3)
    chunked = h.simulate(passive, ONE_SECOND, 8, chunk_size=4, solver=fixed, devices=1)
    assert calls == [1]  # 2 chunks: the second into the first's table
    first = h.simulate(passive, ONE_SECOND, 4, chunk_size=4, solver=fixed, devices=1)
    second = h.simulate(passive, ONE_SECOND, np.arange(4, 8), chunk_size=4, solver=fixed,
                        devices=1)
    np.testing.assert_array_equal(stack(chunked), np.hstack([stack(first), stack(second)]))


@pytest.mark.slow
def test_per_seed_results_independent_of_chunking(passive):
    full = h.simulate(passive, SHORT, 5, chunk_size=5)
    chunked = h.simulate(passive, SHORT, 5, chunk_size=2)
    alone = h.simulate(passive, SHORT, np.array([3]), chunk_size=1)
    np.testing.assert_allclose(stack(full), stack(chunked), rtol=1e-12, atol=0)
    np.testing.assert_allclose(stack(full)[:, 3], stack(alone)[:, 0], rtol=1e-12, atol=0)


@pytest.mark.slow
def test_adaptive_solver_per_seed_independent_of_batch(his):
    cfg = h.SolverConfig(method="tsit5", rtol=1e-5, atol=1e-8)
    a = h.simulate(his, h.ConstantSpeed(duration=1.0), 4, solver=cfg, chunk_size=4)
    b = h.simulate(his, h.ConstantSpeed(duration=1.0), np.array([2]), solver=cfg)
    np.testing.assert_allclose(stack(a, INTEGRALS)[:, 2], stack(b, INTEGRALS)[:, 0], rtol=1e-12,
                               atol=0)
    # the step-grid extrema see the batch's roundoff in the step sizes: 1e-9, not 1e-12
    np.testing.assert_allclose(stack(a, CONTACT_METRICS)[:, 2], stack(b, CONTACT_METRICS)[:, 0],
                               rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_two_fake_devices_give_same_per_seed_results(passive, tmp_path):
    # The device count of every compiled solve called, in order: the step pilot's 4 seeds
    # run on one device, the run's two chunks on two, and a run of 3 seeds on one again
    # (reusing the pilot's program).
    code = (
        "import json, numpy as np, hics_jax as h, jax\n"
        "from hics_jax.engine import _executor as E, _plan as P\n"
        "h.enable_x64()\n"
        "assert len(jax.devices()) == 2\n"
        "used, compiled = [], E.compiled_chunk\n"
        "E.compiled_chunk = P.compiled_chunk = (\n"
        "    lambda st, n: (used.append(n), compiled(st, n))[1])\n"
        "p, sc = h.load_setup('bs19-passive'), h.ConstantSpeed(duration=2.0)\n"
        "with h.engine.StepCache():  # the second run takes the first's step: no pilot\n"
        "    r = h.simulate(p, sc, 5, chunk_size=4)\n"
        "    small = h.simulate(p, sc, 3)\n"
        "spread = sorted({len(v.sharding.device_set) for v in r.metrics.values()})\n"
        "print(json.dumps({'used': used, 'small': np.asarray(small.metrics['pitch_rms']).tolist(),"
        " 'spread': spread, **{k: np.asarray(v).tolist() for k, v in r.metrics.items()}}))\n"
    )
    env = dict(os.environ, XLA_FLAGS=xla_flags_with_devices(2),
               JAX_PLATFORMS="cpu")
    two = json.loads(run_python(code, env=env).strip().splitlines()[-1])
    assert two["used"] == [1, 2, 2, 1]
    # The chunks are joined on the host, not by a program over both devices (whose
    # all-gather once aborted a loaded run): every metric comes back on one device.
    assert two["spread"] == [1]
    one = h.simulate(passive, SHORT, 5, chunk_size=4)
    for k in METRICS:
        np.testing.assert_allclose(two[k], np.asarray(one.metrics[k]), rtol=1e-12, atol=0)
    np.testing.assert_allclose(two["small"], two["pitch_rms"][:3], rtol=1e-12, atol=0)


@pytest.mark.slow
def test_float32_matches_float64(default_runs, his):
    r32 = h.simulate(his, SHORT, 3, dtype=jnp.float32)
    assert r32.metrics["bounce_rms"].dtype == jnp.float32
    err = np.abs(stack(r32, INTEGRALS).astype(float) / stack(default_runs["his"], INTEGRALS) - 1)
    assert err.max() < 1e-3
    check_contact_metrics(r32, default_runs["his"])


@pytest.mark.slow
def test_diverging_setup_is_flagged_not_nan(passive):
    # An absurd tyre rate makes the fixed-step solve blow up; an adaptive one runs out of steps.
    wild = eqx.tree_at(lambda s: s.vehicle.k_tf, passive, jnp.asarray(1e13))
    with pytest.warns(RuntimeWarning, match="seeds failed"):
        res = h.simulate(wild, h.ConstantSpeed(duration=0.5), 2)
    assert res.n_failed == 2
    assert all(v is None for v in res.per_seed()["bounce_rms"])
    agg = res.aggregate()
    assert agg["bounce_rms"]["n"] == 0
    cfg = h.SolverConfig(method="tsit5", max_steps_per_second=200)
    with pytest.warns(RuntimeWarning):
        res = h.simulate(wild, h.ConstantSpeed(duration=0.5), 1, solver=cfg)
    assert np.asarray(res.status)[0] == h.engine.STATUS_SOLVER_FAILED


def test_good_seeds_kept_when_others_fail(passive):
    res = h.simulate(passive, ONE_SECOND, 3)
    bad = h.Results(**{**res.__dict__, "status": np.array([0, 1, 0], np.int32)})
    agg = bad.aggregate()["bounce_rms"]
    vals = np.asarray(res.metrics["bounce_rms"])[[0, 2]]
    assert agg["n"] == 2 and agg["mean"] == pytest.approx(vals.mean())
    assert bad.per_seed()["bounce_rms"][1] is None


def test_a_pilot_shows_its_solves_when_it_runs_long(passive, monkeypatch, capsys):
    # The HIS's lap pilots for about 17 s before its first chunk: a bar says what runs. Asked
    # for, it shows at once; by default only past PILOT_BAR_DELAY; never when switched off.
    from hics_jax.engine import _accuracy as A

    def pilot(progress, delay):
        monkeypatch.setattr(A, "PILOT_BAR_DELAY", delay)
        # a fresh step cache: pilot again, on the same compiled solve
        res = h.simulate(passive, ONE_SECOND, 3, progress=progress,
                         step_cache=h.engine.StepCache())
        assert res.step["rule"] == "pilot"
        return capsys.readouterr().err

    capsys.readouterr()
    shown = pilot(True, 1e6)
    assert "bs19-passive constant: choosing the step" in shown and "rk4 at 8 ms" in shown
    assert "bs19-passive constant: choosing the step" in pilot(None, 0.0)
    assert "choosing the step" not in pilot(None, 1e6)
    assert pilot(False, 0.0) == ""


def test_pilot_rungs_below_dt_min_fail_without_a_solve(his):
    # The compiled solve flags every seed at a run-time step below dt_min (its loop is sized
    # for dt_min, so it would spend its whole step budget first): the pilot fails such a
    # rung as that solve would, without solving it. A fake solve that never holds the
    # tolerance, flagging below dt_min as the compiled one does, so nothing compiles.
    from types import SimpleNamespace

    from hics_jax.engine import BatchConfig
    from hics_jax.engine import _accuracy as A

    trace = SHORT.trace()
    cfg = BatchConfig.for_trace(trace, h.RoadSpec(), h.SolverConfig(method="lawson4",
                                                                     dt_min=1e-3))
    calls = []

    def compiled(c, n_dev):
        def fn(setup, man, roads, step):
            step = float(step)
            calls.append(step)
            ones = np.ones(len(roads))
            flagged = step < c.solver.dt_min  # the compiled solve's too_stiff
            return SimpleNamespace(status=ones * flagged, metrics={
                k: ones * (1.0 + 0.1 * (1 + np.sin(1e3 * step))) for k in A.INTEGRALS})
        return fn

    def roads(key, n_dev, dtype):
        return lambda seeds, ms: np.asarray(seeds)

    got = A.choose_step(his, trace, cfg, 0, 1, compiled, roads, None,
                        cache=h.engine.StepCache())
    assert got.rule == "pilot failed" and got.step is None
    assert not np.isfinite(got.error)  # as the flagged solves' NaN metrics give
    assert calls and min(calls) >= 1e-3  # no solve below dt_min
    # the ladder went past dt_min all the same: 8 ms halved down to 1 ms, then 0.5 ms skipped
    assert sorted(calls) == pytest.approx([1e-3, 2e-3, 4e-3, 8e-3], rel=1e-3)


def test_a_method_that_must_beat_another_step_is_checked_against_its_pilot(his, monkeypatch,
                                                                         tmp_path):
    # "auto" checks RK4 against Lawson RK4 only where RK4 could take the larger step: each
    # RK4 rung is then bounded against Lawson RK4's finest pilot solve (|M(h) - M_ref| plus
    # that solve's own bound), down to Lawson RK4's step, with no finer RK4 rung; where
    # Lawson RK4's pilot did not run in this process, RK4 climbs its own ladder. Fake
    # solves with known errors (Lawson: a h^2, RK4: c h^4), so nothing compiles.
    from types import SimpleNamespace

    from hics_jax.engine import BatchConfig
    from hics_jax.engine import _accuracy as A
    from hics_jax.engine._stability import setup_stability_bound

    memory = {"cache": h.engine.StepCache()}  # this "process"'s step cache
    LAWSON_A = 1e4  # Lawson RK4 then holds 0.1% near 0.3 ms, below RK4's stable 0.68 ms
    trace = SHORT.trace()
    lawson = BatchConfig.for_trace(trace, h.RoadSpec(), h.SolverConfig(method="lawson4"))
    rk4 = BatchConfig.for_trace(trace, h.RoadSpec(), h.SolverConfig(method="rk4"))
    h_rk4 = A.whole_step(rk4.solver.safety * float(setup_stability_bound(his, rk4.solver)),
                         SHORT.duration)
    calls = {"lawson4": [], "rk4": []}

    def compiled(cfg, n_dev, c=1.0):
        name = cfg.solver.name

        def fn(setup, man, roads, h):
            h = float(h)
            calls[name].append(h)
            err = LAWSON_A * h**2 if name == "lawson4" else c * h**4
            ones = np.ones(len(roads))  # one per pilot seed
            return SimpleNamespace(status=0 * ones, metrics={k: ones * (1 + err)
                                                             for k in INTEGRALS})
        return fn

    def roads(key, n_dev, dtype):
        return lambda seeds, ms: np.asarray(seeds)

    def choose(cfg, against=None, c=1.0, chunk=None):
        return A.choose_step(his, trace, cfg, 0, 1, lambda cf, n: compiled(cf, n, c), roads,
                             None, chunk, against=against, cache=memory["cache"])

    tol = lawson.solver.metric_tol
    # Lawson RK4's pilot at a 6-seed chunk's shape (seeds 0-3, 0-1), RK4's at 4 seeds: the
    # check compares the distinct seeds
    ref_step = choose(lawson, chunk=6).step
    fine = min(calls["lawson4"])  # the finest rung: the reference
    assert ref_step < h_rk4  # RK4 could beat it: a case for the check
    # An accurate RK4: its largest step holds against the reference, in one solve.
    got = choose(rk4, against=lawson, c=1.0)
    assert calls["rk4"] == [h_rk4] and got.rule == "pilot" and got.step == h_rk4
    (ref,) = memory["cache"]._references.values()
    # second order exactly: the ladder's bound on its finest solve covers that solve's error,
    # and is that error but for the rungs' whole-step rounding (not exactly halves)
    fine_err = LAWSON_A * fine**2 / (1 + LAWSON_A * fine**2)
    assert fine_err <= ref.bound < 1.01 * fine_err
    assert ref.step == ref_step
    assert got.error == pytest.approx(abs(h_rk4**4 - LAWSON_A * fine**2)
                                      / (1 + LAWSON_A * fine**2) + ref.bound, rel=1e-9)
    # A poor one (c huge): down the ladder while a step beats Lawson RK4's, then refused.
    memory["cache"]._choices.clear()  # the accurate RK4's choice, remembered; the reference stays
    calls["rk4"].clear()
    bad = choose(rk4, against=lawson, c=1e12)
    assert bad.rule == "pilot failed" and bad.step is None
    assert calls["rk4"] and min(calls["rk4"]) >= ref_step
    assert all(b == pytest.approx(a / 2, rel=0.02)
               for a, b in zip(calls["rk4"][:-1], calls["rk4"][1:], strict=True))
    assert bad.error > A.SAFETY * tol
    # No Lawson RK4 pilot in this process (its step came from the store): RK4's own ladder.
    memory["cache"] = h.engine.StepCache()
    calls["rk4"].clear()
    own = choose(rk4, against=lawson, c=1e3)
    assert own.rule == "pilot" and len(calls["rk4"]) >= 2
    # The store keeps the reference with Lawson RK4's choice: a process that reads that
    # choice checks RK4 against the same reference (the same choice as above, not its own
    # ladder's); and the checked choice is stored apart, so the next process does neither.
    store = tmp_path / "steps.json"
    memory["cache"] = h.engine.StepCache(store)
    choose(lawson, chunk=6)

    def new_process():
        memory["cache"] = h.engine.StepCache(store)
        calls["rk4"].clear()
        calls["lawson4"].clear()

    new_process()
    checked = choose(rk4, against=lawson, c=1.0)
    assert checked == got and calls["rk4"] == [h_rk4] and calls["lawson4"] == []
    new_process()
    assert choose(rk4, against=lawson, c=1e12) == checked and calls["rk4"] == []


def test_auto_stops_lawsons_ladder_where_rk4_wins_and_chooses_as_the_whole_ladder_would(his):
    # "auto" on a stiff setup pilots Lawson RK4 first; where its ladder shows it cannot pass
    # RK4's largest step (a rung h failed and 0.95 h is below it) it stops and RK4's own
    # ladder runs. The choice is the one the whole Lawson ladder and RK4's check against it
    # give (the old way, recomputed here), and no rung is solved twice. Fake solves with
    # known errors (Lawson: a h^2, RK4: c h^4), so nothing compiles.
    from types import SimpleNamespace

    from hics_jax.engine import BatchConfig, Lawson4
    from hics_jax.engine import _accuracy as A
    from hics_jax.engine import _plan as P
    from hics_jax.engine._stability import setup_stability_bound

    trace = SHORT.trace()
    auto = BatchConfig.for_trace(trace, h.RoadSpec(), h.SolverConfig())
    lawson = dataclasses.replace(auto, solver=auto.solver.using(Lawson4()))
    rk4 = BatchConfig.for_trace(trace, h.RoadSpec(), h.SolverConfig(method="rk4"))
    h_rk4 = A.pilot_start(rk4.solver.safety * float(setup_stability_bound(his, rk4.solver)),
                          SHORT.duration)

    def fakes(a, c, calls):
        def compiled(cfg, n_dev):
            name = cfg.solver.name

            def fn(setup, man, roads, step):
                step = float(step)
                calls.append((name, step))
                err = a * step**2 if name == "lawson4" else c * step**4
                ones = np.ones(len(roads))
                return SimpleNamespace(status=0 * ones, metrics={k: ones * (1 + err)
                                                                 for k in INTEGRALS})
            return fn
        return compiled, lambda key, n_dev, dtype: (lambda seeds, ms: np.asarray(seeds))

    def new_way(a, c):
        calls = []
        compiled, roads = fakes(a, c, calls)
        cfg, choice = P._confirmed_choice(his, (his, trace), lawson, auto.solver, 0, None,
                                          False, "", compiled, roads, h.engine.StepCache())
        # (the old way below measures no exposure: the seeds' time off the ground)
        return cfg.solver.name, dataclasses.replace(choice, exposure=None), calls

    def old_way(a, c):  # Lawson RK4's whole ladder, then RK4 checked against its reference
        calls = []
        compiled, roads = fakes(a, c, calls)
        cache = h.engine.StepCache()
        own = A.choose_step(his, trace, lawson, 0, 1, compiled, roads, None, cache=cache)
        if own.rule == "pilot" and own.step > rk4.solver.safety * setup_stability_bound(
                his, rk4.solver):
            return "lawson4", own
        alt = A.choose_step(his, trace, dataclasses.replace(lawson, solver=rk4.solver), 0, 1,
                            compiled, roads, None, cache=cache,
                            against=lawson if own.rule == "pilot" else None)
        if alt.rule == "pilot" and (own.rule != "pilot" or alt.step >= own.step):
            return "rk4", alt
        return "lawson4", own

    # Lawson RK4 holds 0.1% near 0.3 ms (a = 1e4), below RK4's largest step:
    # an accurate RK4 (c = 1) wins there, after a short Lawson ladder
    name, choice, calls = new_way(1e4, 1.0)
    assert (name, choice.step) == ("rk4", h_rk4) == (old_way(1e4, 1.0)[0],
                                                      old_way(1e4, 1.0)[1].step)
    lawson_rungs = [s for n, s in calls if n == "lawson4"]
    assert min(lawson_rungs) > 0.25 * h_rk4  # stopped: no rung near Lawson RK4's own step
    # a poorer RK4 (c = 1e11: it holds only below 0.3 ms) loses to Lawson RK4: the whole
    # ladder then runs, as before, reusing the rungs it solved
    name, choice, calls = new_way(1e4, 1e11)
    old_name, old_choice = old_way(1e4, 1e11)
    assert (name, choice) == (old_name, old_choice) and name == "lawson4"
    assert len(calls) == len(set(calls))  # no (method, step) solved twice
    # a Lawson RK4 that holds beyond RK4's stable step never stops (the paper's HIS)
    name, choice, calls = new_way(1.0, 1.0)
    assert name == "lawson4" and choice == old_way(1.0, 1.0)[1] and choice.step > h_rk4


def test_setups_side_by_side_equal_their_runs_one_after_another(his, passive):
    # Threads solving setups at once run the same programs on the same data: bitwise the
    # numbers of one setup after another, the step choices and seed checks included.
    from hics_jax.engine import simulate_setups

    sus = his.suspension
    setups = [his, dataclasses.replace(his, suspension=dataclasses.replace(sus, k_r=2 * sus.k_r)),
              passive]
    kw = dict(seeds=np.array([0, 1, 5]), devices=1, progress=False)
    alone = simulate_setups(setups, ONE_SECOND, workers=1, step_cache=h.engine.StepCache(), **kw)
    together = simulate_setups(setups, ONE_SECOND, workers=3, step_cache=h.engine.StepCache(),
                               **kw)
    for a, b in zip(alone, together, strict=True):
        assert a.setup_name == b.setup_name and a.step == b.step
        for k in a.metrics:
            np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=k)
    with pytest.raises(h.InputError, match="workers"):
        simulate_setups(setups, ONE_SECOND, workers=0, **kw)


def test_results_dataset_roundtrip(passive, tmp_path):
    res = h.simulate(passive, ONE_SECOND, 2)
    ds = res.to_dataset()
    assert set(METRICS) <= set(ds.data_vars) and "status" in ds
    assert ds["roll_rms"].attrs["units"] == "rad"
    back = h.Results.load(res.save(tmp_path / "r.nc"))
    np.testing.assert_array_equal(stack(back), stack(res))
    assert back.scenario == res.scenario


@pytest.mark.slow
def test_gradient_through_solve_matches_finite_differences(his):
    sc = h.ConstantSpeed(duration=1.0)

    def objective(k_b, c_r):
        s = eqx.tree_at(lambda x: (x.suspension.k_b, x.suspension.damper_r.rate), his,
                        (k_b, c_r))
        # One discretisation for the gradient and the differences: a traced setup has no
        # values to run the step pilot on, so the step is pinned (Lawson RK4's gradient).
        res = h.simulate(s, sc, 2, chunk_size=2, solver=LAWSON)
        return jnp.mean(res.metrics["tyre_load_FL_std"]) + 1e3 * jnp.mean(
            res.metrics["pitch_std"])

    x0 = (jnp.asarray(324000.0), jnp.asarray(459740.0))
    g = jax.grad(objective, argnums=(0, 1))(*x0)
    for i in range(2):
        hstep = 1e-4 * float(x0[i])
        xp = list(x0)
        xm = list(x0)
        xp[i] = x0[i] + hstep
        xm[i] = x0[i] - hstep
        fd = (objective(*xp) - objective(*xm)) / (2 * hstep)
        assert float(g[i]) == pytest.approx(float(fd), rel=1e-4)
        assert float(g[i]) != 0.0


def test_simulate_json_contract(capsys):
    rc = main(["simulate", "bs19-passive", "--seeds", "2", "--duration", "1", "--per-seed",
               "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("setup", "scenario", "seeds", "metrics", "per_seed"):
        assert key in out
    assert out["setup"] == "bs19-passive" and out["scenario"] == "constant" and out["seeds"] == 2
    assert set(out["metrics"]) == set(METRICS)
    for v in out["metrics"].values():
        assert set(v) == {"mean", "std", "ci95"} and len(v["ci95"]) == 2
        assert v["ci95"][0] <= v["mean"] <= v["ci95"][1]
    assert all(len(out["per_seed"][k]) == 2 for k in METRICS)


def test_simulate_cli_refuses_bad_options(capsys):
    assert main(["simulate", "bs19-passive", "--speed", "-3"]) == 2
    assert main(["simulate", "bs19-passive", "--iso-class", "Z"]) == 2
    assert main(["simulate", "bs19-passive", "--scenario", "lap", "--track", "nope.toml"]) == 2
    assert main(["simulate", "bs19-passive", "--metric-tol", "1.5"]) == 2
    assert main(["simulate", "bs19-passive", "--metric-tol", "0"]) == 2
    assert main(["simulate", "bs19-passive", "--solver", "euler"]) == 2
    assert main(["simulate", "bs19-his", "--solver", "rk4", "--dt", "1e-3",
                 "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 7 and all(e.startswith("hics: error:") for e in err), err


def test_seed_index_validation():
    with pytest.raises(h.InputError):
        h.simulate(h.load_setup("bs19-passive"), SHORT, 0)
    with pytest.raises(h.InputError):
        h.simulate(h.load_setup("bs19-passive"), SHORT, np.array([-1]))
    warnings.simplefilter("default")


def test_fixed_step_beyond_stability_is_refused(his):
    # RK4 at 1 ms is unstable for the paper's HIS damping (real eigenvalues near -3500 1/s):
    # the numbers would be finite but wrong, so the step is refused before anything runs.
    cfg = h.SolverConfig(method="rk4", dt=1e-3)
    with pytest.raises(h.InputError, match="stability bound"):
        h.simulate(his, h.ConstantSpeed(duration=0.5), 2, solver=cfg)
    from hics_jax.engine._stability import stability_bound, stable_step

    model = h.models.build_model(his)
    bound = float(stability_bound(model, h.SolverConfig()))
    assert 2.785 / 3600 < bound < 2.785 / 3400  # the fast roots near -3493 1/s
    assert float(stable_step(model, h.SolverConfig())) == pytest.approx(0.85 * bound)


@pytest.mark.slow
def test_large_chunk_on_two_devices_does_not_deadlock():
    """4,096 seeds in one chunk over 2 CPU devices: the per-seed static equilibrium must not
    go through a batched LAPACK solve, whose thread-pool split deadlocked both devices
    (models/_car.py, ``solve_stiffness``). 0.05 s runs: the hang was before the first step."""
    code = (
        "import jax, hics_jax as h\n"
        "h.enable_x64()\n"
        "r = h.simulate(h.load_setup('bs19-passive'), h.ConstantSpeed(duration=0.05), 4096,\n"
        "               chunk_size=4096, progress=False, solver=h.SolverConfig(metric_tol=None))\n"
        "print(len(jax.devices()), bool(r.ok.all()))\n"
    )
    env = dict(os.environ, XLA_FLAGS=xla_flags_with_devices(2))
    assert run_python(code, env=env, timeout=240).split() == ["2", "True"]


@pytest.mark.parametrize("threads", [1, 2])
def test_batched_calls_cover_every_setup_once_and_cost_no_more_than_either_extreme(threads):
    # The cut of a batched group into calls (engine/_executor.py): every member once, in
    # calls of an allowed width, each call its members' longest first, and (one thread) no
    # dearer by its own cost model than one call of all or every setup alone.
    from hics_jax.engine._executor import CALL_OVERHEAD_LANES, batched_calls, call_widths

    rng = np.random.default_rng(3)
    for _ in range(50):
        n, lanes, seeds = int(rng.integers(1, 40)), int(rng.choice([2, 8, 32])), 12
        steps = list(rng.choice([31_000, 31_000, 62_000, 25_000, 124_000], n).astype(float))
        calls = batched_calls(steps, seeds, lanes, threads)
        assert sorted(j for c in calls for j in c) == list(range(n))
        widths = call_widths(lanes)
        assert all(len(c) <= lanes for c in calls)

        def cost(c, steps=steps, widths=widths, seeds=seeds):
            return max(steps[j] for j in c) * (
                CALL_OVERHEAD_LANES + next(w for w in widths if w >= len(c)) * seeds)
        assert all(steps[c[0]] == max(steps[j] for j in c) for c in calls)
        if threads == 1:
            total = sum(map(cost, calls))
            assert total <= sum(cost([j]) for j in range(n)) + 1e-6
            if n <= lanes:
                assert total <= cost(list(range(n))) + 1e-6


@pytest.mark.slow
def test_setups_batched_with_seeds_equal_their_separate_runs():
    # S setups x N seeds as one batch (the pilots in lockstep, each chunk cut into calls over
    # setups x N lanes, a padded lane among them: 3 setups in a call of 4 on one thread;
    # on two, calls side by side) against each run alone.
    from hics_jax.engine import simulate_setups

    base = h.load_setup("bs19-his")
    his = base.suspension
    setups = [dataclasses.replace(base, suspension=dataclasses.replace(
        his, k_b=his.k_b * f, k_r=his.k_r * g)) for f, g in ((1.0, 1.0), (1.4, 0.5), (0.7, 2.0))]
    # Seeds 5 and 6 lift wheels for longer than the pilot's (the test of the seed check
    # above): their checks then go in lockstep too, each round one batch of setups.
    sc, seeds = SHORT, np.array([0, 1, 5, 6])
    alone = [h.simulate(setup, sc, seeds, devices=1, progress=False) for setup in setups]
    for workers in (1, 2):
        batched = simulate_setups(setups, sc, seeds, batch_setups=True, devices=1,
                                  workers=workers, progress=False)
        checked = 0
        for got, want_run in zip(batched, alone, strict=True):
            assert got.ok.all() and got.step.keys() == want_run.step.keys()
            for key, want in want_run.step.items():  # the bounds and exposures to rounding
                assert got.step[key] == (want if isinstance(want, str)
                                         else pytest.approx(want, rel=1e-9)), key
            np.testing.assert_array_equal(got.num_steps, want_run.num_steps)
            checked += got.step["seeds_refined"]
            for name, want in want_run.metrics.items():
                rel = np.abs(got.metrics[name] - want) / np.maximum(np.abs(want), 1e-300)
                # A time-at-a-kink metric (a wheel lifted, a load's minimum) moves with the
                # rounding of the instant it crosses: 1.3e-11 seen; every RMS/std to 1e-12.
                bar = 1e-12 if name in INTEGRALS else 1e-10
                assert rel.max() <= bar, (workers, name, rel.max())
        assert checked >= 2  # the lockstep check refined seeds, and as the runs alone did
    # the setups differ, so the batch did not return one setup's numbers for all
    assert len({float(r.metrics["roll_rms"][0]) for r in batched}) == 3
