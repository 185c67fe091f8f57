"""The paper's claims C1–C7 (docs/reproduction.md) as tests with numbers, over seeds.

Both cars drive over the same roads (seed ``i`` is one road for both), so every rule is on
the paired samples, the seeds on which both runs succeeded. Decision rules, stated once so
that every verdict can be checked by hand:

- "A > B" (or "<") holds when the paired 95% Student-t interval of the mean difference
  ``HIS - passive`` lies entirely on that side of zero;
- "about equal" holds when the paired 95% interval of the relative difference
  ``mean_HIS / mean_passive - 1`` (delta method) lies within ±10 %;
- "less spread over seeds" holds when the 95% interval of the ratio of the seed standard
  deviations ``std_HIS / std_passive`` lies below 1 (Pitman's interval for paired samples,
  the inversion of the Pitman–Morgan test).

Each check also carries the practical-relevance verdict of the ratio at ±10 %
(:func:`hics_jax._stats.relevance_verdict`: "lower", "higher", "equal within the threshold"
or "undecided"), so that a difference that holds but is small is visible as such. Every
interval comes from :mod:`hics_jax._stats`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._paired import PairedComparison, paired

EQUAL_BAND = 0.10  # "about equal" means within ±10 %


Comparison = PairedComparison  # HIS (b) against passive (a), as every claim reads it


def compare(metric: str, his: np.ndarray, passive: np.ndarray) -> Comparison:
    """Compare the paired per-seed values of one metric, HIS against passive (entry ``i`` of
    both is seed ``i``; a seed that failed on either car is NaN there and dropped from both):
    :func:`~hics_jax.study._paired.paired` with ``a`` = passive, ``b`` = HIS.

    Example:
        >>> import numpy as np
        >>> his = np.array([1.10, 1.20, 1.15, 1.25, 1.18])
        >>> passive = np.array([1.00, 1.05, 0.98, 1.02, 1.01])
        >>> c = compare("roll_rms", his, passive)
        >>> c.n, round(c.b_mean, 3), round(c.a_mean, 3)
        (5, 1.176, 1.012)
        >>> bool(c.diff.lo > 0)  # the 95% CI of HIS - passive excludes 0: HIS rolls more
        True
        >>> bool(c.spread.lo < 1 < c.spread.hi)  # 5 seeds cannot tell the spreads apart
        True
        >>> c.verdict  # HIS / passive = 1.16, its CI beyond +10%
        'higher'
    """
    return paired(metric, passive, his, EQUAL_BAND)


def greater(c: Comparison) -> bool:
    return c.diff.lo > 0


def smaller(c: Comparison) -> bool:
    return c.diff.hi < 0


def about_equal(c: Comparison) -> bool:
    return -EQUAL_BAND < c.rel.lo and c.rel.hi < EQUAL_BAND


def less_spread(c: Comparison) -> bool:
    return c.spread.hi < 1.0


@dataclass(frozen=True)
class Rule:
    """A decision rule on one paired comparison: its name in the report, and the test."""

    name: str
    passes: Callable[[Comparison], bool]


HIS_GREATER = Rule("HIS greater", greater)
HIS_SMALLER = Rule("HIS smaller", smaller)
ABOUT_EQUAL = Rule("about equal", about_equal)
HIS_LESS_SPREAD = Rule("HIS less spread", less_spread)


class Claim(NamedTuple):
    """One of the paper's claims: where it is judged, what it says, and the checks that
    must all pass, each a metric and a :class:`Rule` (the paper's figures: RMS of all
    samples, the front-left wheel)."""

    scenario: str
    text: str
    checks: tuple[tuple[str, Rule], ...]

    @property
    def metric(self) -> str:
        """The metric of its first check: what a one-number summary of the claim shows."""
        return self.checks[0][0]


CLAIMS = {
    "C1": Claim("constant", "bounce is about equal", (("bounce_rms", ABOUT_EQUAL),)),
    "C2": Claim("constant", "HIS rolls more", (("roll_rms", HIS_GREATER),)),
    "C3": Claim("constant", "HIS has lower wheel-road RMS and less spread over seeds",
                (("wheel_road_FL_rms", HIS_SMALLER), ("wheel_road_FL_rms", HIS_LESS_SPREAD))),
    "C4": Claim("constant", "HIS pitches more", (("pitch_rms", HIS_GREATER),)),
    "C5": Claim("lap", "HIS has lower wheel-road RMS and is more consistent",
                (("wheel_road_FL_rms", HIS_SMALLER), ("wheel_road_FL_rms", HIS_LESS_SPREAD))),
    "C6": Claim("lap", "bounce is about equal and HIS rolls more",
                (("bounce_rms", ABOUT_EQUAL), ("roll_rms", HIS_GREATER))),
    "C7": Claim("lap", "HIS pitches less", (("pitch_rms", HIS_SMALLER),)),
}


def evaluate_claims(per_seed: dict[tuple[str, str], dict[str, np.ndarray]]) -> dict[str, dict]:
    """Verdicts on C1–C7 from per-seed metrics ``per_seed[(scenario, model)][metric]``.

    The paper's figures use RMS of all samples (``*_rms``) and the front-left wheel; those
    are the metrics judged. Each verdict lists the comparisons it rests on.

    Example:
        >>> import numpy as np
        >>> x = 1.0 + 0.02 * np.sin(np.arange(100.0))  # 100 seeds' scatter around 1
        >>> same = {k: x for k in ("bounce_rms", "roll_rms", "pitch_rms", "wheel_road_FL_rms")}
        >>> data = {(s, m): same for s in ("constant", "lap") for m in ("his", "passive")}
        >>> v = evaluate_claims(data)  # two identical cars: only "about equal" holds
        >>> {cid: c["holds"] for cid, c in v.items()}
        {'C1': True, 'C2': False, 'C3': False, 'C4': False, 'C5': False, 'C6': False, 'C7': False}
        >>> data[("constant", "his")] = {**same, "roll_rms": 1.5 * x}
        >>> c2 = evaluate_claims(data)["C2"]
        >>> c2["holds"], [(ch["metric"], ch["test"]) for ch in c2["checks"]]
        (True, [('roll_rms', 'HIS greater')])
    """

    return {cid: evaluate_claim(cid, per_seed) for cid in CLAIMS}


def evaluate_claim(cid: str, per_seed: dict[tuple[str, str], dict[str, np.ndarray]]) -> dict:
    """The verdict on one claim ``cid`` (see :func:`evaluate_claims`).

    Raises:
        InputError: fewer than 2 seeds succeeded on both cars in the claim's scenario.
    """
    claim = CLAIMS[cid]
    his, passive = per_seed[(claim.scenario, "his")], per_seed[(claim.scenario, "passive")]
    compared: dict[str, Comparison] = {}  # one comparison a metric, however many rules
    checks = []
    for metric, rule in claim.checks:
        if metric not in compared:
            compared[metric] = compare(metric, his[metric], passive[metric])
        c = compared[metric]
        checks.append({"metric": metric, "test": rule.name, "passed": bool(rule.passes(c)),
                       **_as_dict(c)})
    return {"scenario": claim.scenario, "claim": claim.text,
            "holds": all(ch["passed"] for ch in checks), "checks": checks}


def _as_dict(c: Comparison) -> dict:
    return {
        "his_mean": c.b_mean, "his_ci95": list(c.b_ci),
        "passive_mean": c.a_mean, "passive_ci95": list(c.a_ci),
        "diff_ci95": [c.diff.lo, c.diff.hi], "rel_ci95": [c.rel.lo, c.rel.hi],
        "spread_ratio": c.spread.estimate, "spread_ratio_ci95": [c.spread.lo, c.spread.hi],
        "spread_pitman_morgan_p": c.spread_p, "relevance_10pct": c.verdict, "n": c.n,
    }


def claims_markdown(claims: dict[str, dict], n_seeds: int, subset: dict | None = None) -> str:
    """The claims report: a verdict table and the numbers behind each verdict."""
    lines = [
        "# Claims of the paper, tested",
        "",
        f"Seeds per run: **{n_seeds}** (ISO 8608 class A, independent tracks), the same roads",
        "for both cars, so every interval is on the paired seeds. Verdict rules: a difference",
        "holds when the paired 95% t interval of HIS − passive excludes zero; \"about equal\"",
        "when the paired 95% interval of HIS/passive − 1 lies within ±10%; \"less spread\"",
        "when Pitman's paired 95% interval of the ratio of seed standard deviations lies below",
        "1. \"at ±10%\" reads the ratio against ±10% (lower, higher, equal, undecided). Metrics",
        "are the paper's RMS of all samples.",
        "",
        "| claim | scenario | statement | verdict |" + (" first 20 seeds |" if subset else ""),
        "|---|---|---|---|" + ("---|" if subset else ""),
    ]
    for cid, c in claims.items():
        v = "holds" if c["holds"] else "does not hold"
        row = f"| {cid} | {c['scenario']} | {c['claim']} | **{v}** |"
        if subset:
            row += f" {'holds' if subset[cid]['holds'] else 'does not hold'} |"
        lines.append(row)
    lines += ["", "## Numbers", ""]
    for cid, c in claims.items():
        lines.append(f"### {cid}: {c['claim']} ({c['scenario']})")
        lines.append("")
        lines.append("| metric | test | HIS mean [95% CI] | passive mean [95% CI] | "
                     "HIS/passive − 1 [95% CI] | at ±10% | spread ratio [95% CI] | passed |")
        lines.append("|---|---|---|---|---|---|---|---|")
        for ch in c["checks"]:
            lines.append(
                f"| {ch['metric']} | {ch['test']} | {_fmt(ch['his_mean'], ch['his_ci95'])} | "
                f"{_fmt(ch['passive_mean'], ch['passive_ci95'])} | "
                f"{100 * (ch['his_mean'] / ch['passive_mean'] - 1):+.1f}% "
                f"[{100 * ch['rel_ci95'][0]:+.1f}, {100 * ch['rel_ci95'][1]:+.1f}] | "
                f"{ch['relevance_10pct']} | {ch['spread_ratio']:.3f} "
                f"[{ch['spread_ratio_ci95'][0]:.3f}, "
                f"{ch['spread_ratio_ci95'][1]:.3f}] | {'yes' if ch['passed'] else 'no'} |"
            )
        lines.append("")
    return "\n".join(lines) + "\n"


def _fmt(m: float, ci) -> str:
    return f"{m:.4g} [{ci[0]:.4g}, {ci[1]:.4g}]"
