"""Confidence intervals over road seeds: the one place where intervals are computed.

Every interval of the package (``hics simulate``'s aggregates, the study's tables, figures and
claims, and paired comparisons) comes from here, so the CLI and the report agree for every
seed count. Quantiles come from :mod:`scipy.stats` (Student t, F), never from a table or a
bare 1.96.

All functions take plain per-seed samples (failed seeds already removed) and return floats.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from scipy import stats as _st

LEVEL = 0.95


class Interval(NamedTuple):
    """An estimate and its two-sided confidence interval."""

    estimate: float
    lo: float
    hi: float

    @property
    def ci(self) -> list[float]:
        return [self.lo, self.hi]


def t_quantile(dof: float, level: float = LEVEL) -> float:
    """Two-sided Student-t quantile ``t_{(1+level)/2, dof}``.

    Example:
        >>> round(t_quantile(4), 3), round(t_quantile(1e9), 3)
        (2.776, 1.96)
    """
    return float(_st.t.ppf(0.5 + 0.5 * level, dof))


def _sample(x) -> np.ndarray:
    return np.asarray(x, dtype=float).ravel()


def mean_interval(x, level: float = LEVEL) -> Interval:
    """The seed mean with its Student-t interval (NaN bounds below two samples).

    Example:
        >>> m = mean_interval([1.0, 2.0, 3.0, 4.0])
        >>> m.estimate, [round(v, 3) for v in m.ci]
        (2.5, [0.446, 4.554])
    """
    v = _sample(x)
    if v.size == 0:
        return Interval(math.nan, math.nan, math.nan)
    mean = float(v.mean())
    if v.size < 2:
        return Interval(mean, math.nan, math.nan)
    half = t_quantile(v.size - 1, level) * float(v.std(ddof=1)) / math.sqrt(v.size)
    return Interval(mean, mean - half, mean + half)


def summarize(x, level: float = LEVEL) -> dict[str, Any]:
    """``{"mean", "std", "ci95": [lo, hi], "n"}`` of one metric over seeds (the JSON form).

    Example:
        >>> s = summarize(np.array([1.0, 2.0, 3.0, 4.0]))
        >>> s["mean"], round(s["std"], 6), [round(x, 3) for x in s["ci95"]], s["n"]
        (2.5, 1.290994, [0.446, 4.554], 4)
    """
    v = _sample(x)
    m = mean_interval(v, level)
    std = float(v.std(ddof=1)) if v.size > 1 else (0.0 if v.size else math.nan)
    return {"mean": m.estimate, "std": std, "ci95": m.ci, "n": int(v.size)}


def _welch(estimate: float, ga: float, gb: float, na: int, nb: int, level: float) -> Interval:
    """A t interval of ``estimate`` whose variance is ``ga + gb`` from two independent samples
    of sizes ``na`` and ``nb`` (Welch–Satterthwaite degrees of freedom)."""
    se2 = ga + gb
    if se2 == 0:
        return Interval(estimate, estimate, estimate)
    dof = se2**2 / (ga**2 / (na - 1) + gb**2 / (nb - 1))
    half = t_quantile(dof, level) * math.sqrt(se2)
    return Interval(estimate, estimate - half, estimate + half)


def welch_difference(a, b, level: float = LEVEL) -> Interval:
    """``mean(b) - mean(a)`` for independent samples (Welch–Satterthwaite t).

    Example:
        >>> d = welch_difference([1.0, 1.1, 0.9, 1.0], [2.0, 2.1, 1.9, 2.0])
        >>> round(d.estimate, 12), d.lo > 0
        (1.0, True)
    """
    a, b = _sample(a), _sample(b)
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    return _welch(float(b.mean() - a.mean()), va, vb, a.size, b.size, level)


def welch_relative(a, b, level: float = LEVEL) -> Interval:
    """``mean(b) / mean(a) - 1`` for independent samples (delta method, Welch t).

    Example:
        >>> r = welch_relative([1.0, 1.1, 0.9, 1.0], [1.1, 1.2, 1.0, 1.1])
        >>> round(r.estimate, 12)
        0.1
    """
    a, b = _sample(a), _sample(b)
    ma, mb = float(a.mean()), float(b.mean())
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    # Delta method: the variance of mb/ma is (mb/ma)² (va/ma² + vb/mb²).
    r2 = (mb / ma) ** 2
    return _welch(mb / ma - 1.0, r2 * va / ma**2, r2 * vb / mb**2, a.size, b.size, level)


def spread_ratio(a, b, level: float = LEVEL) -> Interval:
    """``std(b) / std(a)`` over seeds for independent samples (F distribution).

    Example:
        >>> r = spread_ratio([1.0, 1.1, 0.9, 1.0, 1.05], [1.0, 1.2, 0.8, 1.0, 1.1])
        >>> round(r.estimate, 3), r.lo < r.estimate < r.hi
        (2.0, True)
    """
    a, b = _sample(a), _sample(b)
    sa, sb = float(a.std(ddof=1)), float(b.std(ddof=1))
    if sa == 0:
        return Interval(math.inf, math.inf, math.inf)
    ratio2 = (sb / sa) ** 2
    p = 0.5 + 0.5 * level
    # (s_b²/σ_b²) / (s_a²/σ_a²) ~ F(n_b - 1, n_a - 1)
    f_hi = float(_st.f.ppf(p, b.size - 1, a.size - 1))
    f_lo = float(_st.f.ppf(1 - p, b.size - 1, a.size - 1))
    return Interval(math.sqrt(ratio2), math.sqrt(ratio2 / f_hi), math.sqrt(ratio2 / f_lo))


def paired_difference(a, b, level: float = LEVEL) -> Interval:
    """``mean(b - a)`` over paired seeds (both runs on the same roads), Student t.

    Example:
        >>> d = paired_difference([1.0, 2.0, 3.0], [1.1, 2.1, 3.1])
        >>> round(d.estimate, 12), round(d.hi - d.lo, 12)  # a constant shift is exact
        (0.1, 0.0)
    """
    a, b = _sample(a), _sample(b)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need equal sizes, got {a.size} and {b.size}")
    return mean_interval(b - a, level)


def paired_ratio(a, b, level: float = LEVEL) -> Interval:
    """``mean(b) / mean(a)`` over paired seeds (delta method on ``b - r a``, Student t).

    Example:
        >>> r = paired_ratio([1.0, 2.0, 3.0], [2.0, 4.0, 6.0])
        >>> r.estimate, r.lo, r.hi  # b = 2 a on every seed: the ratio is exact
        (2.0, 2.0, 2.0)
    """
    a, b = _sample(a), _sample(b)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need equal sizes, got {a.size} and {b.size}")
    ma = float(a.mean())
    r = float(b.mean()) / ma
    if a.size < 2:
        return Interval(r, math.nan, math.nan)
    resid = b - r * a
    half = t_quantile(a.size - 1, level) * float(resid.std(ddof=1)) / (math.sqrt(a.size) * abs(ma))
    return Interval(r, r - half, r + half)


VERDICTS = ("lower", "higher", "equal within the threshold", "undecided")


def relevance_verdict(ratio: Interval, threshold: float = 0.05) -> str:
    """Read a ratio ``b / a`` and its interval against a practical-relevance threshold.

    ``"lower"`` / ``"higher"``: the whole interval lies beyond ``1 ∓ threshold``;
    ``"equal within the threshold"``: it lies inside ``[1 - threshold, 1 + threshold]``;
    ``"undecided"``: it straddles a threshold (more seeds could decide).

    Example:
        >>> relevance_verdict(Interval(0.80, 0.78, 0.82)), relevance_verdict(Interval(1, 1, 1))
        ('lower', 'equal within the threshold')
        >>> relevance_verdict(Interval(0.96, 0.93, 0.99))  # lower, but by 5% or not?
        'undecided'
    """
    if not 0 < threshold < 1:
        raise ValueError(f"threshold: must lie in (0, 1), got {threshold!r}")
    lo, hi = ratio.lo, ratio.hi
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "undecided"
    if hi < 1 - threshold:
        return "lower"
    if lo > 1 + threshold:
        return "higher"
    if lo >= 1 - threshold and hi <= 1 + threshold:
        return "equal within the threshold"
    return "undecided"


def pitman_morgan(a, b) -> float:
    """Two-sided p-value of the Pitman–Morgan test of equal variances on paired samples.

    ``var(a) = var(b)`` exactly when ``a + b`` and ``b - a`` are uncorrelated, so the test
    is the t test of that correlation, ``t = r sqrt(n-2) / sqrt(1-r²)`` on ``n - 2`` degrees
    of freedom (Pitman 1939; Morgan 1939). Unlike the F test it accounts for the pairing.

    Example:
        >>> import numpy as np
        >>> from scipy import stats
        >>> rng = np.random.default_rng(0)
        >>> a = rng.normal(size=30); b = 0.8 * a + rng.normal(scale=0.3, size=30)
        >>> p = pitman_morgan(a, b)
        >>> bool(np.isclose(p, stats.pearsonr(a + b, b - a).pvalue))  # the same test
        True
    """
    a, b = _sample(a), _sample(b)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need equal sizes, got {a.size} and {b.size}")
    n = a.size
    if n < 3:
        return math.nan
    u, v = a + b, b - a
    su, sv = float(u.std()), float(v.std())
    if su == 0 or sv == 0:
        return 1.0 if sv == 0 else math.nan
    r = float(np.mean((u - u.mean()) * (v - v.mean())) / (su * sv))
    r = min(max(r, -1.0), 1.0)
    if abs(r) == 1.0:
        return 0.0
    t = r * math.sqrt(n - 2) / math.sqrt(1 - r * r)
    return float(2 * _st.t.sf(abs(t), n - 2))


def paired_spread_ratio(a, b, level: float = LEVEL) -> Interval:
    """``std(b) / std(a)`` over paired seeds, with Pitman's interval.

    The interval of the variance ratio ``λ = σ_b² / σ_a²`` is the set of ``λ`` that the
    Pitman–Morgan test does not reject: ``F (K ∓ sqrt(K² - 1))`` with ``F = s_b² / s_a²``,
    ``K = 1 + 2 (1 - r²) t² / (n - 2)``, ``r`` the correlation of ``a`` and ``b`` and ``t``
    the Student quantile on ``n - 2`` degrees of freedom. Its square root bounds the std
    ratio. Two cars on the same roads are strongly correlated (``r`` near 1), which makes
    this interval far narrower than the F interval of :func:`spread_ratio`.

    Example:
        >>> import numpy as np
        >>> a = np.array([1.0, 1.2, 0.9, 1.1, 1.05, 0.95])
        >>> r = paired_spread_ratio(a, 2 * a + 1)  # b = 2 a + 1 on every seed: exactly 2
        >>> [round(x, 12) for x in (r.estimate, r.lo, r.hi)]
        [2.0, 2.0, 2.0]
        >>> rng = np.random.default_rng(1)
        >>> x = rng.normal(size=20); y = 0.9 * x + 0.1 * rng.normal(size=20)
        >>> p, f = paired_spread_ratio(x, y), spread_ratio(x, y)
        >>> bool(p.hi - p.lo < 0.3 * (f.hi - f.lo))  # pairing resolves far more
        True
    """
    a, b = _sample(a), _sample(b)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need equal sizes, got {a.size} and {b.size}")
    n = a.size
    sa, sb = (float(a.std(ddof=1)), float(b.std(ddof=1))) if n > 1 else (math.nan, math.nan)
    if n < 3 or sa == 0:
        est = sb / sa if n > 1 and sa > 0 else math.nan
        return Interval(est, math.nan, math.nan)
    f = (sb / sa) ** 2
    r = float(np.corrcoef(a, b)[0, 1]) if sb > 0 else 0.0
    t = t_quantile(n - 2, level)
    k = 1.0 + 2.0 * max(0.0, 1.0 - r * r) * t * t / (n - 2)
    root = math.sqrt(max(k * k - 1.0, 0.0))
    return Interval(math.sqrt(f), math.sqrt(f * (k - root)), math.sqrt(f * (k + root)))
