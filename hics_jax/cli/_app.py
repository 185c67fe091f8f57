"""``hics`` entry point: argument parsing, dispatch, JSON output and exit codes.

Exit status (docs/conventions.md): 0 success, 2 bad input (one line naming the key or
option), 1 an internal error, a file that cannot be written, or a run whose every seed
failed. ``--json`` prints exactly one JSON object on stdout; progress and messages go to
stderr. Set ``HICS_DEBUG=1`` to see tracebacks of internal errors.

The arguments are parsed before JAX is imported: the command modules import nothing heavy at
module level, so ``hics --help`` and every refusal of a bad option are immediate, and the
memory estimate (:mod:`hics_jax.cli._budget`) runs before anything is allocated.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import warnings
from types import ModuleType
from typing import Any

from .._errors import InputError

# Each sub-command module exposes NAME, HELP, add_arguments(parser) and run(args) -> dict,
# plus optionally render(payload) -> str for the human-readable form.
_COMMAND_MODULES = (
    "_modes", "_road", "_road_classify", "_lap", "_simulate", "_compare", "_event", "_frf",
    "_spectral", "_reproduce", "_optimize", "_sweep", "_targets", "_sensitivity", "_laptime",
)

DESCRIPTION = ("hics: Monte Carlo ride dynamics of a Formula Student car, passive suspension "
               "against a hydraulically interconnected one (HIS).")
EPILOG = ("Every command takes --json (one JSON object on stdout) and --max-memory SIZE (also "
          "$HICS_MAX_MEMORY; default half of this machine's memory). Exit status: 0 success, "
          "2 bad input (one line naming the option or key), 1 an internal error, a file that "
          "cannot be written, or a run whose every seed failed. 'hics COMMAND --help' "
          "describes a command.")


def version() -> str:
    """The installed package's version (the source tree's where it is not installed)."""
    from importlib import metadata

    try:
        return metadata.version("hics_jax")
    except metadata.PackageNotFoundError:  # run from a source tree
        from .. import __version__

        return __version__


class _Formatter(argparse.HelpFormatter):
    """Help lines that end with the default, unless the text already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (action.option_strings and default is not None and default is not False
                and default != argparse.SUPPRESS and "default" not in text):
            text += " (default: %(default)s)"
        return text


