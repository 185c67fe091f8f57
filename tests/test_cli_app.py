"""The command line as a user meets it: help, version, one-line errors, JSON or tables,
warnings, exit status of failed seeds. Nothing here compiles a solve: the engine is replaced
where a command would run one."""

import argparse
import json
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import hics_jax
from hics_jax.cli import main
from hics_jax.cli._app import _one_line, build_parser

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args, env=None, timeout=60):
    e = dict(os.environ, PYTHONPATH=str(ROOT), **(env or {}))
    return subprocess.run([sys.executable, "-m", "hics_jax.cli", *args], capture_output=True,
                          text=True, env=e, timeout=timeout)


def subparsers():
    parser, _ = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_help_is_fast_and_does_not_import_jax():
    walls = []
    for _ in range(3):  # the best of three: the machine may be busy with other work
        t0 = time.perf_counter()
        r = run_cli("--help")
        walls.append(time.perf_counter() - t0)
        assert r.returncode == 0 and "usage: hics" in r.stdout
    # The speed itself is a benchmark's (0.23 s idle; importing JAX alone takes 1 s); what a
    # test can hold on a busy machine is the reason for it, that JAX stays unloaded (below),
    # and a bound no JAX import could meet on a loaded box.
    assert min(walls) < 5.0, walls
    code = ("import sys; from hics_jax.cli import main; main(['simulate', '--help']); "
            "print('JAX', 'jax' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=60)
    assert r.stdout.strip().endswith("JAX False"), r.stdout[-200:]


def test_version(capsys):
    assert main(["--version"]) == 0
    out = capsys.readouterr().out.strip()
    assert out == f"hics {hics_jax.__version__}"


def test_top_level_help_describes_the_tool_not_the_module(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "entry point" not in out and "``" not in out
    assert "Formula Student" in out and "--max-memory" in out and "Exit status" in out


def test_every_argument_has_help_and_options_show_their_default():
    for name, p in subparsers().items():
        for a in p._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            assert a.help, (name, a.option_strings or a.dest)
        text = p.format_help()
        assert "%%" not in text and "%(" not in text, name
        formatter = p._get_formatter()
        for a in p._actions:  # an option with a default (0 included) says it
            if (a.option_strings and a.default is not None and a.default is not False
                    and a.default != argparse.SUPPRESS):
                assert "default" in formatter._get_help_string(a), (name, a.option_strings)
    compare = subparsers()["compare"].format_help()
    assert "95% intervals" in " ".join(compare.split())
    simulate = " ".join(subparsers()["simulate"].format_help().split())
    assert "constant speed, m/s (default: 25.0)" in simulate
    assert "constant-speed run length, s (default: 24.0)" in simulate
    assert "index of the first road seed (default: 0)" in simulate


@pytest.mark.parametrize(("message", "line"), [
    ("argument --seeds: --seeds: must be >= 1, got 0", "--seeds: must be >= 1, got 0"),
    ("argument --dt: invalid float value: 'x'", "--dt: invalid float value: 'x'"),
    ("the following arguments are required: SETUP", "simulate: the following arguments are "
                                                    "required: SETUP"),
])
def test_argparse_messages_name_the_option_once(message, line):
    assert _one_line(message, "hics simulate") == line


def test_error_lines_say_their_prefix_once(capsys):
    assert main(["simulate", "bs19-his", "--seeds", "0"]) == 2
    assert capsys.readouterr().err == "hics: error: --seeds: must be >= 1, got 0\n"
    assert main(["simulate", "bs19-his", "--speed", "fast"]) == 2
    err = capsys.readouterr().err
    assert err == "hics: error: --speed: expected a number, got 'fast'\n"
    assert main(["simulate"]) == 2
    err = capsys.readouterr().err
    assert err.count("hics") == 1 and err.count("\n") == 1


def test_resume_and_overwrite_together_are_refused(tmp_path, capsys):
    study = tmp_path / "s.toml"
    study.write_text('setups = ["bs19-his"]\nseeds = 2\n[[scenario]]\ntype = "constant"\n'
                     'duration = "1 s"\n')
    assert main(["sweep", str(study), "--out", str(tmp_path / "o"), "--resume",
                 "--overwrite"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--resume" in err[0] and "--overwrite" in err[0], err
    assert not (tmp_path / "o").exists()
    from hics_jax.sweep import load_study, run_sweep

    with pytest.raises(hics_jax.InputError, match="resume, overwrite: give one"):
        run_sweep(load_study(study), tmp_path / "o", resume=True, overwrite=True)


def test_json_only_with_json_tables_otherwise(capsys):
    assert main(["spectral", "bs19-his-linear", "--duration", "4"]) == 0
    out = capsys.readouterr().out
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)
    assert "bounce" in out and "std, stationary" in out
    assert main(["spectral", "bs19-his-linear", "--duration", "4", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["metrics"]["bounce_std"] > 0
    from hics_jax.cli import _sweep

    text = _sweep.render({"out": "o", "units_computed": 3, "units_skipped": 1,
                          "units_total": 4, "wall_time_s": 2.0, "results": "o/results.nc",
                          "points": 2, "failed_points": 0, "failed_seeds": 0})
    assert text.startswith("sweep in o: 3 units computed") and "{" not in text
    # every command renders a table (its own, or the plain key: value form), never JSON
    for name, mod in build_parser()[1].items():
        assert hasattr(mod, "render") or name in ("reproduce",), name


def fake_results(status):
    from hics_jax.engine import Results

    status = np.asarray(status)
    n = status.size
    ok = status == 0
    metric = np.where(ok, 0.01, np.nan)
    return Results(setup_name="bs19-his", model="his", scenario={"type": "constant"},
                   seeds=np.arange(n), master_seed=0,
                   metrics={"bounce_rms": metric, "roll_rms": metric}, status=status,
                   solver="lawson4")


@pytest.mark.parametrize(("status", "rc"), [([3, 3, 1, 2], 1), ([0, 3, 0, 1], 0),
                                            ([0, 0, 0, 0], 0)])
def test_failed_seeds_set_the_exit_status(monkeypatch, capsys, status, rc):
    """Every seed failed: exit 1 with one line saying why; some: a count on stderr."""
    monkeypatch.setattr(hics_jax, "simulate", lambda *a, **k: fake_results(status))
    assert main(["simulate", "bs19-his", "--seeds", "4", "--duration", "1", "--json"]) == rc
    captured = capsys.readouterr()
    payload = json.loads(captured.out)
    n_failed = sum(s != 0 for s in status)
    assert payload["n_failed"] == n_failed
    assert payload["failures"] == {"solver_failed": status.count(1),
                                   "non_finite": status.count(2), "diverged": status.count(3)}
    err = captured.err.strip().splitlines()
    if n_failed == 4:
        assert err == ["hics: error: all 4 seeds failed (solver failed 1, non finite 1, "
                       "diverged 2); no metric could be computed"], err
    elif n_failed:
        assert err == [f"hics: warning: {n_failed} of 4 seeds failed (solver failed 1, "
                       "diverged 1); the metrics are over the others"], err
    else:
        assert err == []
    # and the table says so too, not a crash on the null metrics
    assert main(["simulate", "bs19-his", "--seeds", "4", "--duration", "1"]) == rc
    out = capsys.readouterr().out
    assert f"({n_failed} failed)" in out


def test_warnings_are_one_hics_line_each_once(monkeypatch, capsys):
    import hics_jax.models as models

    real = models.modes

    def noisy(setup):
        for _ in range(3):
            warnings.warn("overflow encountered in multiply", RuntimeWarning, stacklevel=1)
        warnings.warn("[his] k_p: 2e9 N/m lies outside the typical range", UserWarning,
                      stacklevel=1)
        return real(setup)

    monkeypatch.setattr(models, "modes", noisy)
    assert main(["modes", "bs19-his", "--json"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2, err
    assert err[0].startswith("hics: warning: numerical: overflow encountered in multiply (in ")
    assert err[1] == "hics: warning: [his] k_p: 2e9 N/m lies outside the typical range"


def test_road_file_with_several_seeds_is_refused(capsys):
    csv = ROOT / "examples" / "roads" / "survey_class_b.csv"
    assert main(["simulate", "bs19-his", "--road-file", str(csv), "--seeds", "4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hics: error: --seeds:") and "one seed" in err[0]


def test_physical_option_ranges_refused_naming_the_option(capsys):
    for argv, opt in ((["simulate", "bs19-his", "--dt", "1e-30"], "--dt"),
                      (["simulate", "bs19-his", "--speed", "1e9"], "--speed"),
                      (["event", "bs19-his", "--event", "bump", "--threshold", "3"],
                       "--threshold"),
                      (["simulate", "bs19-his", "--rtol", "0"], "--rtol")):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"hics: error: {opt}:"), err


def test_numerical_warnings_name_the_study_run_they_came_from(monkeypatch, capsys):
    """hics sensitivity let raw RuntimeWarnings through with source lines and no factor."""
    import sys as _sys

    import hics_jax.study as sens  # the command calls the study's public name

    def fake(out, seeds, **kw):
        _sys.stderr.write("[sensitivity] run 3/40: bs19-his c_r x3 on constant, class A\n")
        warnings.warn("overflow encountered in square", RuntimeWarning, stacklevel=1)
        return {"process_id": 0, "runs_computed": 1}

    monkeypatch.setattr(sens, "sensitivity", fake)
    assert main(["sensitivity", "--seeds", "3", "--out", "x"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0] == "[sensitivity] run 3/40: bs19-his c_r x3 on constant, class A"
    assert len(err) == 2 and err[1].startswith("hics: warning: numerical: overflow encountered "
                                               "in square (in ")
    assert err[1].endswith(", during sensitivity run 3/40: bs19-his c_r x3 on constant, "
                           "class A)"), err[1]


def test_failed_seed_counts_per_run():
    from hics_jax.cli._app import _failed_seeds

    assert _failed_seeds({"n_failed": 4, "seeds": 4}).startswith("all 4 seeds failed")
    assert _failed_seeds({"n_failed": {"a": 4, "b": 4}, "seeds": 4}).startswith("all 4")
    assert _failed_seeds({"n_failed": {"a": 4, "b": 0}, "seeds": 4}) is None  # a warning only
    assert _failed_seeds({"n_failed": 0, "seeds": 4}) is None
    assert _failed_seeds({"n_failed": 8, "n_seed_runs": 8, "seeds": 2}).startswith("all 8")
    assert _failed_seeds({"seeds": 4}) is None


@pytest.mark.slow
def test_a_real_run_whose_every_seed_fails_exits_1(tmp_path, capsys):
    """A spring of 1e14 N/m (inside the physical range, far outside the typical one): the
    solver cannot follow it, every seed fails, and the command says so and exits 1."""
    from hics_jax._config import config_dir

    text = (config_dir() / "bs19-passive.toml").read_text()
    assert 'k_f = "7138 N/m"' in text
    p = tmp_path / "stiff.toml"
    p.write_text(text.replace('k_f = "7138 N/m"', 'k_f = "1e14 N/m"'))
    rc = main(["simulate", str(p), "--seeds", "2", "--duration", "0.3", "--json"])
    captured = capsys.readouterr()
    payload = json.loads(captured.out)
    assert rc == 1 and payload["n_failed"] == 2
    assert all(v["mean"] is None for v in payload["metrics"].values())
    err = captured.err.strip().splitlines()
    assert err[0].startswith("hics: warning: ") and "k_f" in err[0]  # the typical range
    assert err[-1].startswith("hics: error: all 2 seeds failed (") and err[-1].endswith(
        "no metric could be computed"), err
