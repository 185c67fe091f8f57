"""Results of a Monte Carlo run: per-seed metrics, status, aggregates, dataset and files."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from .._io import atomic_path
from .._stats import summarize

STATUS_MEANING = "0 ok, 1 solver failed, 2 non-finite, 3 diverged (motion RMS > 1 m or 1 rad)"


@dataclass
class Results:
    """Per-seed metrics of one setup on one scenario.

    Attributes:
        metrics: name → array of shape ``(n_seeds,)`` (names and SI units: docs/conventions.md).
        status: per-seed code: 0 ok, 1 solver failed (step budget or step size), 2
            non-finite metrics, 3 diverged (finite but a body or wheel motion RMS over 1 m
            or 1 rad). Failed seeds are left out of :meth:`aggregate`.
        seeds: the seed indices; ``master_seed`` the study's master seed.
        histories: optional ``(n_seeds, n_save, 19)`` outputs then road heights.
        solver: the method's name; ``step`` how its step was chosen: ``{"step": s,
            "error": the measured bound on the worst RMS/std relative error, "rule":
            "pilot" | "a-priori" | "fixed" | "adaptive", "tolerance": the metric tolerance,
            "exposure": the pilot seeds' largest time on the kinks}``, and for a pilot's
            step the per-seed check's ``"seeds_checked"``, ``"seeds_refined"`` (they keep a
            finer solve: ``num_steps`` says which) and ``"seeds_unconverged"``.

    Example:
        >>> import tempfile, pathlib, hics_jax
        >>> res = hics_jax.simulate(hics_jax.load_setup("bs19-passive"),
        ...                         hics_jax.ConstantSpeed(duration=1.0), seeds=3)
        >>> res.n_failed, res.aggregate()["bounce_rms"]["n"], len(res.per_seed()["pitch_std"])
        (0, 3, 3)
        >>> ds = res.to_dataset()
        >>> ds["bounce_rms"].dims, ds["bounce_rms"].attrs["units"]
        (('seed',), 'm')
        >>> path = res.save(pathlib.Path(tempfile.mkdtemp()) / "run.nc")
        >>> back = hics_jax.Results.load(path)
        >>> bool((back.metrics["roll_rms"] == res.metrics["roll_rms"]).all())
        True
    """

    setup_name: str
    model: str
    scenario: dict
    seeds: np.ndarray
    master_seed: int
    metrics: dict[str, Any]
    status: Any
    num_steps: Any = None
    histories: Any = None
    history_times: Any = None
    dtype: str = "float64"
    solver: str = "tsit5"
    step: dict | None = None  # engine/_accuracy.StepChoice.as_json(): step, error, rule, tol

    @property
    def ok(self) -> np.ndarray:
        return np.asarray(self.status) == 0

    @property
    def n_failed(self) -> int:
        return int((~self.ok).sum())

    def masked(self) -> dict[str, np.ndarray]:
        """Per-seed metrics as float arrays, NaN where the seed failed: the one way a
        failed seed is kept out of paired statistics (which drop NaN on either side).

        Example:
            >>> r = Results("car", "passive", {}, np.arange(3), 0,
            ...             {"bounce_rms": np.array([1.0, 2.0, 3.0])}, np.array([0, 3, 0]))
            >>> r.masked()["bounce_rms"].tolist()
            [1.0, nan, 3.0]
        """
        ok = self.ok
        return {k: np.where(ok, np.asarray(v, float), np.nan) for k, v in self.metrics.items()}

    def per_seed(self) -> dict[str, list]:
        """Per-seed values; failed seeds are ``None`` (never a bare NaN)."""
        ok = self.ok
        return {k: [float(x) if o else None for x, o in zip(np.asarray(v), ok, strict=True)]
                for k, v in self.metrics.items()}

    def aggregate(self) -> dict[str, dict]:
        """``{name: {"mean", "std", "ci95": [lo, hi], "n"}}`` over the successful seeds."""
        ok = self.ok
        return {k: summarize(np.asarray(v)[ok]) for k, v in self.metrics.items()}

    def to_dataset(self):
        """An ``xarray.Dataset`` with dim ``seed``, one variable per metric, plus ``status``."""
        import xarray as xr

        from ._metrics import UNITS

        data = {}
        for k, v in self.metrics.items():
            base = k.rsplit("_", 1)[0]
            data[k] = ("seed", np.asarray(v, float), {"units": UNITS.get(base, "")})
        data["status"] = ("seed", np.asarray(self.status, np.int32),
                          {"meaning": STATUS_MEANING})
        if self.num_steps is not None:
            data["num_steps"] = ("seed", np.asarray(self.num_steps, np.int64))
        attrs = {
            "setup": self.setup_name,
            "model": self.model,
            "scenario": json.dumps(self.scenario),
            "master_seed": self.master_seed,
            "dtype": self.dtype,
            "solver": self.solver,
            "step": json.dumps(self.step),
        }
        return xr.Dataset(data, coords={"seed": np.asarray(self.seeds, np.int64)}, attrs=attrs)

    def save(self, path: str | Path) -> Path:
        """Write the dataset as netCDF (``.nc``, via h5netcdf) and return the path."""
        path = Path(path)
        if path.suffix != ".nc":
            raise InputError(f"results path: expected a .nc file, got {path.name!r}")
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:  # a reader never sees half a file
            self.to_dataset().to_netcdf(tmp, engine="h5netcdf")
        return path

    @classmethod
    def load(cls, path: str | Path) -> Results:
        import xarray as xr

        with xr.open_dataset(path, engine="h5netcdf") as ds:
            ds = ds.load()
        names = [k for k in ds.data_vars if k not in ("status", "num_steps")]
        return cls(
            setup_name=ds.attrs["setup"],
            model=ds.attrs["model"],
            scenario=json.loads(ds.attrs["scenario"]),
            seeds=ds["seed"].values,
            master_seed=int(ds.attrs["master_seed"]),
            metrics={k: ds[k].values for k in names},
            status=ds["status"].values,
            num_steps=ds["num_steps"].values if "num_steps" in ds else None,
            dtype=ds.attrs.get("dtype", "float64"),
            solver=ds.attrs.get("solver", ""),
            step=json.loads(ds.attrs.get("step", "null")),
        )
