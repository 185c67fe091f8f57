"""Running a sweep: chunk files written atomically, resumption, several processes, assembly.

Layout of an output folder::

    OUT/manifest.json      the study's digest; a resume must match it
    OUT/chunks/*.npz       one finished unit each: (setup, scenario, point, seed chunk)
    OUT/results.nc         the assembled dataset (written last, atomically)

A unit's file appears only once it is complete (written to a temporary name, then renamed),
so a run killed at any moment, even by SIGKILL, or stopped by a full disk, leaves only whole
units behind; a resumed run recomputes exactly the missing ones. The manifest also holds the
resolved inputs (every setup value, the scenarios, the road and the solver): a resume whose
inputs differ, say after a setup file was edited, is refused with the change named. Per-seed
numbers depend only on ``(master_seed, seed_index, setup, scenario)``, so the assembled file
is bitwise the same whether the run was interrupted, chunked differently across processes, or
run on more devices.
"""

from __future__ import annotations

import io
import json
import shutil
import sys
import time
import warnings
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .._config import load_setup
from .._errors import InputError
from .._io import atomic_path, atomic_write_bytes, atomic_write_text
from ..engine import METRICS, STATUS_MEANING, simulate
from ..optimize import set_values
from ._digest import describe_change
from ._study import SweepStudy


def _unit_name(u: tuple[int, int, int, int]) -> str:
    return "u_s{}_c{}_p{}_k{}.npz".format(*u)


def _read_manifest(manifest: Path) -> dict:
    try:
        return json.loads(manifest.read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"out: cannot read {manifest} ({err})") from None


def _check_same_study(study: SweepStudy, out: Path, manifest: Path, what: str) -> None:
    """Refuse a folder whose chunks were computed from other inputs, naming what changed."""
    have = _read_manifest(manifest)
    if have.get("digest") == study.digest:
        return
    change = (describe_change(have["parts"], study.parts, _point_units(study))
              if "parts" in have else None)
    if change is None:
        change = f"it belongs to a different study (digest {have.get('digest')}, " \
                 f"this study {study.digest})"
    raise InputError(f"{what}: {out}: {change}; its chunks would mix two computations "
                     "(start again with overwrite=True, or use another out folder)")


def _point_units(study: SweepStudy) -> dict[str, str]:
    """The SI unit of each grid value, by its path in the study's description."""
    from .._registry import kind_of
    from .._units import SI_UNITS

    units = {}
    for j, nm in enumerate(study.param_names):
        unit = SI_UNITS[kind_of(nm)].replace("dimensionless", "")
        for i in range(len(study.points)):
            units[f"points[{i}][{j}]"] = unit
    return units


def _prepare_out(study: SweepStudy, out: Path, resume: bool, overwrite: bool,
                 num_processes: int) -> None:
    if resume and overwrite:
        raise InputError("resume, overwrite: give one, not both (resume continues the folder's "
                         "sweep, overwrite discards it)")
    manifest = out / "manifest.json"
    if out.exists() and any(out.iterdir()):
        if overwrite:
            shutil.rmtree(out)
        elif not resume:
            raise InputError(
                f"out: {out} already holds results; pass resume=True to continue it or "
                "overwrite=True to start again"
            )
        elif manifest.exists():
            _check_same_study(study, out, manifest, "resume")
            if num_processes == 1:  # nobody else is writing: drop a killed run's temp files
                for tmp in [*out.glob(".*.tmp"), *out.glob("chunks/.*.tmp")]:
                    tmp.unlink(missing_ok=True)
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    if not manifest.exists():
        atomic_write_text(manifest, json.dumps(
            {"digest": study.digest, "name": study.name, "parts": study.parts}, indent=1))


def _wait_for_manifest(study: SweepStudy, out: Path, timeout: float) -> None:
    manifest = out / "manifest.json"
    deadline = time.monotonic() + timeout
    while not manifest.exists():
        if time.monotonic() > deadline:
            raise InputError(f"sweep: process 0 did not prepare {out} within {timeout} s")
        time.sleep(0.2)
    _check_same_study(study, out, manifest, "out")
    (out / "chunks").mkdir(parents=True, exist_ok=True)


def point_setup(study, setup, i_pt: int):
    """``setup`` at grid point ``i_pt`` of the study.

    A short name applies to every setup; a qualified one (``his.k_r``) to the setups of its
    own model only.

    Example:
        >>> import numpy as np, hics_jax
        >>> from types import SimpleNamespace
        >>> study = SimpleNamespace(param_names=("his.k_r", "mr_f"), points=np.array([[1e6, 1.9]]))
        >>> p = point_setup(study, hics_jax.load_setup("bs19-passive"), 0)
        >>> float(p.suspension.k_r), float(p.suspension.mr_f)  # passive k_r untouched
        (9172.0, 1.9)
        >>> float(point_setup(study, hics_jax.load_setup("bs19-his"), 0).suspension.k_r)
        1000000.0
    """
    vals = {n: jnp.asarray(float(v)) for n, v in
            zip(study.param_names, study.points[i_pt], strict=True)
            if "." not in n or n.startswith(f"{setup.model}.")}
    return set_values(setup, vals) if vals else setup


