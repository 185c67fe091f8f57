"""Options shared by the sub-commands that run the engine."""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from dataclasses import dataclass

from .._errors import InputError


@dataclass(frozen=True)
class _FloatOption:
    """An argparse ``type=`` that reads a finite number obeying ``ok`` (an object, not a
    closure: the parser builds some hundred of these per call)."""

    name: str
    ok: Callable[[float], bool]
    rule: str

    def __call__(self, text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{self.name}: expected a number, got {text!r}") from None
        if not (math.isfinite(x) and self.ok(x)):
            msg = f"{self.name}: must be a finite number {self.rule}, got {text!r}"
            raise argparse.ArgumentTypeError(msg)
        return x


@dataclass(frozen=True)
class _IntOption:
    """An argparse ``type=`` that reads an integer of at least ``minimum``."""

    name: str
    minimum: int = 1

    def __call__(self, text: str) -> int:
        try:
            x = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{self.name}: expected an integer, got {text!r}") from None
        if x < self.minimum:
            raise argparse.ArgumentTypeError(f"{self.name}: must be >= {self.minimum}, got {x}")
        return x


def _positive(x: float) -> bool:
    return x > 0


def _nonnegative(x: float) -> bool:
    return x >= 0


def positive_float(name: str) -> _FloatOption:
    return _FloatOption(name, _positive, "> 0")


def nonnegative_float(name: str) -> _FloatOption:
    return _FloatOption(name, _nonnegative, ">= 0")


def positive_int(name: str, minimum: int = 1) -> _IntOption:
    return _IntOption(name, minimum)


@dataclass(frozen=True)
class _Between:
    lo: float
    hi: float
    lo_open: bool = True

    def __call__(self, x: float) -> bool:
        return (self.lo < x if self.lo_open else self.lo <= x) and x <= self.hi


def float_in(name: str, lo: float, hi: float, unit: str = "", lo_open: bool = True
             ) -> _FloatOption:
    """A number in ``(lo, hi]`` (``[lo, hi]`` with ``lo_open=False``): the option's physical
    range, outside which no run makes sense (docs/limits.md).

    Example:
        >>> float_in("--speed", 0, 150, "m/s")("40")
        40.0
        >>> float_in("--speed", 0, 150, "m/s")("1e9")
        Traceback (most recent call last):
        ...
        argparse.ArgumentTypeError: --speed: must be a finite number in (0, 150] m/s, got '1e9'
    """
    rule = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}] {unit}".rstrip()
    return _FloatOption(name, _Between(lo, hi, lo_open), rule)


# Physical ranges of the run options (docs/limits.md): beyond them a run means nothing (a
# Formula Student car at 150 m/s) or never ends (a fixed step of 1e-30 s).
SPEED_MAX = 150.0  # m/s
DURATION_MAX = 1e6  # s: 11 days of driving
DT_RANGE = (1e-7, 0.1)  # s, a fixed step
RTOL_RANGE = (1e-14, 0.5)


def add_run_options(p: argparse.ArgumentParser, scenario: bool = True) -> None:
    if scenario:
        p.add_argument("--scenario", choices=("constant", "lap"), default="constant",
                       help="constant speed on a straight road, or a lap of --track")
        p.add_argument("--track", default="fs-paper",
                       help="with --scenario lap: fs-paper, a track TOML or a CSV trace")
        p.add_argument("--trace-smoothing", type=float_in("--trace-smoothing", 0, 100, "s",
                                                          lo_open=False),
                       default=0.0, help="smooth a CSV trace's steps over this time, s")
        p.add_argument("--speed", type=float_in("--speed", 0, SPEED_MAX, "m/s"), default=25.0,
                       help="constant speed, m/s")
        p.add_argument("--duration", type=float_in("--duration", 0, DURATION_MAX, "s"),
                       default=24.0,
                       help="constant-speed run length, s")
    p.add_argument("--iso-class", default="A", help="ISO 8608 road class, A-H")
    p.add_argument("--road-level", choices=("upper", "geometric_mean"), default="upper",
                   help="Gd(n0): the class upper bound (Eq. 32) or its geometric mean")
    p.add_argument("--amplitudes", choices=("fixed", "rayleigh"), default="fixed",
                   help="road amplitudes: fixed (Eq. 32) or rayleigh (Gaussian)")
    p.add_argument("--master-seed", type=positive_int("--master-seed", 0), default=0,
                   help="the study's master seed (with a seed index, it fixes each road)")
    p.add_argument("--solver", default=None,
                   help="engine method (default: chosen per setup; see docs/solver.md)")
    p.add_argument("--dt", type=float_in("--dt", *DT_RANGE, "s", lo_open=False), default=None,
                   help="fixed step, s (default: chosen by the step pilot)")
    p.add_argument("--rtol", type=float_in("--rtol", *RTOL_RANGE, lo_open=False), default=None,
                   help="relative tolerance of an adaptive method (default: the method's)")
    p.add_argument("--metric-tol", type=float_in("--metric-tol", 0, 0.5), default=None,
                   help="relative accuracy of the RMS/std metrics the step is chosen for "
                        "(default 1e-3)")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64",
                   help="floating-point precision of the solve")
    p.add_argument("--chunk-size", type=positive_int("--chunk-size"), default=256,
                   help="seeds per compiled batch; bounds memory (lowered to fit "
                        "--max-memory)")
    p.add_argument("--progress", action="store_true", help="force the progress bar on")


