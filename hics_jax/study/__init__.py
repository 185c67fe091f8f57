"""The paper's study: runs, claims C1–C7 with verdicts, figures and the report."""

from ._claims import CLAIMS, compare, evaluate_claims
from ._reproduce import reproduce

__all__ = ["CLAIMS", "compare", "evaluate_claims", "reproduce"]
