"""Sweeps: resumption after SIGKILL, refusal to overwrite, reproducibility across chunking and
processes (two jax.distributed processes on 127.0.0.1), and failure isolation."""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from helpers import xla_flags_with_devices

from hics_jax.cli import main
from hics_jax.sweep import assemble, load_study

STUDY = """
name = "t"
setups = ["bs19-passive", "bs19-his"]
seeds = 6
chunk_size = {chunk}
[[scenario]]
type = "constant"
duration = "0.6 s"
[grid]
mr_f = [1.8, 2.0]
"""


def write(tmp: Path, text: str, name="study.toml") -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def env_one_device():
    return dict(os.environ, XLA_FLAGS=xla_flags_with_devices(1),
                JAX_PLATFORMS="cpu")


def load(path: Path) -> xr.Dataset:
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ds.load()


def run_cli(*args, check=True):
    cmd = [sys.executable, "-m", "hics_jax.cli", "sweep", *map(str, args)]
    return subprocess.run(cmd, env=env_one_device(), capture_output=True, text=True,
                          check=check, timeout=600)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    # Run as the resumed and multi-process runs do (one CPU device per process), so that the
    # comparisons below can be bitwise.
    tmp = tmp_path_factory.mktemp("ref")
    study = write(tmp, STUDY.format(chunk=2))
    run_cli(study, "--out", tmp / "out", "--json")
    return study, tmp / "out" / "results.nc"


@pytest.mark.slow
def test_layout_and_dims(reference):
    _, path = reference
    ds = load(path)
    assert dict(ds.sizes) == {"setup": 2, "scenario": 1, "param": 2, "seed": 6}
    assert "bounce_rms" in ds and "status" in ds and "mr_f" in ds.coords
    assert (ds["status"] == 0).all()
    # The motion ratio matters to the HIS (unit strokes) and to the passive dampers.
    b = ds["bounce_std"].values
    assert not np.allclose(b[:, 0, 0], b[:, 0, 1])


@pytest.mark.slow
def test_assemble_rebuilds_the_results_from_the_chunk_files(reference, tmp_path):
    study, ref = reference
    out = tmp_path / "out"
    shutil.copytree(ref.parent, out)
    (out / "results.nc").unlink()
    assemble(load_study(study), str(out))  # a str path works as well as a Path
    xr.testing.assert_identical(load(out / "results.nc"), load(ref))


