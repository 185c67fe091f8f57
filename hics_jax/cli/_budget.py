"""Each command's memory estimate, from the numbers on its command line, before any allocation.

A run over the budget (:class:`hics_jax._limits.Budget`) is refused with one line that names
the option to lower, the estimate and the budget. Where a smaller seed chunk would fit, the
chunk is lowered instead (``--chunk-size``), with a warning. Estimates count the arrays that
grow with the user's numbers (road tables, saved histories, per-seed results); see
docs/limits.md.
"""

from __future__ import annotations

import argparse
import math
import sys

from .._constants import SIDE_BY_SIDE_ROAD_BYTES
from .._host import usable_cores
from ._limits import (
    BASE_BYTES,
    Budget,
    history_bytes,
    road_bytes,
    road_nodes,
    seed_bytes,
)

ROAD_MARGIN = 10.0  # m of road beyond the distance driven (RoadSpec.margin)
ENGINE_DX = 0.05  # m, the random road's grid step (RoadSpec.dx)
EVENT_RATE = 1000.0  # saved samples per second of an event run


def _blame(candidates: dict[str, float]) -> str:
    """The option that grows the estimate most beyond its default (``value / default``)."""
    return max(candidates, key=lambda k: candidates[k])


def _lowest_fitting_chunk(room: float, length: float, dx: float, chunk: int) -> int | None:
    """The largest chunk up to ``chunk`` whose roads fit in ``room`` bytes, or None if one
    seed's do not."""
    one = road_bytes(length, dx, 1)
    if one > room:
        return None
    return max(1, min(chunk, int(room // one)))


def side_by_side_roads(chunk_roads: float, setups: int) -> int:
    """How many chunks of roads (each ``chunk_roads`` bytes) ``setups`` setups of one call
    hold at once: the engine solves them side by side, one thread a core, while a thread's
    roads stay under :data:`~hics_jax._constants.SIDE_BY_SIDE_ROAD_BYTES` (an upper bound:
    an accelerator runs them one after another).

    Example:
        >>> side_by_side_roads(2**30, 2), side_by_side_roads(2**20, 1)  # a GiB a thread; alone
        (1, 1)
    """
    if setups < 2 or chunk_roads > SIDE_BY_SIDE_ROAD_BYTES:
        return 1
    return max(1, min(setups, usable_cores()))


def _seed_run(args, budget: Budget, *, seeds: int, chunk_opt: str | None,
              duration_default: float = 24.0, speed_default: float = 25.0,
              setups: int = 1) -> None:
    """A Monte Carlo run of ``setups`` setups over ``seeds`` random roads at constant speed
    (or a lap)."""
    fixed = BASE_BYTES + seed_bytes(seeds) * setups
    budget.check(fixed, "--seeds", "per-seed results")
    if getattr(args, "scenario", "constant") != "constant" or getattr(args, "road_file", None):
        return  # the road is the track's or the file's: bounded by what the user wrote
    speed, duration = float(args.speed), float(args.duration)
    length = speed * duration + ROAD_MARGIN
    chunk = min(int(getattr(args, "chunk_size", None) or 256), seeds)
    at_once = side_by_side_roads(road_bytes(length, ENGINE_DX, chunk), setups)
    need = fixed + at_once * road_bytes(length, ENGINE_DX, chunk)
    if need <= budget.bytes:
        return
    if chunk_opt and chunk > 1:  # the seeds can run in smaller chunks instead
        fit = _lowest_fitting_chunk(budget.bytes - fixed, length, ENGINE_DX, chunk)
        if fit is not None:
            sys.stderr.write(f"hics: warning: {chunk_opt}: lowered from {chunk} to {fit} so "
                             "that a chunk's roads fit the memory budget\n")
            args.chunk_size = fit
            return
        need = fixed + road_bytes(length, ENGINE_DX, 1)  # one seed at a time is the least
    opt = _blame({"--duration": duration / duration_default, "--speed": speed / speed_default})
    both = f", {at_once} cars side by side" if at_once > 1 else ""
    budget.check(need, opt, f"{road_nodes(length, ENGINE_DX):.3g} road nodes a seed{both}")


def _simulate(args, budget: Budget) -> None:
    seeds = args.seeds if args.seeds is not None else (1 if args.road_file else 20)
    _seed_run(args, budget, seeds=seeds, chunk_opt="--chunk-size")


def _compare(args, budget: Budget) -> None:
    # the two cars, each with its own chunk of roads where they run side by side
    _seed_run(args, budget, seeds=args.seeds, chunk_opt=None, setups=2)


EVENT_SPEED = 10.0  # m/s: hics event's default speed


def _event(args, budget: Budget) -> None:
    from ._event import _DEFAULT_LENGTH, _metres

    at = _metres(args.at, "--at")
    dx = _metres(args.dx, "--dx")
    length = _DEFAULT_LENGTH[args.event] if args.length is None else _metres(args.length,
                                                                              "--length")
    ramp = _metres(args.ramp, "--ramp")
    for x in (at, length, ramp):
        if not (math.isfinite(x) and x >= 0):
            return  # the library refuses these with its own message
    if not (math.isfinite(dx) and dx > 0):
        return
    speed = float(args.speed)
    end = at + length + 2 * ramp
    duration = float(args.duration) if args.duration is not None else end / speed + 3.0
    road_length = speed * duration + ROAD_MARGIN
    seeds = int(args.seeds)
    n_save = duration * EVENT_RATE + 1
    roads = road_bytes(road_length, dx, seeds)
    hist = history_bytes(n_save, seeds)
    need = BASE_BYTES + roads + hist
    if need <= budget.bytes:
        return
    grow = {"--at": at / 10.0, "--length": length / 0.5, "--ramp": ramp / 0.1,
            "--dx": 0.01 / dx, "--seeds": float(seeds)}
    if args.duration is not None:
        grow["--duration"] = duration / (end / speed + 3.0)
    else:  # the run lasts until the event is passed: a slow car drives it for long
        grow["--speed"] = EVENT_SPEED / speed
    budget.check(need, _blame(grow), f"a {road_nodes(road_length, dx):.3g}-node road and "
                 f"{n_save:.3g} saved samples a seed")


def _road(args, budget: Budget) -> None:
    from ._limits import ROAD_FILE_NODE_BYTES
    from ._road import _length

    length, dx = _length(args.length, "--length"), _length(args.dx, "--dx")
    if not (math.isfinite(length) and length > 0 and math.isfinite(dx) and dx > 0):
        return  # refused by the generator, naming the option
    nodes = road_nodes(length, dx)
    opt = _blame({"--length": length / 1000.0, "--dx": 0.05 / dx})
    budget.check(BASE_BYTES + 1.25 * nodes * ROAD_FILE_NODE_BYTES, opt,
                 f"{nodes:.3g} road nodes")


def _lap(args, budget: Budget) -> None:
    ds, dt = float(args.ds), float(args.dt)
    if not (math.isfinite(ds) and ds > 0 and math.isfinite(dt) and dt > 0):
        return
    if str(args.track).lower().endswith(".csv"):
        return  # a trace: as long as its file
    try:
        from ..inputs import load_track

        distance = float(load_track(args.track).length)
    except Exception:  # a bad track: refused by the command, naming it
        return
    mesh = distance / ds
    # The time grid: a lap averages well above 5 m/s, so it is shorter than distance / 5.
    grid = distance / 5.0 / dt
    need = BASE_BYTES + 400.0 * mesh + 200.0 * grid
    opt = _blame({"--ds": 0.25 / ds, "--dt": 0.01 / dt})
    budget.check(need, opt, f"{mesh:.3g} mesh points and {grid:.3g} time steps")


def _seeds_only(args, budget: Budget, runs: int = 1) -> None:
    seeds = getattr(args, "seeds", None)
    if isinstance(seeds, int):
        budget.check(BASE_BYTES + runs * seed_bytes(seeds), "--seeds", "per-seed results")


def _optimize(args, budget: Budget) -> None:
    train, val = args.seeds or 12, args.val_seeds or 12
    budget.check(BASE_BYTES + seed_bytes(train + val),
                 "--val-seeds" if val > train else "--seeds", "per-seed results")
    if args.speed is None and args.duration is None:
        return
    speed = float(args.speed or 25.0)
    duration = float(args.duration or 8.0)
    length = speed * duration + ROAD_MARGIN
    # The gradient's solve keeps every seed of a step's batch, and its adjoint about as much.
    need = BASE_BYTES + 2.0 * road_bytes(length, ENGINE_DX, args.seeds or 12)
    opt = _blame({"--duration": duration / 8.0, "--speed": speed / 25.0,
                  "--seeds": (args.seeds or 12) / 12.0})
    budget.check(need, opt, f"{road_nodes(length, ENGINE_DX):.3g} road nodes a seed")


_ESTIMATES = {
    "simulate": _simulate,
    "compare": _compare,
    "event": _event,
    "road": _road,
    "lap": _lap,
    "optimize": _optimize,
    "laptime": _seeds_only,
    "reproduce": lambda a, b: _seeds_only(a, b, runs=16),
    "sensitivity": lambda a, b: _seeds_only(a, b, runs=400),
}


def check(args: argparse.Namespace) -> None:
    """Refuse a command whose estimated memory exceeds the budget (exit 2, one line).

    Example:
        >>> from hics_jax.cli._app import build_parser
        >>> args = build_parser()[0].parse_args(
        ...     ["event", "bs19-his", "--event", "bump", "--at", "1e7", "--max-memory", "2GB"])
        >>> check(args)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        hics_jax._errors.InputError: --at: the run needs about ... of memory (...), over the \
budget of 1.9 GiB (--max-memory); ...
    """
    budget = Budget.resolve(getattr(args, "max_memory", None))
    estimate = _ESTIMATES.get(args.command)
    if estimate is not None:
        estimate(args, budget)


def check_sweep(study, max_memory: str | None) -> None:
    """A sweep study's estimate: every seed run's results, and one chunk's roads per
    constant-speed scenario. The message names the study's key."""
    budget = Budget.resolve(max_memory)
    n_points = max(len(study.points), 1)
    runs = len(study.setups) * len(study.scenarios) * n_points * study.seeds
    budget.check(BASE_BYTES + seed_bytes(runs), f"{study.name} seeds",
                 f"the results of {runs:.3g} seed runs")
    chunk = min(study.chunk_size, study.seeds)
    for label, sc in study.scenarios:
        if not hasattr(sc, "speed"):
            continue  # a lap: the track's length, bounded by its file
        length = float(sc.speed) * float(sc.duration) + float(study.road.margin)
        need = BASE_BYTES + road_bytes(length, float(study.road.dx), chunk)
        opt = f"{study.name} scenario {label!r} duration" if chunk == 1 else \
            f"{study.name} chunk_size"
        budget.check(need, opt, f"{road_nodes(length, study.road.dx):.3g} road nodes a seed, "
                                f"{chunk} seeds a chunk")