LAP_MODELS = ("axle", "point-mass")


def add_lap_model_options(p: argparse.ArgumentParser, flag: str = "--model",
                          segment_mean: bool = True) -> None:
    """The lap model and the axle lap's own options, as ``hics laptime`` and ``hics
    compare --metric lap_time`` (and ``hics optimize --objective laptime``) take them."""
    p.add_argument(flag, choices=LAP_MODELS, default=None,
                   help="the lap: axle (default), the axle-limited, power-limited lap with "
                        "LLTD, Anderson acceleration and the total derivative; point-mass, "
                        "the OptimumLap-like lap with the held-trace gradient "
                        "(docs/laptime.md)")
    p.add_argument("--mu", type=positive_float("--mu"), default=None,
                   help="with the axle lap: mu0 (default the vehicle's [laptime] axle_mu, "
                        "1.2727 for the built-ins: their base lap is the paper's 19.62 s)")
    if segment_mean:
        p.add_argument("--segment-mean", action=argparse.BooleanOptionalAction, default=None,
                       help="with the axle lap: feed the lap each track segment's mean grip "
                            "change (default: the coupling whose fixed point every built-in "
                            "reaches); --no-segment-mean: per 0.25 m mesh interval")


def axle_only_options(args, flag: str = "--model") -> None:
    """Refuse the axle lap's options on the point-mass lap."""
    given = [f for f, v in (("--mu", args.mu), ("--segment-mean", getattr(args, "segment_mean",
                                                                        None)))
             if v is not None]
    if given:
        raise InputError(f"{', '.join(given)}: only with the axle lap ({flag} axle, the "
                         f"default)")


def scenario_from_args(args):
    from ..inputs import ConstantSpeed, Lap

    if getattr(args, "scenario", "constant") == "lap":
        return Lap(track=args.track, smoothing=args.trace_smoothing)
    return ConstantSpeed(speed=args.speed, duration=args.duration)


def road_from_args(args):
    from ..engine import RoadSpec
    from ..inputs import iso_class_k

    iso_class_k(args.iso_class)  # validates, one-line error
    return RoadSpec(iso_class=args.iso_class.upper(), level=args.road_level,
                    amplitudes=getattr(args, "amplitudes", "fixed"))


def solver_from_args(args):
    from ..engine import SolverConfig

    kw = {}
    if args.solver is not None:
        kw["method"] = args.solver
    if args.dt is not None:
        kw["dt"] = args.dt
    if args.rtol is not None:
        kw["rtol"] = args.rtol
    if getattr(args, "metric_tol", None) is not None:
        kw["metric_tol"] = args.metric_tol
    return SolverConfig(**kw)


def dtype_from_args(args):
    import jax.numpy as jnp

    return jnp.float32 if args.dtype == "float32" else jnp.float64


def as_flags(err: InputError, *names: str, **flags: str) -> InputError:
    """The error with the library's parameter names spelt as this command's flags.

    The library names its parameters (``out: ...``, ``pass resume=True``); a user of the
    command line knows them as ``--out`` and ``--resume``. ``names`` become ``--name``;
    ``flags`` maps a parameter to a flag of another name (``path="--plot"``).

    Example:
        >>> str(as_flags(InputError("out: x is full; pass resume=True"), "out", "resume"))
        '--out: x is full; pass --resume'
        >>> str(as_flags(InputError("path: cannot write x"), path="--plot"))
        '--plot: cannot write x'
    """
    msg = str(err)
    pairs = [(n, "--" + n.replace("_", "-")) for n in names] + list(flags.items())
    for n, flag in pairs:
        msg = re.sub(rf"^{n}:", f"{flag}:", msg)
        msg = re.sub(rf"\b{n}=True\b", flag, msg)
        msg = re.sub(rf"\(use {n}\)", f"(use {flag})", msg)
    return type(err)(msg)
