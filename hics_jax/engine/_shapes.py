"""Static shapes from run-time numbers: the buckets that let one program serve many runs.

A compiled solve is keyed by its array shapes and its static loop bound. A run's duration,
speed and track set the number of road nodes, trace points and steps; taken exactly, each
new duration or speed would compile a new program. Rounded up to the next power of two
instead, runs within a factor of two of each other share one program: the road table and
the trace are padded (never read past their end), the loop's bound is a bound, and the
duration itself is an argument. The price is memory, never arithmetic: a padded road table
is at most twice its road (34% more for the paper's 610 m road), only the layout pass that
writes it touches the padding, and a reverse pass keeps checkpoints for the horizon's steps.
"""

from __future__ import annotations

import math

RUNGS_PER_OCTAVE = 1  # powers of two
EXACT_BELOW = 16  # sizes up to this are kept exact (a constant-speed trace has 2 points)


def bucket(n: int) -> int:
    """The smallest size of the ladder that holds ``n`` items.

    Example:
        >>> [bucket(n) for n in (1, 2, 16, 17, 720, 1963, 9800, 12200)]
        [1, 2, 16, 32, 1024, 2048, 16384, 16384]
    """
    n = int(n)
    if n <= EXACT_BELOW:
        return n
    k = math.ceil(RUNGS_PER_OCTAVE * math.log2(n) - 1e-9)
    size = math.ceil(2.0 ** (k / RUNGS_PER_OCTAVE) - 1e-9)
    return max(size, n)


def duration_bucket(duration: float) -> float:
    """The smallest duration of the ladder at or above ``duration`` (s): the static horizon
    that sizes a compiled solve's step budget; the run's own duration is data.

    Example:
        >>> duration_bucket(24.0), duration_bucket(19.62), duration_bucket(2.0)
        (32.0, 32.0, 2.0)
    """
    d = float(duration)
    k = math.ceil(RUNGS_PER_OCTAVE * math.log2(d) - 1e-9)
    return max(2.0 ** (k / RUNGS_PER_OCTAVE), d)
