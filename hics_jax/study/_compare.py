"""Two setups on the same roads: paired differences, ratios and a verdict per metric.

Both setups drive over the same seeds (the same ``(master_seed, seed)`` roads), so each seed
gives one pair and the comparison is on the pairs: the difference ``b - a`` and the ratio of
the means ``b / a``, each with a 95% Student-t interval from the paired samples
(:mod:`hics_jax._stats`). Pairing removes the road-to-road spread that both cars share, so it
resolves far smaller differences than two independent samples would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._errors import InputError
from .._setup import Setup
from ..engine import METRICS, Results, RoadSpec, SolverConfig, simulate_setups
from ._paired import PairedComparison, paired

MetricComparison = PairedComparison  # one metric of ``b`` against ``a`` (study/_paired.py)


@dataclass(frozen=True)
class SetupComparison:
    """The result of :func:`compare_setups`: per-metric comparisons and the runs."""

    a: Results
    b: Results
    seeds: np.ndarray  # the seeds on which both runs succeeded
    threshold: float
    metrics: dict[str, MetricComparison]

    def per_seed(self) -> dict[str, dict[str, list[float]]]:
        """Each compared metric's values on the paired seeds, ``{name: {"a": [...], "b":
        [...]}}`` in the order of :attr:`seeds`: every interval of :meth:`as_json` is a
        function of these alone, so anyone can recompute it (``tests/test_compare.py`` does,
        with scipy.stats)."""
        both = np.isin(np.asarray(self.a.seeds), self.seeds)
        return {k: {"a": np.asarray(self.a.metrics[k], float)[both].tolist(),
                    "b": np.asarray(self.b.metrics[k], float)[both].tolist()}
                for k in self.metrics}

    def as_json(self) -> dict:
        return {"a": self.a.setup_name, "b": self.b.setup_name, "scenario": self.a.scenario,
                "seeds": int(self.seeds.size), "threshold": self.threshold,
                "metrics": {k: m.as_json() for k, m in self.metrics.items()},
                "seed_indices": np.asarray(self.seeds).astype(int).tolist(),
                "per_seed": self.per_seed()}


def _same_vehicle(a: Setup, b: Setup) -> None:
    """Refuse two cars whose vehicles differ: their difference would not be the suspension's."""
    import jax

    with_paths, _ = jax.tree_util.tree_flatten_with_path(a.vehicle)
    for (path, xa), xb in zip(with_paths, jax.tree_util.tree_leaves(b.vehicle), strict=True):
        if not np.array_equal(np.asarray(xa), np.asarray(xb)):
            key = jax.tree_util.keystr(path).lstrip(".")
            raise InputError(
                f"compare: {a.name} and {b.name} have different vehicles ({key}: "
                f"{np.asarray(xa).tolist()} vs {np.asarray(xb).tolist()}); a paired "
                "comparison needs one car with two suspensions"
            )


def compare_setups(
    a: Setup,
    b: Setup,
    scenario=None,
    seeds=20,
    *,
    threshold: float = 0.05,
    master_seed: int = 0,
    road: RoadSpec | None = None,
    solver: SolverConfig | None = None,
    metrics: tuple[str, ...] | None = None,
    progress: bool | None = None,
) -> SetupComparison:
    """Compare setup ``b`` with setup ``a`` on the same road seeds, pair by pair.

    Args:
        a, b: the two setups (one vehicle; any suspensions).
        scenario: the scenario both drive (default the paper's constant speed).
        seeds: a count or seed indices, as for :func:`~hics_jax.simulate`.
        threshold: the practical-relevance threshold of the verdicts, as a fraction (0.05:
            ratios within ±5% count as equal).
        master_seed, road, solver: as for :func:`~hics_jax.simulate`.
        metrics: the metric names to compare (default all).
        progress: show progress bars.

    Returns:
        A :class:`SetupComparison`; ``.metrics[name]`` holds the paired difference ``b - a``,
        the ratio ``b / a`` with their 95% intervals, and the verdict on ``b``.

    Raises:
        InputError: the vehicles differ, fewer than two seeds succeed on both, or a bad
            threshold or metric name.

    Example:
        >>> import hics_jax
        >>> from hics_jax.study import compare_setups
        >>> p = hics_jax.load_setup("bs19-passive")
        >>> c = compare_setups(p, p, hics_jax.ConstantSpeed(duration=0.5), 3,
        ...                    metrics=("roll_rms",))
        >>> m = c.metrics["roll_rms"]  # a setup against itself: exactly no difference
        >>> m.diff.ci, m.ratio.ci, m.verdict
        ([0.0, 0.0], [1.0, 1.0], 'equal within the threshold')
    """
    if not (isinstance(threshold, int | float) and 0 < threshold < 1):
        raise InputError(f"threshold: must lie in (0, 1), got {threshold!r}")
    _same_vehicle(a, b)
    # Every run carries every metric, so a bad name is refused before anything is solved.
    unknown = [n for n in (metrics or ()) if n not in METRICS]
    if unknown:
        raise InputError(f"metrics: unknown metric {unknown[0]!r}")
    kw = dict(master_seed=master_seed, road=road, solver=solver, progress=progress)
    # One road generation per chunk serves both setups (they drive the same seeds).
    ra, rb = simulate_setups([a, b], scenario, seeds, **kw)
    names = tuple(ra.metrics) if metrics is None else tuple(metrics)
    both = ra.ok & rb.ok
    if both.sum() < 2:
        raise InputError(
            f"compare: {int(both.sum())} seed(s) succeeded on both setups; need at least 2"
        )
    out = {n: paired(n, np.asarray(ra.metrics[n], float)[both],
                     np.asarray(rb.metrics[n], float)[both], threshold) for n in names}
    return SetupComparison(a=ra, b=rb, seeds=np.asarray(ra.seeds)[both], threshold=threshold,
                           metrics=out)


def compare_lap_times(
    a: Setup,
    b: Setup,
    seeds=8,
    *,
    track: str = "fs-paper",
    threshold: float = 0.05,
    config=None,
) -> tuple[MetricComparison, object, object]:
    """The paired lap-time difference ``b - a`` on the same road seeds (docs/laptime.md).

    Each setup's lap time comes from :func:`hics_jax.lap_time` (ride and lap at a fixed
    point), or from :func:`~hics_jax.laptime.axle_lap_time` (the axle-limited lap) when
    ``config`` is an :class:`~hics_jax.laptime.AxleLapConfig`; seed ``i`` of both drives
    over the same road, so the difference is paired.

    Returns:
        ``(comparison, result_a, result_b)``: the :class:`MetricComparison` of the per-seed
        lap times and the two :class:`~hics_jax.laptime.LapTimeResult` s.
    """
    from ..laptime import AxleLapConfig, axle_lap_time, lap_time

    if not (isinstance(threshold, int | float) and 0 < threshold < 1):
        raise InputError(f"threshold: must lie in (0, 1), got {threshold!r}")
    _same_vehicle(a, b)
    run = axle_lap_time if isinstance(config, AxleLapConfig) else lap_time
    ra = run(a, track, seeds, config=config)
    rb = run(b, track, seeds, config=config)
    xa = np.asarray(ra.lap_time_s, float)
    xb = np.asarray(rb.lap_time_s, float)
    if xa.size < 2:
        raise InputError("compare: a paired lap-time difference needs at least 2 seeds")
    comp = paired("lap_time_s", xa, xb, threshold)
    return comp, ra, rb
