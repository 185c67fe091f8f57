"""``hics`` entry point: argument parsing, dispatch, JSON output and exit codes.

Exit status (docs/conventions.md): 0 success, 2 bad input (one line naming the key or
option), 1 an internal error or a file that cannot be written. ``--json`` prints exactly one
JSON object on stdout; progress and messages go to stderr. Set ``HICS_DEBUG=1`` to see
tracebacks of internal errors.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from types import ModuleType
from typing import Any

from .._errors import InputError
from .._io import json_finite

# Each sub-command module exposes NAME, HELP, add_arguments(parser) and run(args) -> dict,
# plus optionally render(payload) -> str for the human-readable form.
_COMMAND_MODULES = (
    "_modes", "_road", "_road_classify", "_lap", "_simulate", "_compare", "_event", "_frf",
    "_spectral", "_reproduce", "_optimize", "_sweep", "_targets", "_sensitivity", "_laptime",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse would print usage first)
        raise InputError(f"{self.prog}: {message}")


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, ModuleType]]:
    import importlib

    parser = _Parser(prog="hics", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    handlers: dict[str, Any] = {}
    for modname in _COMMAND_MODULES:
        try:
            mod = importlib.import_module(f".{modname}", __package__)
        except ModuleNotFoundError:
            continue
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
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
    if path:  # the steps the pilot chose, by content, next to the compiled solves
        from pathlib import Path

        from ..engine import default_step_cache

        default_step_cache.path = Path(os.path.dirname(path.rstrip(os.sep))) / "steps.json"
    enable_x64()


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
    _configure_runtime()
    try:
        parser, handlers = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return 2
        mod = handlers[args.command]
        payload = mod.run(args)
        if args.json:
            sys.stdout.write(json.dumps(json_finite(payload), allow_nan=False) + "\n")
        else:
            render = getattr(mod, "render", None)
            sys.stdout.write((render(payload) if render else json.dumps(payload, indent=2)) + "\n")
        return 0
    except InputError as err:
        sys.stderr.write(f"hics: error: {err}\n")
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


if __name__ == "__main__":
    sys.exit(main())
