"""``hics reproduce``: the paper's Section 3 study: figures, tables, claims and results."""

from __future__ import annotations

import argparse

from ._common import positive_int

NAME = "reproduce"
HELP = "run the paper's study on both built-ins and both scenarios; write figures and claims"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="reproduce_out", help="output folder (default reproduce_out)")
    p.add_argument("--seeds", type=positive_int("--seeds", 2), default=20,
                   help="road seeds per run (default 20, as in the paper)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--no-like-for-like", action="store_true",
                   help="skip the like-for-like pairs (bs19-his-matched, the -targets cars)")
    p.add_argument("--sensitivity", default=None,
                   help="a hics sensitivity output folder: name the factors that flip each claim")


def run(args: argparse.Namespace) -> dict:
    from ..study import reproduce

    return reproduce(args.out, args.seeds, quiet=args.quiet or args.json,
                     like_for_like=not args.no_like_for_like, sensitivity=args.sensitivity)


def render(payload: dict) -> str:
    lines = [f"reproduction with {payload['seeds']} seeds written to {payload['out']} "
             f"({payload['wall_time_s']:.0f} s)"]
    for cid, c in payload["claims"].items():
        lines.append(f"  {cid} ({c['scenario']}): {c['claim']}: "
                     f"{'holds' if c['holds'] else 'DOES NOT HOLD'}")
    lines.append(f"  see {payload['out']}/report.md and {payload['out']}/claims.md")
    return "\n".join(lines)
