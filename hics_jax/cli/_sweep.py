"""``hics sweep STUDY.toml --out DIR``: resumable sweeps over setups, grids and seeds."""

from __future__ import annotations

import argparse
import os

from ._common import as_flags, positive_int


def _env_int(name: str, default: int) -> int:
    """An integer default from the environment; a bad value is refused when parsed."""
    text = os.environ.get(name, "").strip()
    return int(text) if text.lstrip("-").isdigit() else default


NAME = "sweep"
HELP = "run a sweep study (setups × scenarios × parameter grid × seeds), resumable"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("study", metavar="STUDY.toml", help="the study file (docs/sweeps.md)")
    p.add_argument("--out", required=True, help="output folder (chunks, manifest, results.nc)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep")
    p.add_argument("--overwrite", action="store_true", help="discard existing results first")
    p.add_argument("--coordinator", default=os.environ.get("HICS_COORDINATOR"),
                   help="host:port of process 0 for jax.distributed (or $HICS_COORDINATOR)")
    p.add_argument("--num-processes", type=positive_int("--num-processes"),
                   default=_env_int("HICS_NUM_PROCESSES", 1),
                   help="processes sharing the sweep (or $HICS_NUM_PROCESSES)")
    p.add_argument("--process-id", type=positive_int("--process-id", 0),
                   default=_env_int("HICS_PROCESS_ID", 0),
                   help="this process's index, below --num-processes (or $HICS_PROCESS_ID)")
    p.add_argument("--distributed", action="store_true",
                   help="initialise jax.distributed from the cluster environment (SLURM, ...)")
    p.add_argument("--progress", action="store_true", help="force the progress bar on")


def run(args: argparse.Namespace) -> dict:
    from .._errors import InputError
    from ..sweep import load_study, run_sweep

    if args.resume and args.overwrite:
        raise InputError("--resume, --overwrite: give one, not both (--resume continues the "
                         "folder's sweep, --overwrite discards it)")
    pid, nproc = args.process_id, args.num_processes
    if args.coordinator or args.distributed:
        import jax

        try:
            if args.coordinator:
                jax.distributed.initialize(coordinator_address=args.coordinator,
                                           num_processes=nproc, process_id=pid)
            else:
                jax.distributed.initialize()
        except Exception as err:  # bad address, wrong counts, cluster not detected
            raise InputError(f"--coordinator: cannot start jax.distributed ({err})") from None
        pid, nproc = jax.process_index(), jax.process_count()
    elif nproc > 1:
        raise InputError("--num-processes > 1 needs --coordinator or --distributed")
    if pid >= nproc:
        raise InputError(f"--process-id: {pid} is not below --num-processes {nproc}")
    study = load_study(args.study)
    from ._budget import check_sweep

    check_sweep(study, args.max_memory)  # before any chunk is computed
    try:
        return run_sweep(study, args.out, resume=args.resume, overwrite=args.overwrite,
                         process_id=pid, num_processes=nproc,
                         progress=True if args.progress else None)
    except InputError as err:
        raise as_flags(err, "out", "resume", "overwrite") from None


def render(payload: dict) -> str:
    lines = [f"sweep in {payload['out']}: {payload['units_computed']} units computed, "
             f"{payload['units_skipped']} kept from before, of {payload['units_total']} "
             f"({payload['wall_time_s']:.1f} s)"]
    if "results" in payload:
        lines.append(f"{payload['points']} points, {payload['failed_points']} with a failed "
                     f"seed ({payload['failed_seeds']} failed seeds)")
        lines.append(f"wrote {payload['results']}")
    else:
        lines.append(f"process {payload['process_id']} of {payload['num_processes']}: "
                     "process 0 assembles the results")
    return "\n".join(lines)