def _one_line(message: str, prog: str) -> str:
    """argparse's message as one line that names the option once.

    Example:
        >>> _one_line("argument --seeds: --seeds: must be >= 1, got 0", "hics simulate")
        '--seeds: must be >= 1, got 0'
        >>> _one_line("argument --event: invalid choice: 'x'", "hics event")
        "--event: invalid choice: 'x'"
        >>> _one_line("the following arguments are required: SETUP", "hics modes")
        'modes: the following arguments are required: SETUP'
    """
    m = re.match(r"argument ([^:]+): (.*)", message, re.S)
    if m:
        opt, rest = m.group(1), m.group(2)
        names = opt.split("/")
        if any(rest.startswith(f"{n}:") for n in names):
            return rest
        return f"{names[-1]}: {rest}"
    command = prog.split(" ", 1)[1] if " " in prog else ""
    return f"{command}: {message}" if command else message


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse would print usage first)
        raise InputError(_one_line(message, self.prog))


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, ModuleType]]:
    """The ``hics`` parser and its commands' modules (which import nothing heavy)."""
    import importlib

    parser = _Parser(prog="hics", description=DESCRIPTION, epilog=EPILOG,
                     formatter_class=_Formatter)
    parser.add_argument("--version", action="version", version=f"hics {version()}",
                        help="print the package version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    handlers: dict[str, Any] = {}
    for modname in _COMMAND_MODULES:
        try:
            mod = importlib.import_module(f".{modname}", __package__)
        except ModuleNotFoundError:
            continue
        # help= is %-formatted by argparse, description= is not
        p = sub.add_parser(mod.NAME, help=mod.HELP.replace("%", "%%"), description=mod.HELP,
                           formatter_class=_Formatter)
        mod.add_arguments(p)
        p.add_argument("--json", action="store_true",
                       help="print one JSON object on stdout instead of a table")
        p.add_argument("--max-memory", default=None, metavar="SIZE",
                       help="refuse a run whose estimated memory exceeds SIZE (2GB, 512MiB; "
                            "default: $HICS_MAX_MEMORY, else half of this machine's memory)")
        handlers[mod.NAME] = mod
    return parser, handlers


def _use_all_cores() -> None:
    """Expose every CPU core as a JAX device, so seeds shard over all cores.

    XLA runs one CPU device's small kernels on one thread; the engine's seeds are
    independent, so one device per core roughly multiplies throughput by the core count.
    It only takes effect before JAX starts its backend, and never overrides the user.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def cache_dir() -> str | None:
    """Where the command keeps compiled solves: ``HICS_CACHE_DIR``, else the user cache.

    ``HICS_CACHE_DIR=off`` switches the cache off.
    """
    env = os.environ.get("HICS_CACHE_DIR")
    if env:
        return None if env.strip().lower() == "off" else env
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "hics_jax", "xla")


def _configure_runtime() -> None:
    """The command's own JAX set-up; the library changes no global setting of its user's.

    - one JAX device per CPU core (seeds shard over them);
    - float64, the engine's default precision;
    - a persistent XLA compilation cache, so that a second run of the same setup and
      scenario loads its compiled solve from disk instead of compiling it again, and the
      steps the pilot chose beside it, so that the second run skips the pilot too. Equinox's
      runtime checks are set to return NaN (which the engine flags per seed) rather than raise
      through a host callback, since JAX cannot cache a program that holds a callback. Both
      take effect only where JAX and equinox are not yet loaded or configured.
    """
    _use_all_cores()
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    import jax

    from .._precision import enable_x64

    path = cache_dir()
    if path and not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", path)
        # Every program, not only those that took a second: a run also compiles a hundred
        # small ones (its set-up's eager operations, the road generator), 3-4 s in all.
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    enable_x64()


def _step_cache():
    """The command's step cache: the steps the pilot chose, by content, in a file beside the
    compiled solves (``~/.cache/hics_jax/steps.json``), or in ``HICS_CACHE_DIR`` itself
    where that is set, so that a folder given for one run is all of its caches (in memory
    only where the cache is off)."""
    from pathlib import Path

    from ..engine import StepCache

    path = cache_dir()
    if path is None:
        return StepCache(None)
    if os.environ.get("HICS_CACHE_DIR"):
        return StepCache(Path(path) / "steps.json")
    return StepCache(Path(os.path.dirname(path.rstrip(os.sep))) / "steps.json")


class _Warnings:
    """Python warnings as ``hics: warning: ...`` lines on stderr, each text once per run.

    A warning from the library names its key, factor, level or seed itself; a numerical
    warning from numpy or scipy names only the operation, so the module that raised it is
    added, never a source line, and the run it happened in: the last progress line of a
    study (``[sensitivity] run 3/40: bs19-his c_r x3 on constant, class A``), which names the
    factor and level.
    """

    def __init__(self) -> None:
        self.seen: set[str] = set()
        self.context: str | None = None

    def show(self, message, category, filename, lineno, file=None, line=None) -> None:
        text = " ".join(str(message).split())
        if issubclass(category, RuntimeWarning) and "hics_jax" not in text:
            where = os.path.splitext(os.path.basename(str(filename)))[0]
            during = f", during {self.context}" if self.context else ""
            text = f"numerical: {text} (in {where}{during})"
        if text in self.seen:
            return
        self.seen.add(text)
        sys.stderr.write(f"hics: warning: {text}\n")


class _Progress:
    """stderr, passed through, remembering the last ``[study] run ...`` progress line so that
    a warning can say which run (factor, level, seed chunk) it came from."""

    _RUN = re.compile(r"^\[(\w+)\] (run .*)$")

    def __init__(self, stream, shown: _Warnings) -> None:
        self._stream, self._shown = stream, shown

    def write(self, text: str) -> int:
        for line in text.splitlines():
            m = self._RUN.match(line.strip())
            if m:
                self._shown.context = f"{m.group(1)} {m.group(2)}"
        return self._stream.write(text)

    def __getattr__(self, name):  # flush, isatty, fileno, encoding ...
        return getattr(self._stream, name)


def _failed_seeds(payload: dict) -> str | None:
    """A ``hics: warning`` for each run with failed seeds, and the one line of a command
    whose every seed failed (returned: the command then exits 1).

    ``n_failed`` is a count, or a count per run (``{"a": 0, "b": 4}`` of a comparison, one per
    setup and scenario of a reproduction); ``seeds`` (or ``n_seed_runs``) the seeds of a run.
    """
    n_failed = payload.get("n_failed")
    seeds = payload.get("n_seed_runs", payload.get("seeds"))
    if not isinstance(seeds, int) or isinstance(seeds, bool) or seeds < 1:
        return None
    runs = n_failed.items() if isinstance(n_failed, dict) else [("", n_failed)]
    runs = [(f"{k}: " if k else "", n) for k, n in runs if isinstance(n, int) and n > 0]
    causes = payload.get("failures") or {}
    why = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in causes.items() if v)
    why = f" ({why})" if why else ""
    every = (isinstance(n_failed, int) and n_failed >= seeds) or (
        isinstance(n_failed, dict) and n_failed and len(runs) == len(n_failed)
        and all(n >= seeds for _, n in runs))
    if every:
        return f"all {seeds} seeds failed{why}; no metric could be computed"
    for label, n in runs:
        what = f"all {seeds}" if n >= seeds else f"{n} of {seeds}"
        sys.stderr.write(f"hics: warning: {label}{what} seeds failed{why}; the metrics are "
                         "over the others\n")
    return None


def render_plain(payload: Any, indent: str = "") -> str:
    """A human-readable form of any payload: one ``key: value`` line per scalar.

    Example:
        >>> print(render_plain({"a": 1.23456789, "b": {"c": [1, 2]}, "d": None}))
        a: 1.235
        b:
          c: [1, 2]
        d: -
    """
    def scalar(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        if v is None:
            return "-"
        if isinstance(v, list) and all(not isinstance(x, dict | list) for x in v):
            return "[" + ", ".join(str(scalar(x)) for x in v) + "]"
        return str(v)

    lines = []
    for k, v in payload.items():
        if isinstance(v, dict):
            lines.append(f"{indent}{k}:")
            lines.append(render_plain(v, indent + "  "))
        elif isinstance(v, list) and any(isinstance(x, dict) for x in v):
            lines.append(f"{indent}{k}:")
            for x in v:
                lines.append(render_plain(x, indent + "  - ") if isinstance(x, dict)
                             else f"{indent}  - {scalar(x)}")
        else:
            lines.append(f"{indent}{k}: {scalar(v)}")
    return "\n".join(line for line in lines if line)


def main(argv: list[str] | None = None) -> int:
    """Run the ``hics`` command line on ``argv``; return the exit status.

    Bad input gives a one-line ``hics: error: ...`` on stderr and status 2, never a traceback.

    Example:
        >>> from hics_jax.cli import main
        >>> main(["modes", "bs19-his", "--json"])  # doctest: +ELLIPSIS
        {"setup": "bs19-his", ...}
        0
        >>> main(["modes", "bs19-typo"])
        2
    """
    argv = sys.argv[1:] if argv is None else argv
    shown = _Warnings()
    stderr = sys.stderr
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            # a library's notice to its own developers is not the user's business
            for category in (DeprecationWarning, PendingDeprecationWarning):
                warnings.filterwarnings("ignore", category=category)
            warnings.showwarning = shown.show
            sys.stderr = _Progress(stderr, shown)
            try:
                return _main(argv)
            finally:
                sys.stderr = stderr
    except InputError as err:
        sys.stderr.write(f"hics: error: {err}\n")
        return 2
    except MemoryError:
        sys.stderr.write("hics: error: out of memory; lower the run's sizes or set "
                         "--max-memory to the memory you can spare\n")
        return 2
    except OSError as err:  # a full disk, a read-only folder: not bad input, but no bug either
        sys.stderr.write(f"hics: error: {' '.join(str(err).split())}\n")
        return 1
    except KeyboardInterrupt:
        sys.stderr.write("hics: interrupted\n")
        return 130
    except Exception as err:  # internal error: one line unless debugging
        if os.environ.get("HICS_DEBUG"):
            raise
        msg = " ".join(f"{type(err).__name__}: {err}".split())
        sys.stderr.write(f"hics: internal error: {msg} (set HICS_DEBUG=1 for a traceback)\n")
        return 1


def _main(argv: list[str]) -> int:
    parser, handlers = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # --help and --version print and stop here, before JAX loads
        return int(stop.code or 0)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    from . import _budget

    _budget.check(args)  # before any allocation: exit 2 naming the option
    _configure_runtime()
    mod = handlers[args.command]
    with _step_cache():  # every run of the command, a study's too, remembers its steps there
        payload = mod.run(args)
    if args.json:
        from .._io import json_finite

        sys.stdout.write(json.dumps(json_finite(payload), allow_nan=False) + "\n")
    else:
        render = getattr(mod, "render", None)
        sys.stdout.write((render(payload) if render else render_plain(payload)) + "\n")
    sys.stdout.flush()
    failed = _failed_seeds(payload) if isinstance(payload, dict) else None
    if failed:
        sys.stderr.write(f"hics: error: {failed}\n")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
