"""`hics sensitivity`: the one-factor-at-a-time study on short scenarios, its resumption,
its JSON shape and its refusal of unknown factors."""

import json

import numpy as np
import pytest

from hics_jax import ConstantSpeed, InputError, Lap
from hics_jax.cli import main
from hics_jax.inputs._trace import trace_from_arrays, write_trace_csv
from hics_jax.study._claims import CLAIMS
from hics_jax.study._sensitivity import scale_factor, sensitivity


def test_unknown_factor_is_refused_naming_it(capsys):
    with pytest.raises(InputError, match=r"'his\.c_q'"):
        scale_factor("his.c_q")
    with pytest.raises(InputError, match="ambiguous"):
        scale_factor("c_r")  # passive rear damping or HIS roll damping
    assert main(["sensitivity", "--factor", "his.c_q", "--seeds", "3", "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert "his.c_q" in err and len(err.splitlines()) == 1


@pytest.mark.slow
def test_short_study_runs_resumes_and_covers_every_claim(tmp_path):
    t = np.arange(0.0, 1.0 + 1e-9, 0.01)
    lap = write_trace_csv(trace_from_arrays(t, np.full(t.size, 15.0), np.zeros(t.size),
                                            np.where(t < 0.5, 0.0, 10.0)), tmp_path / "lap.csv")
    scen = {"constant": ConstantSpeed(duration=0.5), "lap": Lap(track=str(lap))}  # shapes cached
    kw = dict(factors=("his.c_w",), scenarios=scen, quiet=True, figures=False, pairs=())
    s = sensitivity(tmp_path / "out", 3, **kw)
    assert set(s["baseline"]) == set(CLAIMS) and s["factors"] == [
        {"name": "his.c_w", "levels": ["×0.03", "×0.1", "×0.3", "×3"]}]
    assert all(len(s["verdicts"][c]["his.c_w"]) == 4 for c in CLAIMS)
    # baseline: 2 cars × 2 scenarios; each level changes the HIS only (passive runs shared)
    assert s["runs_total"] == 4 + 4 * 2 and s["runs_computed"] == 12
    again = sensitivity(tmp_path / "out", 3, **kw)
    assert again["runs_computed"] == 0 and again["verdicts"] == s["verdicts"]
    saved = json.loads((tmp_path / "out" / "sensitivity.json").read_text())
    assert saved["verdicts"] == s["verdicts"]
    assert (tmp_path / "out" / "sensitivity.csv").read_text().count("\n") == 7 * 5 + 1


def test_a_level_with_too_few_seeds_is_not_evaluable_and_flips_nothing(tmp_path):
    """A level whose lap runs all failed on the HIS: the lap claims are "not evaluable" there,
    the constant-speed ones keep their verdicts, no claim counts as flipped by it, and the
    table, the report and the tornado figures are still written."""
    from hics_jax.study._sensitivity import NOT_EVALUABLE, Factor, _assemble, level_claims

    rng = np.random.default_rng(0)
    x = 1.0 + 0.02 * rng.standard_normal(6)
    car = {k: x for k in ("bounce_rms", "roll_rms", "pitch_rms", "wheel_road_FL_rms")}
    his = {**car, "roll_rms": 1.5 * x}  # C2 and C6 hold, C1 holds
    failed = {k: np.full(6, np.nan) for k in car}
    good = {(s, "passive"): car for s in ("constant", "lap")} | {
        (s, "his"): his for s in ("constant", "lap")}
    bad = good | {("lap", "his"): failed}
    claims = {("baseline", 0): level_claims(good), ("f", 0): level_claims(bad),
              ("f", 1): level_claims(good)}
    assert all(c["holds"] is not None for c in claims[("baseline", 0)].values())
    fs = [Factor("f", ("broken", "fine"), lambda v, i: v)]
    res = _assemble(tmp_path, fs, claims, 6, figures=True)
    lap_claims = [c for c, claim in CLAIMS.items() if claim.scenario == "lap"]
    for cid in CLAIMS:
        want = NOT_EVALUABLE if cid in lap_claims else res["baseline"][cid]
        assert res["verdicts"][cid]["f"] == [want, res["baseline"][cid]], cid
        assert res["flipped_by"][cid] == []
    assert res["baseline"]["C6"] == "holds" and res["baseline"]["C2"] == "holds"
    assert "got 0" in claims[("f", 0)]["C5"]["not_evaluable"]
    md = (tmp_path / "sensitivity.md").read_text()
    assert f"| f | broken | {NOT_EVALUABLE} | — |" in md
    assert all((tmp_path / f).is_file() for f in res["files"] if f.endswith(".png"))
    assert sum(f.endswith(".png") for f in res["files"]) == len(CLAIMS)


# --- the readings, the reading space and its robustness shares ----------------------------


def test_a3_columns_swap_and_a_reading_that_leaves_a_unit_without_stiffness():
    import hics_jax
    from hics_jax.study._sensitivity import a3_columns

    h = hics_jax.load_setup("bs19-his")
    s = a3_columns(h, "swapped")
    assert float(s.suspension.k_p) == float(h.suspension.k_r)
    assert float(s.suspension.damper_r.rate) == float(h.suspension.damper_p.rate)
    assert a3_columns(h, "printed") is h
    with pytest.raises(InputError, match=r"his\.k_r = 0"):
        a3_columns(h, {"k_r": "k_w", "k_w": "k_r"})  # roll read from the free warp column
    with pytest.raises(InputError, match=r"his\.k_q"):
        a3_columns(h, {"k_q": "k_r"})
    with pytest.raises(InputError, match="a3_columns"):
        a3_columns(h, "sideways")


def test_readings_change_what_they_name_and_nothing_else():
    import hics_jax
    from hics_jax.study._sensitivity import (
        WARP_NONE,
        Variant,
        apply_readings,
        cell_label,
        reading_grid,
    )
    from hics_jax.study._targets import wheel_mode_targets

    v = Variant({"passive": hics_jax.load_setup("bs19-passive"),
                 "his": hics_jax.load_setup("bs19-his")}, {}, hics_jax.RoadSpec())
    w = apply_readings(v, {"aero_front_share": 0.56, "stops": "on"})
    for k in ("passive", "his"):
        assert float(w.setups[k].vehicle.aero_front_share) == 0.56
        assert float(w.setups[k].stops.gap_bump_f) == 0.025
        assert float(w.setups[k].suspension.mr_f) == float(v.setups[k].suspension.mr_f)
    m = apply_readings(v, {"warp_damping": "matched"})
    assert float(m.setups["his"].suspension.damper_w.rate) > 10 * WARP_NONE
    assert abs(wheel_mode_targets(v.setups["passive"], m.setups["his"])["wheel_warp"][
        "rel_diff"]) < 1e-6
    assert m.setups["passive"] is v.setups["passive"]
    with pytest.raises(InputError, match="stops"):
        apply_readings(v, {"stops": "half"})
    cells = reading_grid("paper")
    assert len(cells) == 32 and len({cell_label("paper", c) for c in cells}) == 32
    assert sum(cell_label("paper", c) == "baseline" for c in cells) == 1
    assert sum(cell_label("realistic", c) == "baseline" for c in reading_grid("realistic")) == 1


def _claims_at(his_scale: float, n: int = 10):
    """Synthetic per-seed data: the HIS's roll RMS ``his_scale`` times the passive car's."""
    from hics_jax.study._sensitivity import level_claims

    rng = np.random.default_rng(1)
    x = 1.0 + 0.02 * rng.standard_normal(n)
    car = {k: x for k in ("bounce_rms", "roll_rms", "pitch_rms", "wheel_road_FL_rms")}
    his = {**car, "roll_rms": his_scale * x * (1 + 0.001 * rng.standard_normal(n))}
    return level_claims({(s, "passive"): car for s in ("constant", "lap")} |
                        {(s, "his"): his for s in ("constant", "lap")})


def test_robustness_counts_shares_and_names_the_flips():
    from hics_jax.study._sensitivity import decide, robustness

    holds, fails, nan = _claims_at(1.5), _claims_at(0.7), _claims_at(1.5, n=1)
    assert decide(holds["C2"]) == "holds" and decide(fails["C2"]) == "fails"
    assert decide(nan["C2"]) == "undecided"  # not evaluable: never a verdict
    r = robustness([("baseline", holds), ("stops=on", fails), ("aero_front_share=0.44", holds),
                    ("tyre_law=exact", nan)])
    assert r["C2"]["baseline"] == "holds" and r["C2"]["points"] == 4
    assert (r["C2"]["holds"], r["C2"]["fails"], r["C2"]["undecided"]) == (0.5, 0.25, 0.25)
    assert r["C2"]["flipped_by"] == ["stops=on"]
    assert set(r) == set(CLAIMS)
    for c in r.values():
        assert c["holds"] + c["fails"] + c["undecided"] == pytest.approx(1.0)


def test_spread_power_is_the_seeds_a_ten_percent_interval_needs():
    from hics_jax._stats import paired_spread_ratio
    from hics_jax.study._sensitivity import spread_power

    rng = np.random.default_rng(3)
    p = 1.0 + 0.05 * rng.standard_normal(12)
    h = 1.0 + 0.03 * rng.standard_normal(12)
    claims = _claims_at(1.0, 12)
    ch = claims["C3"]["checks"][1]
    sp = paired_spread_ratio(p, h)
    ch.update(spread_ratio=sp.estimate, spread_ratio_ci95=[sp.lo, sp.hi])
    got = spread_power(claims, 12)["C3"]
    half = (sp.hi - sp.lo) / (2 * sp.estimate)
    assert got["rel_halfwidth"] == pytest.approx(half, abs=1e-4)
    assert got["seeds_needed"] == int(np.ceil(12 * (half / 0.10) ** 2))
    assert got["underpowered"] == (12 < got["seeds_needed"])


def test_a_unit_whose_pilot_or_every_seed_failed_is_not_evaluable(tmp_path):
    from types import SimpleNamespace

    from hics_jax.engine import METRICS
    from hics_jax.study._sensitivity import _load_unit, _unit_bytes, level_claims

    ok = {k: np.full(4, 1.0) for k in METRICS}
    pilot = SimpleNamespace(metrics=ok, status=np.zeros(4), step={"rule": "pilot failed"})
    for blob in (_unit_bytes(pilot, 4), _unit_bytes(None, 4)):
        (tmp_path / "u.npz").write_bytes(blob)
        data, _ = _load_unit(tmp_path / "u.npz")
        assert all(np.isnan(v).all() for v in data.values())
        good = {k: 1.0 + 0.01 * np.arange(4.0) for k in METRICS}
        c = level_claims({("constant", "passive"): good, ("constant", "his"): data,
                          ("lap", "passive"): good, ("lap", "his"): good})
        assert c["C1"]["holds"] is None and "got 0" in c["C1"]["not_evaluable"]
        assert c["C5"]["holds"] is not None


@pytest.mark.slow
def test_a_small_reading_grid_runs_grouped_and_reports_robustness(tmp_path, monkeypatch):
    """The realistic pair's grid cut to one aero share (4 cells): one simulate_setups call
    per scenario and road, every claim's shares over the 4 readings, the pinned JSON."""
    from hics_jax.study import _sensitivity as S

    calls = []
    real = S.simulate_setups

    def counting(setups, *a, **kw):
        calls.append(len(setups))
        return real(setups, *a, **kw)

    monkeypatch.setattr(S, "simulate_setups", counting)
    monkeypatch.setattr(S, "AERO_SHARES", (0.48,))
    t = np.arange(0.0, 1.0 + 1e-9, 0.01)
    lap = write_trace_csv(trace_from_arrays(t, np.full(t.size, 15.0), np.zeros(t.size),
                                            np.where(t < 0.5, 0.0, 10.0)), tmp_path / "lap.csv")
    scen = {"constant": ConstantSpeed(duration=0.5), "lap": Lap(track=str(lap))}
    s = sensitivity(tmp_path / "out", 3, factors=("his_reading",), scenarios=scen, quiet=True,
                    figures=False, pairs=("realistic",))
    # baseline 4 + his_reading's HIS 2; the grid: passive 2 stops, HIS 4 cells, 2 scenarios
    assert s["runs_total"] == 4 + 2 + 2 * (2 + 4)
    assert len(calls) == 2 and sum(calls) == s["runs_total"]  # one call per scenario
    rob = s["robustness"]["realistic"]
    assert set(rob) == set(CLAIMS) and len(s["reading_space"]["realistic"]) == 4
    assert s["reading_space"]["realistic"][0] == "baseline"
    for c in rob.values():
        assert {"holds", "fails", "undecided", "flipped_by"} <= set(c) and c["points"] == 4
        assert c["holds"] + c["fails"] + c["undecided"] == pytest.approx(1.0, abs=1e-3)
        assert set(c["flipped_by"]) <= set(s["reading_space"]["realistic"][1:])
    assert set(s["power"]["realistic"]) == {"C3", "C5"}
    saved = json.loads((tmp_path / "out" / "sensitivity.json").read_text())
    assert saved["robustness"] == json.loads(json.dumps(s["robustness"]))
    md = (tmp_path / "out" / "sensitivity.md").read_text()
    assert "# Robustness over the reading space" in md
    assert "## realistic: fs-realistic-passive against fs-realistic-his (4 readings)" in md
    for cid, c in rob.items():  # one row per claim: its shares, and what flips it
        part = md.split("# Robustness over the reading space")[1]
        row = next(ln for ln in part.splitlines() if ln.startswith(f"| {cid} ("))
        assert f"| {100 * c['holds']:.0f}% | {100 * c['fails']:.0f}% |" in row
        assert all(f in row for f in c["flipped_by"]) or "readings, all with" in row


def test_an_unknown_pair_is_refused_naming_the_option(capsys):
    assert main(["sensitivity", "--pairs", "paper,bogus", "--seeds", "3", "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--pairs" in err and "bogus" in err and len(err.splitlines()) == 1
