"""One paired comparison of two cars on one metric, ``b`` against ``a``: the study's one type.

Both cars drive the same road seeds, so entry ``i`` of both samples is one pair. Every number
is of ``b`` against ``a`` (the difference ``b - a``, the ratio ``b / a``, the spread ratio
``std(b) / std(a)``), with the 95% intervals of :mod:`hics_jax._stats`; the claims take
``a`` = passive and ``b`` = HIS, ``hics compare A B`` its two cars in order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _stats
from .._errors import InputError

NAN_INTERVAL = _stats.Interval(np.nan, np.nan, np.nan)


@dataclass(frozen=True)
class PairedComparison:
    """``b`` against ``a`` on one metric over the seeds that succeeded on both.

    Attributes:
        metric: the metric's name.
        a_mean, b_mean: the seed means; ``a_ci``, ``b_ci`` their 95% Student-t intervals.
        diff: ``mean(b - a)`` and its paired interval.
        ratio: ``mean(b) / mean(a)`` and its paired interval (delta method; NaN where
            ``a``'s mean is zero).
        spread: ``std(b) / std(a)`` over seeds and Pitman's paired interval.
        spread_p: the Pitman–Morgan p-value of equal spreads.
        verdict: ``b`` read against ``a`` at ``±threshold``: ``"lower"``, ``"higher"``,
            ``"equal within the threshold"`` or ``"undecided"``.
        threshold: the practical-relevance band of the verdict (a fraction).
        n: the number of pairs.
    """

    metric: str
    a_mean: float
    a_ci: tuple[float, float]
    b_mean: float
    b_ci: tuple[float, float]
    diff: _stats.Interval
    ratio: _stats.Interval
    spread: _stats.Interval
    spread_p: float
    verdict: str
    threshold: float
    n: int

    @property
    def rel(self) -> _stats.Interval:
        """``mean(b) / mean(a) - 1`` and its interval."""
        return _stats.Interval(self.ratio.estimate - 1, self.ratio.lo - 1, self.ratio.hi - 1)

    def as_json(self) -> dict:
        """The compare command's per-metric record (``hics compare --json``)."""
        return {"a_mean": self.a_mean, "b_mean": self.b_mean, "diff_mean": self.diff.estimate,
                "diff_ci95": self.diff.ci, "ratio_mean": self.ratio.estimate,
                "ratio_ci95": self.ratio.ci, "verdict": self.verdict}


def paired(metric: str, a, b, threshold: float = 0.05) -> PairedComparison:
    """Compare the paired per-seed values ``b`` with ``a`` (a seed that failed on either car
    is NaN there and is dropped from both).

    Example:
        >>> import numpy as np
        >>> passive = np.array([1.00, 1.05, 0.98, 1.02, 1.01])
        >>> his = np.array([1.10, 1.20, 1.15, 1.25, 1.18])
        >>> c = paired("roll_rms", passive, his, threshold=0.10)
        >>> c.n, round(c.a_mean, 3), round(c.b_mean, 3), c.verdict
        (5, 1.012, 1.176, 'higher')
        >>> bool(c.diff.lo > 0), bool(c.spread.lo < 1 < c.spread.hi)
        (True, True)
    """
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    if a.shape != b.shape:
        raise InputError(f"{metric}: paired samples need one value per seed for both cars, "
                         f"got {a.size} and {b.size}")
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    if a.size < 2:  # (a spread interval needs 3: below that it is NaN and never passes)
        raise InputError(f"{metric}: need at least 2 seeds that succeeded on both cars to "
                         f"compare, got {a.size}")
    diff = _stats.paired_difference(a, b)
    if a.mean() != 0:
        ratio = _stats.paired_ratio(a, b)
        verdict = _stats.relevance_verdict(ratio, threshold)
    else:  # a metric that is zero on a (a wheel never lifted): no ratio to read
        ratio = NAN_INTERVAL
        same = diff.lo == diff.hi == 0.0
        verdict = "equal within the threshold" if same else (
            "higher" if diff.lo > 0 else "undecided")
    ma, mb = _stats.mean_interval(a), _stats.mean_interval(b)
    return PairedComparison(
        metric=metric, a_mean=float(a.mean()), a_ci=(ma.lo, ma.hi), b_mean=float(b.mean()),
        b_ci=(mb.lo, mb.hi), diff=diff, ratio=ratio, spread=_stats.paired_spread_ratio(a, b),
        spread_p=_stats.pitman_morgan(a, b), verdict=verdict, threshold=float(threshold),
        n=int(a.size))