def _compute_unit(study: SweepStudy, setups: list, u: tuple[int, int, int, int]) -> bytes:
    """One unit's per-seed metrics and status, as the bytes of an ``.npz`` file."""
    i_set, i_sc, i_pt, i_ch = u
    setup = point_setup(study, setups[i_set], i_pt)
    part = study.seed_indices[i_ch * study.chunk_size : (i_ch + 1) * study.chunk_size]
    # Pad a short last chunk to the full size so that every unit reuses one compilation.
    padded = np.concatenate([part, np.full(study.chunk_size - part.size, part[0])])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # failures are counted in assemble
        res = simulate(setup, study.scenarios[i_sc][1], padded, master_seed=study.master_seed,
                       road=study.road, solver=study.solver,
                       chunk_size=min(study.chunk_size, 256), progress=False)
    n = part.size
    buf = io.BytesIO()
    np.savez(buf, metrics=np.stack([np.asarray(res.metrics[k], np.float64)[:n]
                                    for k in METRICS]),
             status=np.asarray(res.status, np.int32)[:n], seeds=part)
    return buf.getvalue()


def _wait_for_units(units: list, chunks: Path, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not all((chunks / _unit_name(u)).exists() for u in units):
        if time.monotonic() > deadline:
            raise InputError(f"sweep: other processes did not finish within {timeout} s")
        time.sleep(0.5)


def run_sweep(
    study: SweepStudy,
    out: str | Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    process_id: int = 0,
    num_processes: int = 1,
    progress: bool | None = None,
    wait_timeout: float = 3600.0,
) -> dict:
    """Run (or resume) a sweep and assemble ``OUT/results.nc``.

    Args:
        study: from :func:`load_study`.
        out: the output folder.
        resume: continue an interrupted run (only missing units are computed).
        overwrite: delete existing results first.
        process_id, num_processes: this process's share of the units (unit ``i`` belongs to
            process ``i mod num_processes``); process 0 assembles the result once every
            unit's file exists (a shared filesystem is assumed).
        progress: tqdm bar on stderr (default: on when stderr is a terminal).

    Returns:
        A summary: units computed and skipped, failed seeds and points, wall time, the path.

    Example:
        >>> import tempfile
        >>> from pathlib import Path
        >>> from hics_jax.sweep import load_study
        >>> d = Path(tempfile.mkdtemp())
        >>> _ = (d / "study.toml").write_text('''
        ... setups = ["bs19-passive"]
        ... seeds = 2
        ... chunk_size = 1
        ... [[scenario]]
        ... type = "constant"
        ... duration = "1 s"
        ... [grid]
        ... k_f = ["6 N/mm", "8 N/mm"]
        ... ''')
        >>> study = load_study(d / "study.toml")
        >>> r = run_sweep(study, d / "out", progress=False)
        >>> r["units_computed"], r["failed_seeds"], r["points"], len(r["point_means"]["bounce_rms"])
        (4, 0, 2, 2)
        >>> r = run_sweep(study, d / "out", resume=True, progress=False)  # nothing left to do
        >>> r["units_computed"], r["units_skipped"]
        (0, 4)
    """
    t0 = time.perf_counter()
    out = Path(out)
    primary = process_id == 0
    if primary:
        _prepare_out(study, out, resume, overwrite, num_processes)
    else:
        # Let process 0 inspect the folder first (and refuse it if need be); then join.
        _wait_for_manifest(study, out, wait_timeout)
    chunks = out / "chunks"
    units = study.units()
    mine = [u for i, u in enumerate(units) if i % num_processes == process_id]
    todo = [u for u in mine if not (chunks / _unit_name(u)).exists()]
    setups = [load_setup(s) for s in study.setups]
    show = sys.stderr.isatty() if progress is None else progress
    bar = None
    if show:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(mine), initial=len(mine) - len(todo), unit="chunk",
                   desc=f"sweep {study.name}", file=sys.stderr)
    try:
        for u in todo:
            # Whole or absent: a run killed here, or a full disk, leaves only finished units.
            atomic_write_bytes(chunks / _unit_name(u), _compute_unit(study, setups, u))
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    summary = {"out": str(out), "units_total": len(units), "units_mine": len(mine),
               "units_computed": len(todo), "units_skipped": len(mine) - len(todo),
               "process_id": process_id, "num_processes": num_processes}
    if primary:
        _wait_for_units(units, chunks, wait_timeout)
        summary.update(assemble(study, out))
    summary["wall_time_s"] = time.perf_counter() - t0
    return summary


