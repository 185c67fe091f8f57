"""``hics sensitivity``: each claim's verdict under one-factor-at-a-time changes."""

from __future__ import annotations

import argparse

from ._common import positive_int

NAME = "sensitivity"
HELP = ("every claim's verdict (C1-C7) under one-factor-at-a-time changes of dampings, "
        "readings, tyres, roads and lap input, and its share of the reading space per pair "
        "(robustness); table, Markdown and a tornado figure per claim")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", type=positive_int("--seeds", 3), default=12,
                   help="road seeds per run, the same for every level and car (12)")
    p.add_argument("--out", default="sensitivity_out",
                   help="output folder; finished runs in it are kept and skipped")
    p.add_argument("--factor", action="append", default=None,
                   help="a factor to vary (repeatable; default all built-in ones); a "
                        "parameter name such as his.c_r scales it by 0.03 ... 3")
    p.add_argument("--master-seed", type=positive_int("--master-seed", 0), default=0,
                   help="the study's master seed")
    p.add_argument("--process-id", type=positive_int("--process-id", 0), default=0,
                   help="this process's index, below --num-processes")
    p.add_argument("--num-processes", type=positive_int("--num-processes"), default=1,
                   help="processes sharing the runs")
    p.add_argument("--no-figures", action="store_true", help="skip the tornado figures")
    p.add_argument("--pairs", default=None,
                   help="comma-separated pairs whose reading grid is run (default all: "
                        "paper,matched,targets,realistic; 'none' for the one-factor study "
                        "alone)")
    p.add_argument("--max-batch", type=positive_int("--max-batch"), default=None,
                   help="at most this many setups per batched engine call (default: one "
                        "call per scenario and road)")


def run(args: argparse.Namespace) -> dict:
    from .._errors import InputError
    from ..study import sensitivity

    if args.process_id >= args.num_processes:
        raise InputError(f"--process-id: must be < --num-processes ({args.num_processes}), "
                         f"got {args.process_id}")
    pairs = None if args.pairs is None else () if args.pairs == "none" else tuple(
        x.strip() for x in args.pairs.split(","))
    try:
        return sensitivity(args.out, args.seeds, pairs=pairs, max_batch=args.max_batch,
                           factors=tuple(args.factor) if args.factor else None,
                           master_seed=args.master_seed, process_id=args.process_id,
                           num_processes=args.num_processes, figures=not args.no_figures,
                           quiet=False)
    except InputError as err:
        msg = str(err)
        msg = msg.replace("pairs: ", "--pairs: ", 1) if msg.startswith("pairs:") else msg
        raise InputError(msg.replace("sensitivity factor", "--factor", 1)) from None


def render(payload: dict) -> str:
    if "verdicts" not in payload:
        return f"process {payload['process_id']}: computed {payload['runs_computed']} runs"
    names = [f["name"] for f in payload["factors"]]
    lines = [f"seeds {payload['seeds']}, {payload['runs_total']} runs "
             f"({payload['runs_computed']} computed), {payload['wall_time_s']:.0f} s",
             f"{'claim':<6}{'baseline':<15}flipped by"]
    for cid, v in payload["baseline"].items():
        lines.append(f"{cid:<6}{v:<15}{', '.join(payload['flipped_by'][cid]) or '-'}")
    lines.append(f"factors: {', '.join(names)}")
    for k, where in payload.get("implausible", {}).items():
        lines.append(f"unstable seeds (bounce RMS > 0.5 m, not flagged by the solver; "
                     f"counted as failed): {k}: {', '.join(where)}")
    for k, bad in payload.get("not_evaluable", {}).items():
        lines.append(f"not evaluable at {k} (fewer than 2 seeds succeeded on both cars): "
                     f"{', '.join(bad)}")
    for pr, rob in payload.get("robustness", {}).items():
        lines.append(f"reading space, {pr} ({len(payload['reading_space'][pr])} readings): "
                     "holds / fails / undecided")
        for cid, c in rob.items():
            under = payload["power"][pr].get(cid, {}).get("underpowered")
            lines.append(f"  {cid:<4}{100 * c['holds']:>5.0f}%{100 * c['fails']:>6.0f}%"
                         f"{100 * c['undecided']:>6.0f}%  flipped by {len(c['flipped_by'])}"
                         f"{'  (spread half underpowered)' if under else ''}")
    lines.append(f"wrote {payload['out']}/sensitivity.md")
    return "\n".join(lines)
