"""hics sweep's refusals that need no solve: a changed study names the first differing path
and both values; --resume with --overwrite is refused."""

import json

from hics_jax.cli import main
from hics_jax.sweep import load_study
from hics_jax.sweep._digest import describe_change, first_difference

STUDY = """
name = "grid"
setups = ["bs19-his"]
seeds = 2
[[scenario]]
type = "constant"
duration = "1 s"
[grid]
k_b = ["300 N/mm", "324 N/mm", "400 N/mm", "{last}"]
"""


def started(tmp_path, last="450 N/mm"):
    """A study file and an out folder whose manifest says a sweep of it started."""
    path = tmp_path / "study.toml"
    path.write_text(STUDY.format(last=last))
    study = load_study(path)
    out = tmp_path / "out"
    (out / "chunks").mkdir(parents=True)
    (out / "manifest.json").write_text(json.dumps(
        {"digest": study.digest, "name": study.name, "parts": study.parts}))
    return path, out


def test_changed_grid_value_names_its_path_and_both_values(tmp_path, capsys):
    path, out = started(tmp_path)
    path.write_text(STUDY.format(last="460 N/mm"))  # a one-value edit
    assert main(["sweep", str(path), "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "study changed since the sweep started (points[3][0]: 450000.0 N/m -> " \
           "460000.0 N/m)" in err[0], err[0]
    assert "--overwrite" in err[0]


def test_long_values_are_cut_where_they_differ():
    a = {"solver": {"method": "Lawson4(" + "x" * 80 + "rtol=1e-6)"}}
    b = {"solver": {"method": "Lawson4(" + "x" * 80 + "rtol=1e-7)"}}
    msg = describe_change(a, b)
    left, right = msg.split("(method: ", 1)[1].rstrip(")").split(" -> ")
    assert left != right and "1e-6" in left and "1e-7" in right
    assert first_difference([1, [2, 3]], [1, [2, 4]]) == ("[1][1]", 3, 4)
    assert first_difference({"a": [1]}, {"a": [1, 2]}) == ("a length", 1, 2)


def test_resume_with_overwrite_is_refused_before_anything_is_touched(tmp_path, capsys):
    path, out = started(tmp_path)
    before = sorted(p.name for p in out.rglob("*"))
    assert main(["sweep", str(path), "--out", str(out), "--resume", "--overwrite"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--resume, --overwrite: give one, not both" in err[0]
    assert sorted(p.name for p in out.rglob("*")) == before  # overwrite did not win


def test_grid_values_outside_the_physical_range_are_refused(tmp_path, capsys):
    path = tmp_path / "study.toml"
    path.write_text(STUDY.format(last="1e300 N/m"))
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "k_b" in err[0] and "physical range" in err[0], err


def test_a_sweep_over_the_memory_budget_is_refused_naming_the_study_key(tmp_path, capsys):
    path = tmp_path / "study.toml"
    path.write_text(STUDY.format(last="450 N/mm").replace('duration = "1 s"',
                                                          'duration = "20000 s"'))
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--max-memory", "2GB"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hics: error: grid chunk_size: the run needs"), err
    path.write_text(STUDY.format(last="450 N/mm").replace("seeds = 2", "seeds = 10000000"))
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--max-memory", "2GB"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hics: error: grid seeds: the run needs"), err
    assert not (tmp_path / "o").exists()
