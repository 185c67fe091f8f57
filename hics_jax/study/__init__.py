"""The paper's study: runs, claims C1–C7 with verdicts, figures, the report, and paired
comparisons of two setups on the same roads."""

from ._claims import CLAIMS, compare, evaluate_claims
from ._compare import MetricComparison, SetupComparison, compare_lap_times, compare_setups
from ._paired import PairedComparison, paired
from ._reproduce import reproduce
from ._sensitivity import BUILTIN_FACTORS, READING_FACTORS, sensitivity
from ._targets import (
    DERIVED,
    ZETA_TARGET,
    design_summary,
    like_for_like,
    stiffness_reading_table,
    warp_matched,
    write_builtins,
)

__all__ = [
    "BUILTIN_FACTORS",
    "CLAIMS",
    "DERIVED",
    "READING_FACTORS",
    "ZETA_TARGET",
    "MetricComparison",
    "PairedComparison",
    "SetupComparison",
    "compare",
    "compare_lap_times",
    "compare_setups",
    "design_summary",
    "evaluate_claims",
    "like_for_like",
    "paired",
    "reproduce",
    "sensitivity",
    "stiffness_reading_table",
    "warp_matched",
    "write_builtins",
]
