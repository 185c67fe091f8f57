"""Sizes are bounded: every run whose memory grows with a number the user typed is estimated
before anything is allocated, and refused over the budget with one line naming the option."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hics_jax import InputError
from hics_jax._constants import SIDE_BY_SIDE_ROAD_BYTES
from hics_jax.cli import _budget, main
from hics_jax.cli._app import build_parser
from hics_jax.cli._limits import (
    ENV,
    Budget,
    format_size,
    machine_memory,
    parse_size,
    road_bytes,
)

ROOT = Path(__file__).resolve().parents[1]


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hics: error: "), err
    return err[0]


@pytest.mark.parametrize(("text", "n"), [("2GB", 2 * 10**9), ("512 MiB", 512 * 2**20),
                                         ("4g", 4 * 10**9), ("1e9", 10**9), ("3 KiB", 3072)])
def test_sizes_parse(text, n):
    assert parse_size(text) == n


@pytest.mark.parametrize("text", ["", "lots", "-1GB", "0", "1 parsec", "nan", "1e400"])
def test_bad_sizes_refused_naming_the_option(text, capsys):
    with pytest.raises(InputError, match="--max-memory"):
        parse_size(text)
    assert main(["road", "--length", "10", "--max-memory", text]) == 2
    assert "--max-memory" in one_error_line(capsys)


def test_budget_defaults_to_half_the_machine_and_obeys_env_and_option(monkeypatch):
    monkeypatch.delenv(ENV, raising=False)
    b = Budget.resolve()
    assert b.bytes == int(0.5 * machine_memory()) and "50%" in b.source
    assert 2**28 < machine_memory() < 2**50
    monkeypatch.setenv(ENV, "3GB")
    assert Budget.resolve() == Budget(3 * 10**9, ENV)
    assert Budget.resolve("1GB") == Budget(10**9, "--max-memory")  # the option wins


@pytest.mark.parametrize(("argv", "option"), [
    # the cases: OOM-killed at 24 GB, 9.6 GB in 90 s, MemoryError exit 1 (1.83 TiB)
    (["event", "bs19-his", "--event", "bump", "--at", "1e7"], "--at"),
    (["simulate", "bs19-his", "--duration", "1e5", "--seeds", "2", "--max-memory", "4GB"],
     "--duration"),
    (["simulate", "bs19-his", "--duration", "5e5"], "--duration"),
    (["road", "--length", "1e9"], "--length"),
    (["road", "--length", "1000", "--dx", "1e-9"], "--dx"),
    (["event", "bs19-his", "--event", "step", "--duration", "1e6"], "--duration"),
    (["compare", "bs19-his", "bs19-passive", "--duration", "9e5"], "--duration"),
    (["simulate", "bs19-his", "--seeds", "100000000000"], "--seeds"),
    (["lap", "bs19", "--ds", "1e-9"], "--ds"),
    (["optimize", "bs19-his", "--duration", "9e5"], "--duration"),
])
def test_over_budget_refused_before_allocating(argv, option, capsys):
    t0 = time.perf_counter()
    assert main(argv) == 2
    line = one_error_line(capsys)
    assert line.startswith(f"hics: error: {option}: the run needs about "), line
    assert "over the budget of" in line and "--max-memory" in line
    assert time.perf_counter() - t0 < 5.0


def test_durations_beyond_the_physical_range_are_refused(capsys):
    """``--duration 1e9`` (the issue's MemoryError, exit 1) is outside the range outright."""
    for cmd in (["simulate", "bs19-his"], ["spectral", "bs19-his"],
                ["event", "bs19-his", "--event", "bump"]):
        assert main([*cmd, "--duration", "1e9"]) == 2
        line = one_error_line(capsys)
        assert line == "hics: error: --duration: must be a finite number in (0, 1e+06] s, " \
                       "got '1e9'", line


def test_budget_from_the_environment_is_named(monkeypatch, capsys):
    monkeypatch.setenv(ENV, "1GB")
    assert main(["road", "--length", "1e6"]) == 2  # 2e7 nodes, some 5 GB
    line = one_error_line(capsys)
    assert "--length" in line and f"({ENV})" in line and "953.7 MiB" in line


def test_event_at_1e7_exits_2_fast_and_small():
    """The issue's case that the OOM killer took at 24 GB: now < 2 s and < 500 MB."""
    code = ("import resource, sys, time\n"
            "t0 = time.perf_counter()\n"
            "from hics_jax.cli import main\n"
            "rc = main(['event', 'bs19-his', '--event', 'bump', '--at', '1e7'])\n"
            "hwm = [line.split()[1] for line in open('/proc/self/status')"
            " if line.startswith('VmHWM:')]\n"
            "print(rc, time.perf_counter() - t0,"
            " hwm[0] if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop(ENV, None)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=60)
    wall = time.perf_counter() - t0
    rc, _inside, rss_kb = r.stdout.split()
    assert rc == "2", r.stderr
    assert r.stderr.startswith("hics: error: --at: the run needs about ")
    assert r.stderr.count("\n") == 1
    assert wall < 2.0, wall  # the whole process, interpreter start included
    # the kernel's high-water mark of this process's own memory (getrusage's would include
    # the pytest process it was forked from)
    assert int(rss_kb) * 1024 < 500 * 2**20, rss_kb


def test_a_smaller_chunk_is_chosen_where_it_fits(capsys):
    """Seeds can run a few at a time: the chunk is lowered rather than the run refused."""
    args = build_parser()[0].parse_args(
        ["simulate", "bs19-his", "--duration", "2000", "--seeds", "64", "--max-memory", "2GB"])
    _budget.check(args)
    per_seed = road_bytes(25 * 2000 + 10, 0.05, 1)
    assert 1 <= args.chunk_size < 64
    assert 600 * 2**20 + args.chunk_size * per_seed <= 2e9
    assert 600 * 2**20 + (args.chunk_size + 1) * per_seed > 2e9 - 64 * 2048
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"hics: warning: --chunk-size: lowered from 64 to {args.chunk_size} so that "
                   "a chunk's roads fit the memory budget"]
    # and the paper's runs are left alone
    args = build_parser()[0].parse_args(["simulate", "bs19-his", "--seeds", "1000"])
    _budget.check(args)
    assert args.chunk_size == 256 and capsys.readouterr().err == ""


def test_a_pair_counts_both_cars_roads_where_they_run_side_by_side(monkeypatch, capsys):
    """``hics compare`` solves its two cars in two threads on a CPU of two cores or more,
    each with a chunk of roads of its own: the estimate counts both, and refuses a pair whose
    one car alone would fit."""
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    length = 25.0 * 400 + 10  # 400 s at 25 m/s, 2 seeds: 2 x 87.5 MiB of roads
    roads = road_bytes(length, 0.05, 2)
    assert roads < SIDE_BY_SIDE_ROAD_BYTES
    fixed = 600 * 2**20 + 2 * 2 * 2048
    budget = str(int(fixed + 1.5 * roads))  # room for one car's roads, not for two
    argv = ["compare", "bs19-his", "bs19-passive", "--duration", "400", "--seeds", "2",
            "--max-memory", budget]
    with pytest.raises(InputError, match=r"--duration: .*2 cars side by side"):
        _budget.check(build_parser()[0].parse_args(argv))
    argv[-1] = str(int(fixed + 2.01 * roads))
    _budget.check(build_parser()[0].parse_args(argv))  # both fit
    # one core: one car at a time, and one car's roads are the estimate
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)
    argv[-1] = budget
    _budget.check(build_parser()[0].parse_args(argv))
    assert capsys.readouterr().err == ""


