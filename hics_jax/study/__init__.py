"""The paper's study: runs, claims C1–C7 with verdicts, figures, the report, and paired
comparisons of two setups on the same roads."""

from ._claims import CLAIMS, compare, evaluate_claims
from ._compare import MetricComparison, SetupComparison, compare_lap_times, compare_setups
from ._paired import PairedComparison, paired
from ._reproduce import reproduce
from ._sensitivity import sensitivity

__all__ = [
    "CLAIMS",
    "MetricComparison",
    "PairedComparison",
    "SetupComparison",
    "compare",
    "compare_lap_times",
    "compare_setups",
    "evaluate_claims",
    "paired",
    "reproduce",
    "sensitivity",
]
