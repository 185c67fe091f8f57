"""Smoke tests of the maintained benchmark scripts (issue 6: "a smoke test in CI keeps the
scripts working").

Each maintained script runs end to end on a tiny case (a few seeds, half a second of road,
one rung of a ladder), so that a change of the engine that breaks a script fails here and
not at the next measurement; and every one of them reaches the engine through its public
names only. The archived studies (``archive/``) are history and are not run.

Part of the default ``pytest`` run (pyproject's ``testpaths``), so CI runs it; numba and scipy
come with the ``test`` extra. The runs that compile a solve are in the slow tier.
"""

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("numba")
pytest.importorskip("scipy")

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

MAINTAINED = ("_problem.py", "_machine.py", "default_race.py", "peers_equal_accuracy.py",
              "default_scaling.py", "grad_adjoints.py", "compile_cost.py", "cli_second_call.py",
              "gpu.py", "setups_batched.py", "sensitivity_wall.py", "laptime_lltd.py",
              "laptime_fixed_point.py", "laptime_compare.py", "laptime_anderson.py",
              "laptime_optimize.py", "test_smoke.py")
# The public surface a benchmark may use: these packages' ``__init__`` names.
PUBLIC = {"hics_jax", "hics_jax.engine", "hics_jax.models", "hics_jax.inputs", "hics_jax.laptime",
          "hics_jax.study", "hics_jax.optimize"}


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _is_subpackage(name: str) -> bool:
    return (ROOT / "hics_jax" / name).is_dir() or (ROOT / "hics_jax" / f"{name}.py").exists()


def _code_in_strings(tree) -> list:
    out = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                and "hics_jax" in node.value and "import" in node.value):
            try:
                out.append(ast.parse(node.value))
            except SyntaxError:  # prose, not code
                pass
    return out


def private_uses(source: str, strings: bool = True) -> list[str]:
    """Every private or non-public name of ``hics_jax`` that ``source`` reaches: a private
    module or name imported, a subpackage outside :data:`PUBLIC`, or a private attribute of
    a ``hics_jax`` module it bound. With ``strings``, code held in a string (a child
    process's script) counts too."""
    trees = [ast.parse(source)]
    if strings:
        trees += _code_in_strings(trees[0])
    found, aliases = [], set()
    for tree in trees:
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] != "hics_jax":
                        continue
                    if a.name not in PUBLIC:
                        found.append(f"import {a.name}")
                    aliases.add(a.asname or a.name.split(".")[0])
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("hics_jax"):
                if node.module not in PUBLIC:
                    found.append(f"from {node.module}")
                    continue
                for a in node.names:
                    full = f"{node.module}.{a.name}"
                    if _is_private(a.name):
                        found.append(f"from {node.module} import {a.name}")
                    elif node.module == "hics_jax" and _is_subpackage(a.name):
                        if full not in PUBLIC:
                            found.append(f"from hics_jax import {a.name}")
                        aliases.add(a.asname or a.name)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and _is_private(node.attr):
                root = node.value
                while isinstance(root, ast.Attribute):
                    root = root.value
                if isinstance(root, ast.Name) and root.id in aliases:
                    found.append(f"{ast.unparse(node)}")
    return found


def test_the_check_finds_private_names():
    bad = ("from hics_jax.engine import _simulate as S\n"
           "from hics_jax.engine._accuracy import whole_step\n"
           "import hics_jax as h\nfrom hics_jax import engine as E, cli\n"
           "h.engine._core\nE._road_key\n"
           "ONE = 'from hics_jax.models._damper import damper_force'\n")
    assert private_uses(bad) == [
        "from hics_jax.engine import _simulate", "from hics_jax.engine._accuracy",
        "from hics_jax import cli", "h.engine._core", "E._road_key",
        "from hics_jax.models._damper"]
    ok = "import hics_jax as h\nfrom hics_jax.engine import Executor, whole_step\nh.__version__\n"
    assert private_uses(ok) == []


@pytest.mark.parametrize("script", MAINTAINED)
def test_maintained_scripts_use_only_public_names(script):
    # this file's own strings hold the check's counter-examples
    assert private_uses((HERE / script).read_text(), strings=script != "test_smoke.py") == []