def test_estimate_is_an_upper_bound_of_a_measured_run():
    """``hics road --length 1e5`` (2e6 nodes) peaked at 0.61 GB of resident memory, and
    ``hics simulate bs19-passive --seeds 1`` at 0.78 GB with ``--duration 4000`` (1e5 m of
    road) and 1.17 GB with ``--duration 8000``: 196 B per road node. The estimates are above
    each, within a factor of two, and grow faster than the measured runs."""
    from hics_jax.cli._limits import BASE_BYTES, ROAD_FILE_NODE_BYTES

    road = BASE_BYTES + 1.25 * 2e6 * ROAD_FILE_NODE_BYTES
    assert 0.61e9 < road < 2 * 0.61e9
    measured = {4000: 0.78e9, 8000: 1.17e9}
    est = {d: BASE_BYTES + road_bytes(25 * d + 10, 0.05, 1) for d in measured}
    for d in measured:
        assert measured[d] < est[d] < 2 * measured[d], d
    slope = (measured[8000] - measured[4000]) / 2e6
    assert (est[8000] - est[4000]) / 2e6 > slope  # per node, so large runs stay bounded
    assert format_size(est[4000]) == "1.0 GiB"


def test_a_slow_event_run_blames_the_speed(capsys, monkeypatch):
    # found by the fuzz: a crawl past the event lasts for hours, so the estimate is over the
    # budget because of --speed (raise it), not --at, whose value is the default
    from hics_jax.cli import main

    monkeypatch.setenv("HICS_MAX_MEMORY", "2GB")
    assert main(["event", "bs19-his", "--event", "bump", "--speed=0.001", "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hics: error: --speed: the run needs about") and "raise --speed" in err
