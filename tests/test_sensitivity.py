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
    kw = dict(factors=("his.c_w",), scenarios=scen, quiet=True, figures=False)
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
    lap_claims = [c for c, (scen, _) in CLAIMS.items() if scen == "lap"]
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