def test_gpu_sh_runs_the_maintained_script():
    text = (HERE / "gpu.sh").read_text()
    assert "benchmarks/gpu.py" in text and "hics_jax." not in text
    subprocess.run(["bash", "-n", str(HERE / "gpu.sh")], check=True)


def test_machine_reads_a_peak_and_a_high_water_mark():
    import _machine as T

    m = T.machine()
    assert m["cores"] >= 1 and m["clock_ghz"] > 0 and m["simd_f64_lanes"] in (2, 4, 8)
    assert m["peak_flops"] == pytest.approx(
        m["cores"] * m["clock_ghz"] * 1e9 * m["simd_f64_lanes"] * m["fma"])
    T.reset_hwm()
    assert T.hwm_mib() > 10  # a Python process with JAX loaded holds more than 10 MiB


# The peers take the engine's a-priori RK4 step (2 ms passive, 0.68 ms HIS), not the
# default's measured step: the check is of arithmetic, not of step choice.
def a_priori():
    import hics_jax as h

    return h.SolverConfig(method="rk4", metric_tol=None)


@pytest.mark.slow
def test_peers_match_engine_short():
    """The NumPy and Numba vector fields are the engine's (0.5 s, 2 seeds, both models, and
    the linear damper law)."""
    import _problem as P
    import numpy as np

    import hics_jax as h

    for name in ("bs19-passive", "bs19-his", "bs19-passive-linear"):
        prob = P.export_model(name, duration=0.5)
        road = P.export_roads(prob, [0, 1])
        e = P.engine_metrics(h.simulate(P.bench_setup(name), h.ConstantSpeed(duration=0.5),
                                        seeds=2, devices=1, solver=a_priori()))
        # Same RK4 on the same uniform steps: rounding only (3e-12 worst, a std metric). The
        # HIS's stable step does not divide 0.5 s, so this also checks that both take whole
        # steps of the duration.
        assert np.max(np.abs(P.numba_run(prob, road) / e - 1)) < 1e-10
        # the one-metric peer keeps the bounce's two metrics, the same numbers
        one = P.numba_run(prob, road, metrics="bounce")
        assert one.shape == (2, 2) and np.max(np.abs(one / e[:, :2] - 1)) < 1e-10
        sp, _ = P.scipy_seed(prob, road, 0, 1e-9)
        assert np.max(np.abs(sp / e[0] - 1)[P.RMS_COLS]) < 1e-4


def _last_json(text: str) -> dict:
    return json.loads(text.strip().splitlines()[-1])


@pytest.mark.slow
def test_default_race_smoke(capsys):
    """The race on 4 seeds of 0.5 s: the engine's two calls, its roads and solve timed apart
    through the public Executor, the Numba peer and one alternating pair, and the gradient."""
    import default_race as R

    R.main(["--seeds", "4", "--duration", "0.5", "--models", "bs19-passive-linear",
            "--grad-seeds", "2", "--numba", "--pairs", "1"])
    out = _last_json(capsys.readouterr().out)["models"]["bs19-passive-linear"]
    assert out["solver"] == "linear-rk4" and out["step"]["rule"] == "pilot"
    assert out["step"]["error"] <= out["step"]["tolerance"]
    assert out["seeds_per_s"] > 0 and out["solve_seeds_per_s"] > 0 and out["roads_s"] > 0
    # a chunk's solve alone is faster than the whole second call (pilot and checks aside,
    # that call also generates the roads and finalises the results)
    assert out["solve_s"] < out["second_call_s"]
    assert out["numba"]["seeds_per_s"] > 0
    assert out["paired"]["ratio_wall"]["n"] == 1
    assert out["forward_s"] > 0 and out["value_and_grad_s"] > 0