def _netcdf_bytes(ds) -> bytes | None:
    """The dataset as netCDF-4 bytes, or None where this xarray cannot write them in memory.

    Writing to memory first keeps HDF5 away from a full disk: a failed HDF5 write can crash
    the process (h5py segfaults in its clean-up), whereas a failed write of plain bytes is an
    ``OSError`` that stops the sweep with one line, keeping every chunk.
    """
    try:
        return bytes(ds.to_netcdf(engine="h5netcdf"))
    except ValueError:  # older xarray writes bytes with the scipy (netCDF-3) engine only
        return None


def assemble(study: SweepStudy, out: str | Path) -> dict:
    """Gather every unit file into ``OUT/results.nc`` (dims setup, scenario, param, seed).

    Example:
        >>> import tempfile, xarray as xr
        >>> from pathlib import Path
        >>> from hics_jax.sweep import load_study
        >>> d = Path(tempfile.mkdtemp())
        >>> _ = (d / "study.toml").write_text('''
        ... setups = ["bs19-passive"]
        ... seeds = 2
        ... chunk_size = 1
        ... [[scenario]]
        ... type = "constant"
        ... duration = "1 s"
        ... ''')
        >>> study = load_study(d / "study.toml")
        >>> _ = run_sweep(study, d / "out", progress=False)
        >>> (d / "out" / "results.nc").unlink()  # the chunk files are all it needs
        >>> a = assemble(study, d / "out")
        >>> a["failed_seeds"], a["point_ok_seeds"]
        (0, [2])
        >>> with xr.open_dataset(a["results"], engine="h5netcdf") as ds:
        ...     dict(ds.sizes), ds["seed"].values.tolist()
        ({'setup': 1, 'scenario': 1, 'param': 1, 'seed': 2}, [0, 1])
    """
    import xarray as xr

    out = Path(out)
    from ..engine import UNITS

    n_set, n_sc, n_pt = len(study.setups), len(study.scenarios), max(len(study.points), 1)
    shape = (n_set, n_sc, n_pt, study.seeds)
    metrics = np.full((len(METRICS), *shape), np.nan)
    status = np.full(shape, -1, np.int32)
    for u in study.units():
        i_set, i_sc, i_pt, i_ch = u
        with np.load(out / "chunks" / _unit_name(u)) as z:
            sl = slice(i_ch * study.chunk_size, i_ch * study.chunk_size + z["status"].size)
            metrics[:, i_set, i_sc, i_pt, sl] = z["metrics"]
            status[i_set, i_sc, i_pt, sl] = z["status"]
    ok = status == 0
    dims = ("setup", "scenario", "param", "seed")
    data = {k: (dims, np.where(ok, metrics[i], np.nan), {"units": UNITS[k.rsplit("_", 1)[0]]})
            for i, k in enumerate(METRICS)}
    data["status"] = (dims, status, {"meaning": STATUS_MEANING})
    coords = {"setup": list(study.setup_names), "scenario": [s for s, _ in study.scenarios],
              "param": np.arange(n_pt), "seed": study.seed_indices}
    for j, nm in enumerate(study.param_names):
        coords[nm] = ("param", study.points[:, j])
    ds = xr.Dataset(data, coords=coords, attrs={
        "study": study.name, "digest": study.digest, "master_seed": study.master_seed,
        "iso_class": study.road.iso_class, "road_file": study.road.file or "",
        "note": "failed seeds are NaN and flagged in status",
    })
    path = out / "results.nc"
    data = _netcdf_bytes(ds)
    if data is not None:
        atomic_write_bytes(path, data)
    else:  # this xarray cannot write to memory: through a temporary file beside the target
        with atomic_path(path) as tmp:
            ds.to_netcdf(tmp, engine="h5netcdf")
    failed_points = int(np.sum(np.any(~ok, axis=-1)))
    # NaN-free aggregates: means over each point's successful seeds (None if none succeeded).
    n_ok = ok.sum(-1)
    agg = {}
    for k in ("bounce_rms", "roll_rms", "pitch_rms", "wheel_road_FL_rms", "tyre_load_FL_std"):
        i = METRICS.index(k)
        tot = np.where(ok, metrics[i], 0.0).sum(-1)
        mean = np.where(n_ok > 0, tot / np.maximum(n_ok, 1), np.nan)
        agg[k] = [None if not np.isfinite(x) else float(x) for x in mean.ravel()]
    return {"results": str(path), "failed_seeds": int((~ok).sum()),
            "n_failed": int((~ok).sum()), "n_seed_runs": int(ok.size),
            "failed_points": failed_points, "points": n_set * n_sc * n_pt,
            "point_means": agg, "point_ok_seeds": [int(x) for x in n_ok.ravel()]}