@pytest.mark.slow
def test_refuses_to_overwrite_and_checks_resume_digest(reference, tmp_path, capsys):
    study, path = reference
    out = str(path.parent)
    assert main(["sweep", str(study), "--out", out]) == 2
    other = write(tmp_path, STUDY.format(chunk=3), "other.toml")
    assert main(["sweep", str(other), "--out", out, "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "--resume" in err[0]
    assert "study changed since the sweep started (chunk_size: 2 -> 3)" in err[1]


@pytest.mark.slow
def test_sigkill_then_resume_is_bitwise_identical(reference, tmp_path):
    study, ref_path = reference
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "hics_jax.cli", "sweep", str(study), "--out", str(out)]
    proc = subprocess.Popen(cmd, env=env_one_device(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    chunks = out / "chunks"
    while time.time() < deadline:
        done = list(chunks.glob("u_*.npz")) if chunks.exists() else []
        if len(done) >= 2 or proc.poll() is not None:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_done = len(list(chunks.glob("u_*.npz")))
    assert 1 <= n_done < 12, "the kill must land mid-run"
    assert not (out / "results.nc").exists()
    summary = json.loads(run_cli(study, "--out", out, "--resume", "--json").stdout)
    assert summary["units_skipped"] == n_done
    assert summary["units_computed"] == 12 - n_done
    assert (out / "results.nc").read_bytes() == ref_path.read_bytes()


@pytest.mark.slow
def test_chunk_size_does_not_change_per_seed_results(reference, tmp_path):
    _, ref_path = reference
    study = write(tmp_path, STUDY.format(chunk=5))
    assert main(["sweep", str(study), "--out", str(tmp_path / "o")]) == 0
    a, b = load(ref_path), load(tmp_path / "o" / "results.nc")
    for k in a.data_vars:  # another batch shape may round differently (docs/solver.md: 1e-12)
        np.testing.assert_allclose(a[k].values, b[k].values, rtol=1e-12, atol=0)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_on_localhost_equal_one(reference, tmp_path):
    study, ref_path = reference
    out = tmp_path / "mp"
    port = _free_port()
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "hics_jax.cli", "sweep", str(study), "--out", str(out),
             "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--process-id",
             str(i), "--json"],
            env=env_one_device(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for i in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    s0, s1 = (json.loads(o[0]) for o in outs)
    assert s0["units_computed"] + s1["units_computed"] == 12
    assert s1["units_computed"] > 0
    assert (out / "results.nc").read_bytes() == ref_path.read_bytes()


@pytest.mark.slow
def test_diverging_point_is_flagged_and_sweep_goes_on(tmp_path, capsys):
    text = """
name = "wild"
setups = ["bs19-passive"]
seeds = 2
chunk_size = 2
[[scenario]]
type = "constant"
duration = "0.3 s"
[grid]
k_f = ["7138 N/m", "1e14 N/m"]
"""
    out = tmp_path / "o"
    assert main(["sweep", str(write(tmp_path, text)), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["failed_points"] == 1 and summary["failed_seeds"] == 2
    means = summary["point_means"]["bounce_rms"]
    assert means[0] is not None and np.isfinite(means[0]) and means[1] is None
    ds = load(out / "results.nc")
    assert (ds["status"].values[0, 0, 1] != 0).all() and (ds["status"].values[0, 0, 0] == 0).all()


# --- Hardening: what the digest hashes, a full disk, a kill during assembly -----------------
# One tiny study, run in this process so that every test below reuses one compilation.
TINY = """
name = "tiny"
setups = ["car.toml"]
seeds = 2
chunk_size = 1
[[scenario]]
type = "constant"
duration = "1 s"
[grid]
mr_f = [1.8, 2.0]
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A study over a setup file of its own (so it can be edited), and its clean result."""
    from hics_jax._config import config_dir

    tmp = tmp_path_factory.mktemp("tiny")
    (tmp / "car.toml").write_text((config_dir() / "bs19-passive.toml").read_text())
    study = write(tmp, TINY)
    assert main(["sweep", str(study), "--out", str(tmp / "ref"), "--json"]) == 0
    return tmp, study, (tmp / "ref" / "results.nc").read_bytes()


@pytest.mark.slow
def test_resume_refuses_a_setup_edited_since_the_sweep_started(tiny, tmp_path, capsys):
    tmp, study, _ = tiny
    out = tmp_path / "o"
    shutil.copytree(tmp / "ref", out)
    car = tmp / "car.toml"
    text = car.read_text()
    try:
        car.write_text(text.replace('k_f = "7138 N/m"', 'k_f = "7500 N/m"'))
        capsys.readouterr()
        assert main(["sweep", str(study), "--out", str(out), "--resume"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1
        assert "setup 'car.toml' changed since the sweep started" in err[0]
        assert "suspension.k_f: 7138.0 -> 7500.0" in err[0] and "--overwrite" in err[0]
    finally:
        car.write_text(text)
    # Put back as it was, the same folder resumes (nothing left to compute).
    assert main(["sweep", str(study), "--out", str(out), "--resume", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["units_computed"] == 0


@pytest.mark.slow
def test_digest_hashes_contents_not_paths(tiny, tmp_path):
    tmp, study, _ = tiny
    # The same car under another path is the same study ...
    (tmp_path / "car.toml").write_text((tmp / "car.toml").read_text())
    moved = write(tmp_path, TINY)
    assert load_study(moved).digest == load_study(study).digest
    # ... and a changed value of its vehicle, a scenario or the road is not.
    for text in [TINY.replace('duration = "1 s"', 'duration = "1.5 s"'),
                 TINY + '[road]\niso_class = "B"\n']:
        other = write(tmp_path, text, "other.toml")
        assert load_study(other).digest != load_study(study).digest, text
    (tmp_path / "car.toml").write_text(
        (tmp / "car.toml").read_text().replace('vehicle = "bs19"', 'vehicle = "veh.toml"'))
    from hics_jax._config import config_dir

    veh = (config_dir() / "vehicles" / "bs19.toml").read_text()
    (tmp_path / "veh.toml").write_text(veh)
    same_vehicle = load_study(moved).digest
    (tmp_path / "veh.toml").write_text(veh.replace('m = "228 kg"', 'm = "229 kg"', 1))
    assert load_study(moved).digest != same_vehicle


@pytest.mark.slow
def test_full_disk_stops_keeps_finished_chunks_and_resumes_bitwise(
        tiny, tmp_path, monkeypatch, capsys):
    import errno

    import hics_jax._io as io_mod

    _, study, ref = tiny
    out = tmp_path / "o"
    real_open, writes = open, []

    def filling_open(file, mode="r", *a, **k):
        if "w" in mode and Path(file).name.startswith(".u_"):
            writes.append(file)
            if len(writes) > 2:  # the third chunk finds the disk full
                raise OSError(errno.ENOSPC, "No space left on device")
        return real_open(file, mode, *a, **k)

    monkeypatch.setattr(io_mod, "open", filling_open, raising=False)
    capsys.readouterr()
    assert main(["sweep", str(study), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0] and "u_s0_c0_p1_k0" in err[0]
    kept = sorted(p.name for p in (out / "chunks").iterdir())
    assert kept == ["u_s0_c0_p0_k0.npz", "u_s0_c0_p0_k1.npz"]  # whole ones, no temp file
    assert not (out / "results.nc").exists()
    monkeypatch.undo()  # space is back
    assert main(["sweep", str(study), "--out", str(out), "--resume", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["units_skipped"], summary["units_computed"]) == (2, 2)
    assert (out / "results.nc").read_bytes() == ref


@pytest.mark.slow
def test_killed_during_assembly_resumes(tiny, tmp_path, monkeypatch, capsys):
    _, study, ref = tiny
    out = tmp_path / "o"

    import hics_jax._io as io_mod

    real_open = open

    def dies_half_way(file, mode="r", *a, **k):
        if "w" in mode and Path(file).name.startswith(".results.nc"):
            with real_open(file, mode, *a, **k) as fh:
                fh.write(b"\x89HDF half a file")
            raise KeyboardInterrupt  # as a kill would: nothing after this line runs
        return real_open(file, mode, *a, **k)

    monkeypatch.setattr(io_mod, "open", dies_half_way, raising=False)
    assert main(["sweep", str(study), "--out", str(out)]) == 130
    assert not (out / "results.nc").exists()  # never half a results file
    assert len(list((out / "chunks").glob("u_*.npz"))) == 4
    monkeypatch.undo()
    # Leave a killed run's temporary file behind too, as SIGKILL would.
    (out / ".results.nc.999.tmp").write_bytes(b"partial")
    assert main(["sweep", str(study), "--out", str(out), "--resume", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["units_computed"] == 0
    assert (out / "results.nc").read_bytes() == ref
    assert not list(out.glob(".*.tmp"))


def test_latin_hypercube_has_one_sample_per_stratum(tmp_path):
    text = """
setups = ["bs19-his"]
seeds = 1
[lhs]
samples = 8
seed = 3
[lhs.ranges]
k_b = ["200 N/mm", "500 N/mm"]
c_r = [1000, 3000]
"""
    s = load_study(write(tmp_path, text))
    assert s.param_names == ("k_b", "c_r") and s.points.shape == (8, 2)
    lo, hi = np.array([200e3, 1000.0]), np.array([500e3, 3000.0])
    strata = np.floor((s.points - lo) / (hi - lo) * 8).astype(int)
    for j in range(2):  # each of the 8 equal strata of each range holds exactly one sample
        assert sorted(strata[:, j]) == list(range(8))
    again = load_study(write(tmp_path, text, "again.toml"))
    np.testing.assert_array_equal(again.points, s.points)  # the seed fixes the design
    other = load_study(write(tmp_path, text.replace("seed = 3", "seed = 4"), "o.toml"))
    assert not np.array_equal(other.points, s.points)


@pytest.mark.slow
def test_full_disk_during_assembly_stops_cleanly_and_resumes(tiny, tmp_path, monkeypatch, capsys):
    import errno

    import hics_jax._io as io_mod

    _, study, ref = tiny
    out = tmp_path / "o"
    real_open = open

    def no_room_for_results(file, mode="r", *a, **k):
        if "w" in mode and Path(file).name.startswith(".results.nc"):
            raise OSError(errno.EFBIG, "File too large")  # as under `ulimit -f`
        return real_open(file, mode, *a, **k)

    monkeypatch.setattr(io_mod, "open", no_room_for_results, raising=False)
    capsys.readouterr()
    assert main(["sweep", str(study), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"hics: error: cannot write {out / 'results.nc'}: File too large "
                   "(free some space and run again; finished files are kept)"]
    assert len(list((out / "chunks").glob("u_*.npz"))) == 4
    assert not (out / "results.nc").exists() and not list(out.glob(".*.tmp"))
    monkeypatch.undo()
    assert main(["sweep", str(study), "--out", str(out), "--resume"]) == 0
    assert (out / "results.nc").read_bytes() == ref


def test_unknown_setup_in_a_study_names_the_key(tmp_path):
    """A study's bad setup entry names the study key, as every other bad entry does (found by
    test_fuzz.py's study-file property)."""
    from hics_jax import ConfigError

    with pytest.raises(ConfigError, match=r"setups: unknown setup '.*7138 kg'"):
        load_study(write(tmp_path, 'setups = ["7138 kg"]\nseeds = 2\n'))
