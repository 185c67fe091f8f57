"""Setup optimisation: gradients against finite differences, training, constraints, CLI."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hics_jax as h
from hics_jax._constants import GRAVITY
from hics_jax.cli import main
from hics_jax.optimize import (
    Limits,
    Problem,
    TrainConfig,
    Weights,
    aero_ride_height_change,
    apply_params,
    combine,
    constraint_report,
    evaluate_terms,
    get_values,
    make_scenarios,
    optimize,
    parse_free,
    penalty,
    random_search,
    roll_gradient,
    set_values,
    static_wheel_loads,
    terms_from_metrics,
    write_setup_toml,
)
from hics_jax.optimize._params import log_bounds, zero_params

# One short problem for every test, so the compiled solves are shared.
# RK4 at the a-priori step (no pilot, no automatic method): a traced gradient and its concrete
# finite differences must take the same method and step, and a pilot needs concrete values.
PROBLEM = Problem(scenarios=make_scenarios("constant", duration=1.0),
                  solver=h.SolverConfig(method="rk4", metric_tol=None))
SEEDS = np.arange(2)
SMALL = dict(n_train=2, n_val=2, val_every=2, patience=5)


def _replace(setup, **kw):
    return set_values(setup, {k: jnp.asarray(v, jnp.float64) for k, v in kw.items()})


# --- gradients ---------------------------------------------------------------------------

@pytest.mark.parametrize("name,free", [
    ("bs19-passive", ("k_f", "c_r", "arb_f")),
    ("bs19-his", ("k_b", "c_p")),
])
@pytest.mark.slow
def test_gradient_through_solve_matches_central_differences(name, free):
    setup = h.load_setup(name)
    base = get_values(setup, free)
    norm, _ = evaluate_terms(setup, PROBLEM, SEEDS)
    w = Weights()

    def objective(theta):
        terms, _ = evaluate_terms(apply_params(setup, theta, base), PROBLEM, SEEDS)
        return combine(terms, norm, w)

    theta0 = {n: jnp.asarray(0.05 * (i + 1), jnp.float64) for i, n in enumerate(free)}
    g = jax.grad(objective)(theta0)
    step = 1e-4
    for n in free:
        up = dict(theta0, **{n: theta0[n] + step})
        dn = dict(theta0, **{n: theta0[n] - step})
        fd = (float(objective(up)) - float(objective(dn))) / (2 * step)
        assert abs(fd) > 1e-4, f"{n}: objective insensitive, test would prove nothing"
        assert float(g[n]) == pytest.approx(fd, rel=1e-4), n


@pytest.mark.slow
def test_forward_mode_gradient_is_the_reverse_modes(passive):
    # For a few free parameters the optimiser differentiates in forward mode (cheaper there,
    # benchmarks/README.md); both modes must give one gradient of one loss.
    from hics_jax.optimize import Limits
    from hics_jax.optimize._train import FORWARD_MODE_MAX_FREE, _Evaluator

    free = ("k_f", "c_r")
    evs = {m: _Evaluator(passive, free, PROBLEM, Weights(), Limits(),
                         TrainConfig(gradient=m, **SMALL)) for m in ("forward", "reverse")}
    assert evs["forward"].gradient == "forward" and evs["reverse"].gradient == "reverse"
    theta = {n: jnp.asarray(0.05 * (i + 1), jnp.float64) for i, n in enumerate(free)}
    (loss_f, *_, g_f), (loss_r, *_, g_r) = (evs[m].value_and_grad(theta)
                                             for m in ("forward", "reverse"))
    assert loss_f == pytest.approx(loss_r, rel=1e-12)
    for n in free:
        assert abs(float(g_r[n])) > 1e-4, n  # a gradient worth comparing
        assert float(g_f[n]) == pytest.approx(float(g_r[n]), rel=1e-9), n
    # "auto": forward for up to FORWARD_MODE_MAX_FREE parameters, reverse above
    cfg = TrainConfig()
    assert [cfg.gradient_mode(n) for n in (1, FORWARD_MODE_MAX_FREE, FORWARD_MODE_MAX_FREE + 1)
            ] == ["forward", "forward", "reverse"]
    with pytest.raises(h.InputError, match="gradient: expected one of"):
        TrainConfig(gradient="adjoint")


# --- training ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def trained(passive):
    return optimize(passive, None, problem=PROBLEM,
                    config=TrainConfig(steps=8, lr=0.08, **SMALL), progress=False)


@pytest.mark.slow
def test_optimisation_lowers_objective_on_train_and_held_out(trained):
    r = trained.as_json()
    assert r["initial"]["train"]["objective"] == pytest.approx(1.0, abs=1e-12)
    assert r["initial"]["val"]["objective"] == pytest.approx(1.0, abs=1e-12)
    assert r["final"]["train"]["objective"] < 0.97
    assert r["final"]["val"]["objective"] < 0.99
    assert r["feasible"] and r["best_step"] > 0
    # The kept setup is the one the final report scores.
    assert np.isclose(float(trained.setup.suspension.k_f), r["parameters"]["k_f"]["final"])
    # Held-out seeds were really held out: different roads give different baselines.
    assert r["initial"]["train"]["scenarios"]["constant"]["grip"] != pytest.approx(
        r["initial"]["val"]["scenarios"]["constant"]["grip"], rel=1e-6)
    vals = [x["val_objective"] for x in r["history"] if "val_objective" in x]
    assert len(vals) == 1 + 8 // 2 and vals[0] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.slow
def test_parameters_stay_positive_and_inside_the_bounds(trained):
    for p in trained.as_json()["parameters"].values():
        assert 0 < p["final"]
        assert p["initial"] / 4 * (1 - 1e-9) <= p["final"] <= p["initial"] * 4 * (1 + 1e-9)


@pytest.mark.slow
def test_resume_continues_exactly(passive, tmp_path):
    ck = tmp_path / "ck.json"
    kw = dict(problem=PROBLEM, progress=False, checkpoint=ck)
    free = None  # the default free set, as in ``trained``: the compiled step is shared
    full = optimize(passive, free, config=TrainConfig(steps=4, **SMALL), problem=PROBLEM,
                    progress=False)
    optimize(passive, free, config=TrainConfig(steps=2, **SMALL), **kw)
    saved = json.loads(ck.read_text())
    assert saved["step"] == 2 and len(saved["opt_state"]) > 0
    resumed = optimize(passive, free, config=TrainConfig(steps=4, **SMALL), resume=True, **kw)
    assert resumed.steps_run == 4
    for a, b in zip(full.history, resumed.history, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            assert a[k] == pytest.approx(b[k], rel=1e-12), k
    with pytest.raises(h.InputError, match="different run"):
        optimize(passive, ("k_f",), config=TrainConfig(steps=4, **SMALL), resume=True, **kw)


@pytest.mark.slow
def test_random_search_never_returns_worse_than_baseline_on_train(passive):
    r = random_search(passive, ("k_f", "c_f"), samples=2, problem=PROBLEM,
                      config=TrainConfig(**SMALL), progress=False).as_json()
    assert r["final"]["train"]["objective"] <= 1.0 + 1e-12
    assert len(r["history"]) == 3


@pytest.mark.slow
def test_random_search_counts_and_never_picks_a_diverging_draw(passive):
    # k_f up to 1e16 N/m: with search seed 0 one of the three draws fails on every training
    # seed. It must be counted, and it must not win with the 0 that an all-failed mean used
    # to give.
    # The failed draw warns, naming the setup and how many seeds failed.
    with pytest.warns(RuntimeWarning, match=r"bs19-passive: 2 of 2 seeds failed"):
        r = random_search(passive, ("k_f",), samples=3, problem=PROBLEM,
                          config=TrainConfig(**SMALL), bounds={"k_f": (7000.0, 1e16)}, seed=0,
                          progress=False)
    failed = [e["step"] for e in r.history if not np.isfinite(e["objective"])]
    assert len(failed) == 1
    assert r.n_failed_seeds == SMALL["n_train"]
    assert r.best_step not in failed
    assert np.isfinite(r.final["train"]["objective"])


# --- objective and constraints ------------------------------------------------------------

@pytest.mark.slow
def test_terms_are_nan_when_every_seed_failed(passive):
    res = h.simulate(passive, PROBLEM.scenarios[0], SEEDS, chunk_size=len(SEEDS))
    t = terms_from_metrics(res.metrics, jnp.zeros(len(SEEDS), bool), passive.vehicle)
    assert np.isnan(float(t["grip"])) and np.isnan(float(t["pitch"]))
    one = terms_from_metrics(res.metrics, jnp.asarray([True, False]), passive.vehicle)
    assert float(one["pitch"]) == float(res.metrics["pitch_std"][0])


def test_static_wheel_loads_sum_to_the_weight(passive):
    v = passive.vehicle
    fz = static_wheel_loads(v)
    assert float(jnp.sum(fz)) == pytest.approx(float(v.total_mass) * GRAVITY, rel=1e-12)
    assert float(fz[2]) > float(fz[0])  # CG nearer the rear axle: a1 > a2


@pytest.mark.slow
def test_constraint_values_respond_the_right_way(passive, his):
    rg0 = float(roll_gradient(passive))
    # 0.595 deg/g without the body weight's roll moment; with it (docs/models.md §9.4) 0.600
    assert rg0 == pytest.approx(0.600, abs=1e-3)
    assert float(roll_gradient(_replace(passive, arb_f=2 * passive.suspension.arb_f))) < rg0
    assert float(roll_gradient(_replace(passive, arb_r=0.5 * passive.suspension.arb_r))) > rg0
    assert float(roll_gradient(_replace(his, k_r=2 * his.suspension.k_r))) < float(
        roll_gradient(his))
    # Softer springs sink further under downforce; an HIS roll unit does not affect it.
    rh0 = np.asarray(aero_ride_height_change(passive))
    assert np.all(rh0 > 0)
    soft = np.asarray(aero_ride_height_change(_replace(passive, k_f=0.5 * passive.suspension.k_f)))
    assert soft[0] > rh0[0]
    rh_his = np.asarray(aero_ride_height_change(his))
    assert np.allclose(np.asarray(aero_ride_height_change(
        _replace(his, k_r=2 * his.suspension.k_r))), rh_his, rtol=1e-9)
    assert float(np.asarray(aero_ride_height_change(
        _replace(his, k_b=0.5 * his.suspension.k_b)))[0]) > rh_his[0]
    # Roll gradient is sign-free: mirror-image loading gives the same number.
    assert rg0 > 0


@pytest.mark.slow
def test_penalty_and_report_are_honest(passive):
    ok = Limits()
    assert float(penalty(passive, ok)) == 0.0
    assert all(c["satisfied"] for c in constraint_report(passive, ok).values())
    tight = Limits(roll_gradient=0.5)
    rep = constraint_report(passive, tight)
    assert not rep["roll_gradient_deg_per_g"]["satisfied"]
    assert rep["ride_height_front_m"]["satisfied"]
    assert float(penalty(passive, tight)) > 0
    # The penalty pushes towards feasibility: stiffer ARBs lower it.
    g = jax.grad(lambda a: penalty(_replace(passive, arb_f=a), tight))(
        passive.suspension.arb_f)
    assert float(g) < 0


# --- parameters --------------------------------------------------------------------------

def test_free_names_are_validated():
    assert parse_free(None, "his") == ("k_b", "k_p", "k_r", "c_b", "c_p", "c_r", "c_w")
    assert parse_free("k_f,arb_r", "passive") == ("k_f", "arb_r")
    with pytest.raises(h.InputError, match="'k_b'"):
        parse_free("k_f,k_b", "passive")
    with pytest.raises(h.InputError, match="twice"):
        parse_free("k_b,k_b", "his")


def test_passive_damping_is_held_at_the_wheel(passive):
    s = _replace(passive, mr_f=1.5)
    assert float(s.suspension.c_f) == pytest.approx(794.0, rel=1e-12)
    assert float(s.suspension.damper_f.rate) == pytest.approx(794.0 * 1.5**2, rel=1e-12)
    s = _replace(passive, c_r=1200.0)
    assert float(s.suspension.damper_r.rate) == pytest.approx(1200.0 * 1.53**2, rel=1e-12)


def test_zero_baseline_cannot_be_freed(his):
    with pytest.raises(h.InputError, match="k_w"):
        optimize(his, "k_w", problem=PROBLEM, config=TrainConfig(steps=0, **SMALL),
                 progress=False)


def test_log_bounds_bracket_the_baseline(his):
    base = get_values(his, ("k_b", "area_ratios"))
    lo, _ = log_bounds(base, {"k_b": (1e5, 1e6)}, 4.0)
    assert float(lo["k_b"]) == pytest.approx(np.log(1e5 / 324000.0))
    assert lo["area_ratios"].shape == (4, 4)
    with pytest.raises(h.InputError, match="k_b"):
        log_bounds(base, {"k_b": (4e5, 1e6)}, 4.0)
    s = apply_params(his, {n: v + 0.1 for n, v in zero_params(base).items()}, base)
    assert float(s.suspension.area_ratios[1, 2]) == pytest.approx(np.exp(0.1), rel=1e-12)


@pytest.mark.parametrize("name", ["bs19-passive", "bs19-his"])
def test_written_setup_loads_back_identically(name, tmp_path):
    s = h.load_setup(name)
    s = _replace(s, **({"k_f": 7001.123456789, "c_r": 987.654321} if s.model == "passive"
                       else {"k_b": 300001.5, "c_w": 612.25, "mr_r": 1.9}))
    back = h.load_setup(write_setup_toml(s, tmp_path / "s.toml"))
    assert back.model == s.model
    la, lb = jax.tree_util.tree_leaves(s), jax.tree_util.tree_leaves(back)
    assert len(la) == len(lb)
    for a, b in zip(la, lb, strict=True):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-13, atol=0)


# --- CLI ---------------------------------------------------------------------------------

@pytest.mark.slow
def test_cli_writes_a_setup_that_simulate_and_modes_accept(tmp_path, capsys):
    out, rep = tmp_path / "BEST.toml", tmp_path / "report"
    rc = main(["optimize", "bs19-passive", "--free", "k_f,c_f,arb_r", "--seeds", "2",
               "--val-seeds", "2", "--duration", "1", "--steps", "2", "--val-every", "2",
               "--out", str(out), "--report", str(rep), "--no-progress", "--json"])
    assert rc == 0
    p = json.loads(capsys.readouterr().out)
    for key in ("objective", "initial", "final", "constraints", "wall_time_s", "parameters"):
        assert key in p
    assert set(p["objective"]) == {"train", "val"}
    assert p["objective"]["train"]["initial"] == pytest.approx(1.0, abs=1e-12)
    assert set(p["final"]["val"]["scenarios"]["constant"]) >= {"grip", "pitch_std_rad"}
    assert set(p["constraints"]["final"]) == {
        "roll_gradient_deg_per_g", "ride_height_front_m", "ride_height_rear_m"}
    assert set(p["parameters"]) == {"k_f", "c_f", "arb_r"}
    best = h.load_setup(out)
    assert float(best.suspension.k_f) == pytest.approx(p["parameters"]["k_f"]["final"], rel=1e-12)
    assert (rep / "history.png").stat().st_size > 1000
    assert "| objective | val |" in (rep / "before_after.md").read_text()
    assert main(["simulate", str(out), "--seeds", "2", "--duration", "1", "--json"]) == 0
    assert main(["modes", str(out), "--json"]) == 0
    capsys.readouterr()


def test_cli_bad_free_name_is_exit_2_with_one_line(capsys):
    rc = main(["optimize", "bs19-his", "--free", "k_b,k_f", "--json"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "'k_f'" in err and "--free" in err


def test_cli_config_table_is_checked(tmp_path, capsys, monkeypatch):
    from hics_jax.optimize import _train

    def no_solve(*_args):
        raise AssertionError("the baseline was solved before the config was checked")

    # Bad input is refused before any solve is built: none is reached here.
    monkeypatch.setattr(_train, "_make_evaluator", no_solve)
    cfg = tmp_path / "opt.toml"
    cfg.write_text('[optimize]\nfree = ["k_f"]\nstpes = 3\n')
    assert main(["optimize", "bs19-passive", "--config", str(cfg), "--json"]) == 2
    assert "stpes" in capsys.readouterr().err
    cfg.write_text('[optimize]\n[optimize.bounds]\nk_f = ["1 kN/m", "2 kN/m"]\n')
    assert main(["optimize", "bs19-passive", "--config", str(cfg), "--steps", "0",
                 "--seeds", "2", "--val-seeds", "2", "--duration", "1", "--json"]) == 2
    assert "k_f" in capsys.readouterr().err


def test_optimize_config_defaults_come_from_the_dataclasses(monkeypatch):
    from hics_jax.optimize import Limits, Weights, _train, optimize_defaults

    d = optimize_defaults()
    t, w, lim = TrainConfig(), Weights(), Limits()
    assert (d["seeds"], d["val_seeds"], d["steps"], d["lr"]) == (t.n_train, t.n_val, t.steps, t.lr)
    assert (d["w_grip"], d["limit_ride_height"]) == (w.grip, lim.ride_height)
    # One place to change a default: the dataclass's.
    monkeypatch.setattr(_train.TrainConfig.__dataclass_fields__["n_train"], "default", 7)
    assert optimize_defaults()["seeds"] == 7


def test_optimize_config_is_parsed_with_units_and_the_registry_kinds(tmp_path):
    from hics_jax import ConfigError
    from hics_jax.optimize import read_optimize_config

    p = tmp_path / "opt.toml"
    p.write_text('[optimize]\nduration = "1500 ms"\nlr = 0.1\nmethod = "random"\n'
                 '[optimize.weights]\ngrip = 1\n'
                 '[optimize.bounds]\narb_f = ["100 N*m/deg", "200 N*m/deg"]\n')
    c = read_optimize_config(p)
    assert c["duration"] == 1.5 and c["lr"] == 0.1 and c["method"] == "random"
    assert c["w_grip"] == 1.0 and "w_pitch" not in c  # only what the file gives
    lo, hi = c["bounds"]["arb_f"]
    assert lo == pytest.approx(100 * 180 / np.pi) and hi == pytest.approx(200 * 180 / np.pi)
    for bad, key in [('speed = "3 kg"', "speed"), ("seeds = -1", "seeds"),
                     ('[optimize.limits]\nroll = 1', "roll"),
                     ('[optimize.bounds]\nk_zz = [1, 2]', "k_zz")]:
        p.write_text(f"[optimize]\n{bad}\n")
        with pytest.raises(ConfigError, match=key):
            read_optimize_config(p)


def test_the_gradient_mode_is_a_config_key(tmp_path):
    from hics_jax.optimize import optimize_defaults, read_optimize_config
    from hics_jax.optimize._settings import train_config

    p = tmp_path / "opt.toml"
    p.write_text('[optimize]\ngradient = "reverse"\n')
    merged = {**optimize_defaults(), **read_optimize_config(p)}
    assert optimize_defaults()["gradient"] == "auto"
    assert train_config(merged).gradient == "reverse"
    p.write_text("[optimize]\ngradient = 3\n")
    with pytest.raises(h.ConfigError, match="gradient: expected a string"):
        read_optimize_config(p)
