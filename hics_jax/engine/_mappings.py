"""A process's memory mappings against the kernel's limit, and freeing compiled programs.

Every compiled solve holds about 1,800 memory mappings of JIT code. Linux refuses new
mappings past ``vm.max_map_count`` (65,530 by default), and XLA then aborts or segfaults
inside a compile. One process that compiles more than about 35 distinct solves (a long
sensitivity study, a notebook session, the test suite's workers) reaches it. The driver
therefore frees JAX's compiled programs before a run once the process holds more than half
the limit: what is freed is recompiled (or read back from the persistent cache) on its next
use, and no result changes.
"""

from __future__ import annotations

import gc
from pathlib import Path

DEFAULT_MAP_LIMIT = 65_530  # the kernel's default vm.max_map_count
CROWDED = 0.5  # of the limit: past it, the driver frees the compiled programs


def map_limit() -> int:
    """The kernel's ``vm.max_map_count``, or its default where it cannot be read."""
    try:
        return int(Path("/proc/sys/vm/max_map_count").read_text())
    except (OSError, ValueError):
        return DEFAULT_MAP_LIMIT


def mapping_count() -> int | None:
    """How many memory mappings this process holds (None where the OS does not say).

    Example:
        >>> n = mapping_count()
        >>> n is None or n > 0
        True
    """
    try:
        with open("/proc/self/maps", "rb") as fh:
            return sum(1 for _ in fh)
    except OSError:
        return None


def release_if_crowded(fraction: float = CROWDED) -> bool:
    """Free JAX's compiled programs if the process holds more than ``fraction`` of the
    kernel's mapping limit; return whether it did.

    Call it between runs, never inside a traced function.

    Example:
        >>> release_if_crowded(1.0)  # a fresh process is far below the limit
        False
    """
    n = mapping_count()
    if n is None or n <= fraction * map_limit():
        return False
    import jax

    jax.clear_caches()
    gc.collect()
    return True
