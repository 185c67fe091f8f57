"""The paper's claims C1–C7 (docs/reproduction.md) as tests with numbers, over seeds.

Decision rules, stated once so that every verdict can be checked by hand:

- "A > B" (or "<") holds when the 95% confidence interval of the difference of the seed
  means (Welch–Satterthwaite t) lies entirely on that side of zero;
- "about equal" holds when the 95% CI of the relative difference ``mean_A / mean_B - 1``
  lies within ±10 %;
- "less spread over seeds" holds when the 95% CI of the ratio of the seed standard
  deviations lies below 1 (F distribution of the ratio of sample variances).

Every interval comes from :mod:`hics_jax._stats`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _stats
from .._errors import InputError

EQUAL_BAND = 0.10  # "about equal" means within ±10 %


@dataclass(frozen=True)
class Comparison:
    """HIS against passive on one metric: means, their 95% CIs and the difference."""

    metric: str
    his_mean: float
    his_ci: tuple[float, float]
    passive_mean: float
    passive_ci: tuple[float, float]
    diff_ci: tuple[float, float]  # HIS - passive
    rel_ci: tuple[float, float]  # HIS / passive - 1 (delta method)
    spread_ratio: float  # std over seeds, HIS / passive
    spread_ci: tuple[float, float]
    n: int


def _ci(x: np.ndarray) -> tuple[float, float]:
    m = _stats.mean_interval(x)
    return (m.lo, m.hi)


def compare(metric: str, his: np.ndarray, passive: np.ndarray) -> Comparison:
    """Compare the per-seed values of one metric (failed seeds already removed).

    Example:
        >>> import numpy as np
        >>> his = np.array([1.10, 1.20, 1.15, 1.25, 1.18])
        >>> passive = np.array([1.00, 1.05, 0.98, 1.02, 1.01])
        >>> c = compare("roll_rms", his, passive)
        >>> c.n, round(c.his_mean, 3), round(c.passive_mean, 3)
        (5, 1.176, 1.012)
        >>> c.diff_ci[0] > 0  # the 95% CI of HIS - passive excludes 0: HIS rolls more
        True
        >>> c.spread_ci[0] < 1 < c.spread_ci[1]  # 5 seeds cannot tell the spreads apart
        True
    """
    his, passive = np.asarray(his, float), np.asarray(passive, float)
    if min(his.size, passive.size) < 2:
        raise InputError(
            f"{metric}: need at least 2 successful seeds per model to compare, got "
            f"{his.size} (HIS) and {passive.size} (passive)"
        )
    diff = _stats.welch_difference(passive, his)
    rel = _stats.welch_relative(passive, his)
    spread = _stats.spread_ratio(passive, his)
    return Comparison(
        metric=metric,
        his_mean=float(his.mean()),
        his_ci=_ci(his),
        passive_mean=float(passive.mean()),
        passive_ci=_ci(passive),
        diff_ci=(diff.lo, diff.hi),
        rel_ci=(rel.lo, rel.hi),
        spread_ratio=spread.estimate,
        spread_ci=(spread.lo, spread.hi),
        n=int(min(his.size, passive.size)),
    )


def greater(c: Comparison) -> bool:
    return c.diff_ci[0] > 0


def smaller(c: Comparison) -> bool:
    return c.diff_ci[1] < 0


def about_equal(c: Comparison) -> bool:
    return -EQUAL_BAND < c.rel_ci[0] and c.rel_ci[1] < EQUAL_BAND


def less_spread(c: Comparison) -> bool:
    return c.spread_ci[1] < 1.0


CLAIMS = {
    "C1": ("constant", "bounce is about equal"),
    "C2": ("constant", "HIS rolls more"),
    "C3": ("constant", "HIS has lower wheel-road RMS and less spread over seeds"),
    "C4": ("constant", "HIS pitches more"),
    "C5": ("lap", "HIS has lower wheel-road RMS and is more consistent"),
    "C6": ("lap", "bounce is about equal and HIS rolls more"),
    "C7": ("lap", "HIS pitches less"),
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

    def cmp(scen: str, metric: str) -> Comparison:
        return compare(metric, per_seed[(scen, "his")][metric], per_seed[(scen, "passive")][metric])

    out = {}
    for cid, (scen, text) in CLAIMS.items():
        if cid in ("C1",):
            parts = [(cmp(scen, "bounce_rms"), about_equal, "about equal")]
        elif cid == "C2":
            parts = [(cmp(scen, "roll_rms"), greater, "HIS greater")]
        elif cid in ("C3", "C5"):
            c = cmp(scen, "wheel_road_FL_rms")
            parts = [(c, smaller, "HIS smaller"), (c, less_spread, "HIS less spread")]
        elif cid == "C4":
            parts = [(cmp(scen, "pitch_rms"), greater, "HIS greater")]
        elif cid == "C6":
            parts = [(cmp(scen, "bounce_rms"), about_equal, "about equal"),
                     (cmp(scen, "roll_rms"), greater, "HIS greater")]
        else:  # C7
            parts = [(cmp(scen, "pitch_rms"), smaller, "HIS smaller")]
        checks = [{"metric": c.metric, "test": name, "passed": bool(rule(c)), **_as_dict(c)}
                  for c, rule, name in parts]
        out[cid] = {"scenario": scen, "claim": text, "holds": all(ch["passed"] for ch in checks),
                    "checks": checks}
    return out


def _as_dict(c: Comparison) -> dict:
    return {
        "his_mean": c.his_mean, "his_ci95": list(c.his_ci),
        "passive_mean": c.passive_mean, "passive_ci95": list(c.passive_ci),
        "diff_ci95": list(c.diff_ci), "rel_ci95": list(c.rel_ci),
        "spread_ratio": c.spread_ratio, "spread_ratio_ci95": list(c.spread_ci), "n": c.n,
    }


def claims_markdown(claims: dict[str, dict], n_seeds: int, subset: dict | None = None) -> str:
    """The claims report: a verdict table and the numbers behind each verdict."""
    lines = [
        "# Claims of the paper, tested",
        "",
        f"Seeds per run: **{n_seeds}** (ISO 8608 class A, independent tracks). Verdict rules:",
        "a difference holds when its 95% CI excludes zero; \"about equal\" when the 95% CI of",
        "the relative difference lies within ±10%; \"less spread\" when the 95% CI of the ratio",
        "of seed standard deviations lies below 1. Metrics are the paper's RMS of all samples.",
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
                     "HIS/passive − 1 [95% CI] | spread ratio [95% CI] | passed |")
        lines.append("|---|---|---|---|---|---|---|")
        for ch in c["checks"]:
            lines.append(
                f"| {ch['metric']} | {ch['test']} | {_fmt(ch['his_mean'], ch['his_ci95'])} | "
                f"{_fmt(ch['passive_mean'], ch['passive_ci95'])} | "
                f"{100 * (ch['his_mean'] / ch['passive_mean'] - 1):+.1f}% "
                f"[{100 * ch['rel_ci95'][0]:+.1f}, {100 * ch['rel_ci95'][1]:+.1f}] | "
                f"{ch['spread_ratio']:.3f} [{ch['spread_ratio_ci95'][0]:.3f}, "
                f"{ch['spread_ratio_ci95'][1]:.3f}] | {'yes' if ch['passed'] else 'no'} |"
            )
        lines.append("")
    return "\n".join(lines) + "\n"


def _fmt(m: float, ci) -> str:
    return f"{m:.4g} [{ci[0]:.4g}, {ci[1]:.4g}]"