@pytest.mark.slow
def test_peers_equal_accuracy_smoke(capsys):
    """One rung of each ladder on one seed of 0.5 s: every contender that meets the bar is
    timed there, and the engine's default holds 0.1% against the Dopri8 reference."""
    import peers_equal_accuracy as Q

    Q.main(["--duration", "0.5", "--seeds", "0", "--batch", "2", "--models", "bs19-passive",
            "--scipy", "RK45", "--diffrax", "tsit5", "--rtols", "1e-6"])
    res = _last_json(capsys.readouterr().out)["models"]["bs19-passive"]
    for peer in ("scipy RK45", "diffrax tsit5"):
        assert res[peer]["rtol"] == 1e-6 and res[peer]["error"] <= Q.BAR, (peer, res[peer])
        assert res[peer]["seeds_per_s"] > 0
    assert res["engine default"]["error"] <= Q.BAR and res["engine default"]["solver"] == "rk4"


@pytest.mark.slow
def test_default_scaling_smoke(tmp_path):
    """One batch of 2 seeds of 0.5 s on one device, in the script's own child process, with
    the FLOPs of one ``linear-rk4`` step; and one vector-field evaluation's FLOPs here."""
    import _problem as P
    import default_scaling as D

    out = tmp_path / "scaling.json"
    D.main(["--models", "bs19-passive-linear", "--devices", "1", "--batches", "2",
            "--min-seeds", "2", "--duration", "0.5", "--out", str(out)])
    (run,) = json.loads(out.read_text())["runs"]
    assert run["solver"] == "linear-rk4" and run["devices"] == 1
    assert run["batches"]["2"]["ok"] == 2 and run["batches"]["2"]["peak_rss_mib"] > 0
    flops = run["flops"]
    assert flops["per_seed"] == pytest.approx(flops["per_step"] * flops["steps_per_seed"])
    # per seed, not per batch: one step of a 14-state linear map and its inputs is some
    # thousands of FLOPs, not none and not a batch's worth
    assert 1e3 < flops["per_step"] < 1e5
    field = D._field_flops(P.bench_setup("bs19-passive"), B=4)
    assert 1e2 < field < 1e5


@pytest.mark.slow
def test_grad_adjoints_smoke(capsys):
    """The forward and its gradient with a checkpoint at every step, at a step the engine
    rounds to whole steps of the duration (0.0049 s of 0.2 s: 41 steps of 4.878 ms)."""
    import grad_adjoints as G

    G.main(["bs19-passive", "0.0049", "rk4", "--duration", "0.2", "--repeats", "1"])
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert "every step" in line and "dt 4.878 ms" in line, line
    ratio = float(line.split(" ratio ")[1].split()[0])
    assert ratio > 0


@pytest.mark.slow
def test_compile_cost_smoke(tmp_path):
    """One forward program built in a fresh process, its lowering and compile timed."""
    import compile_cost as C

    out = tmp_path / "compile.json"
    C.main(["--setups", "bs19-passive", "--programs", "forward", "--out", str(out)])
    (row,) = json.loads(out.read_text())["rows"]
    assert row["method"] == "rk4" and row["program"] == "forward"
    assert row["lower_s"] > 0 and row["compile_s"] > 0 and row["stablehlo_chars"] > 1000


@pytest.mark.slow
def test_cli_second_call_smoke(tmp_path):
    """Two ``hics simulate`` calls on one cache: the second takes the step the first chose."""
    import cli_second_call as L

    out = tmp_path / "cli.json"
    L.main(["--models", "bs19-passive", "--seeds", "2", "--duration", "0.5", "--out", str(out)])
    run = json.loads(out.read_text())["runs"]["bs19-passive"]
    assert run["first"]["step"]["step"] == run["second"]["step"]["step"]
    assert run["first"]["wall_s"] > 0 and run["second"]["wall_s"] > 0


@pytest.mark.slow
def test_gpu_smoke_on_any_device(tmp_path):
    """``SMOKE=1 bash benchmarks/gpu.sh``: the GPU script's harness on 4 seeds of 0.5 s, float32,
    on whatever device JAX has."""
    out = tmp_path / "gpu.json"
    env = os.environ | {"SMOKE": "1", "PY": sys.executable, "OUT": str(out)}
    subprocess.run(["bash", str(HERE / "gpu.sh")], env=env, check=True, timeout=300,
                   capture_output=True, text=True)
    (row,) = json.loads(out.read_text())["rows"]
    assert row["model"] == "bs19-passive" and row["dtype"] == "float32" and row["seeds"] == 4
    assert row["failed"] == 0 and row["seeds_per_s"] > 0
