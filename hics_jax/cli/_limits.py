"""Memory budget and size estimates: a run that would not fit is refused before it allocates.

Every ``hics`` command whose memory grows with a number the user typed (a duration, a road
length, an event position, a seed count, a grid size) estimates, from those numbers alone and
before JAX allocates anything, the bytes its largest arrays will take, and refuses a run over
the budget with one line naming the option (exit status 2). The estimates are upper bounds of
the arrays that scale, not of the interpreter and compiled programs, which are a fixed few
hundred MB (:data:`BASE_BYTES`).

The budget is, in increasing priority: :data:`DEFAULT_SHARE` of the machine's memory (the
smaller of physical memory and a cgroup limit), the environment variable
``HICS_MAX_MEMORY``, and the ``--max-memory`` option. Sizes read like ``2GB``, ``512 MiB``,
``1.5e9`` (bytes) or ``4g``.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass

from .._constants import ROAD_NODE_BYTES
from .._errors import InputError

DEFAULT_SHARE = 0.5  # of the machine's memory, when neither the option nor the variable is set
ENV = "HICS_MAX_MEMORY"
BASE_BYTES = 600 * 2**20  # the interpreter, JAX, XLA and a compiled solve: not scaled

# Bytes per node of a road written by ``hics road``: heights and slopes, the complex
# spectrum, the (N, 3) table and savetxt's text, at float64.
ROAD_FILE_NODE_BYTES = 200
# Bytes per saved time sample and seed of an event run: 19 outputs in float64, held by the
# solver, numpy and the reduction's differences (about six copies).
HISTORY_SAMPLE_BYTES = 19 * 8 * 6
# Bytes per seed of the per-seed results (some 60 metrics, status and step counts, in the
# run, the aggregates and the JSON).
SEED_RESULT_BYTES = 2048

_UNITS = {"": 1, "b": 1, "k": 10**3, "kb": 10**3, "m": 10**6, "mb": 10**6, "g": 10**9,
          "gb": 10**9, "t": 10**12, "tb": 10**12, "kib": 2**10, "mib": 2**20, "gib": 2**30,
          "tib": 2**40}


def parse_size(text: str | int | float, where: str = "--max-memory") -> int:
    """A memory size in bytes from ``"2GB"``, ``"512 MiB"``, ``"4g"`` or a plain number.

    Example:
        >>> parse_size("2GB"), parse_size("512 MiB"), parse_size("1.5e9"), parse_size("4g")
        (2000000000, 536870912, 1500000000, 4000000000)
        >>> parse_size("lots")
        Traceback (most recent call last):
        ...
        hics_jax._errors.InputError: --max-memory: expected a size such as 2GB or 512MiB, got 'lots'
    """
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*", str(text))
    unit = m.group(2).lower() if m else None
    if m is None or unit not in _UNITS:
        raise InputError(f"{where}: expected a size such as 2GB or 512MiB, got {text!r}")
    x = float(m.group(1)) * _UNITS[unit]
    if not (math.isfinite(x) and x > 0):
        raise InputError(f"{where}: must be a size > 0, got {text!r}")
    return int(x)


def format_size(n: float) -> str:
    """A byte count for a message, in binary units.

    Example:
        >>> format_size(512), format_size(3 * 2**30), format_size(2.01e12)
        ('512 B', '3.0 GiB', '1.8 TiB')
    """
    n = float(n)
    for unit, scale in (("PiB", 2**50), ("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20),
                        ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n:.0f} B"


def machine_memory() -> int:
    """The memory this process may use: physical memory, or a smaller cgroup limit."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not POSIX: assume a small machine
        total = 8 * 2**30
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path) as fh:
                text = fh.read().strip()
        except OSError:
            continue
        if text.isdigit() and 0 < int(text) < total:
            total = int(text)
    return int(total)


# options whose smaller values make a run larger (a slower car drives longer)
RAISED_TO_SHRINK = frozenset({"--speed", "--dx"})


@dataclass(frozen=True)
class Budget:
    """The bytes a run may take, and where that number came from (for the message)."""

    bytes: int
    source: str

    @classmethod
    def resolve(cls, option: str | None = None) -> Budget:
        """``--max-memory`` if given, else ``HICS_MAX_MEMORY``, else a share of the machine.

        Example:
            >>> Budget.resolve("2GB")
            Budget(bytes=2000000000, source='--max-memory')
        """
        if option is not None:
            return cls(parse_size(option, "--max-memory"), "--max-memory")
        env = os.environ.get(ENV, "").strip()
        if env:
            return cls(parse_size(env, ENV), ENV)
        return cls(int(DEFAULT_SHARE * machine_memory()),
                   f"{DEFAULT_SHARE:.0%} of this machine's memory")

    def check(self, need: float, option: str, what: str) -> None:
        """Refuse ``need`` bytes over the budget: one line naming ``option``.

        Example:
            >>> Budget(2**30, "--max-memory").check(3 * 2**30, "--duration", "road tables")
            Traceback (most recent call last):
            ...
            hics_jax._errors.InputError: --duration: the run needs about 3.0 GiB of memory \
(road tables), over the budget of 1.0 GiB (--max-memory); lower --duration, or raise the \
budget with --max-memory or HICS_MAX_MEMORY
        """
        if need > self.bytes:
            raise InputError(
                f"{option}: the run needs about {format_size(need)} of memory ({what}), over "
                f"the budget of {format_size(self.bytes)} ({self.source}); "
                f"{'raise' if option in RAISED_TO_SHRINK else 'lower'} {option}, or "
                f"raise the budget with --max-memory or {ENV}")


def road_nodes(length: float, dx: float) -> float:
    """Nodes of a road of ``length`` at step ``dx`` (before 5-smooth rounding, at most 25%).

    Example:
        >>> road_nodes(610.0, 0.05)
        12200.0
    """
    n = float(length) / float(dx)
    return float(math.ceil(n)) if math.isfinite(n) else math.inf


def road_bytes(length: float, dx: float, seeds_at_once: int) -> float:
    """Bytes of ``seeds_at_once`` roads of ``length`` m being built and driven (upper bound).

    Example:
        >>> format_size(road_bytes(610.0, 0.05, 256))  # the paper's road, one 256-seed chunk
        '714.8 MiB'
    """
    return 1.25 * road_nodes(length, dx) * ROAD_NODE_BYTES * max(int(seeds_at_once), 1)


def history_bytes(n_save: float, seeds: int) -> float:
    """Bytes of ``n_save`` saved output samples of ``seeds`` seeds (an event run's record).

    Example:
        >>> format_size(history_bytes(1e6, 1))
        '869.8 MiB'
    """
    return float(n_save) * HISTORY_SAMPLE_BYTES * max(int(seeds), 1)


def seed_bytes(seeds: int) -> float:
    """Bytes of the per-seed results of ``seeds`` seeds.

    Example:
        >>> format_size(seed_bytes(10_000))
        '19.5 MiB'
    """
    return float(seeds) * SEED_RESULT_BYTES
