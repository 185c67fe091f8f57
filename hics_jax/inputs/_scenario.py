"""Scenarios: what the car does while it drives over the road.

A scenario becomes a :class:`~hics_jax.inputs.LapTrace`, a uniform time table of
``s, v, a_long, a_lat`` that the vector field reads by direct indexing with
:func:`~hics_jax.inputs.trace_eval` (``s`` is the exact integral of the piecewise-linear
speed, so the rear wheels see the front road ``wheelbase / v`` later, at any speed).
"""

from __future__ import annotations

import math
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._setup import Vehicle
from ._trace import LapTrace, read_trace_csv, trace_from_arrays


def trace_astype(trace: LapTrace, dtype) -> LapTrace:
    """The same trace with its arrays in ``dtype`` (float32 runs)."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), trace)


class ConstantSpeed(eqx.Module):
    """Straight-line running at constant speed; the road is the only excitation.

    The paper's case is the default: 25 m/s for 24 s.

    Example:
        >>> tr = ConstantSpeed(speed=20.0, duration=2.0).trace()
        >>> tr.lap_time, tr.distance
        (2.0, 40.0)
    """

    speed: float = 25.0
    duration: float = 24.0

    def __check_init__(self):
        for key in ("speed", "duration"):
            val = getattr(self, key)
            ok = isinstance(val, int | float) and not isinstance(val, bool)
            if not (ok and math.isfinite(val) and val > 0):
                raise InputError(f"{key}: must be a finite number > 0, got {val!r}")

    @property
    def name(self) -> str:
        return "constant"

    def trace(self, vehicle: Vehicle | None = None) -> LapTrace:
        t = np.array([0.0, float(self.duration)])
        v = np.full(2, float(self.speed))
        return trace_from_arrays(t, v, np.zeros(2), np.zeros(2), name="constant speed")

    def describe(self) -> dict:
        return {"type": "constant", "speed_mps": self.speed, "duration_s": self.duration}


class Lap(eqx.Module):
    """A lap: from the built-in quasi-steady lap simulator on a track, or from a CSV trace.

    Args:
        track: ``"fs-paper"``, a track TOML path, or a CSV trace path (``t, v, a_long,
            a_lat``).
        dt: time step of the trace table, s.
        smoothing: for a CSV trace only: 0 (the default) takes it as it is; a time in
            seconds smooths its accelerations over that window (:func:`smooth_trace`).

    Example:
        >>> import hics_jax
        >>> lap = hics_jax.Lap(track="fs-paper")
        >>> tr = lap.trace(hics_jax.load_vehicle("bs19"))
        >>> lap.describe(), round(tr.lap_time, 2), round(tr.distance, 1)
        ({'type': 'lap', 'track': 'fs-paper'}, 19.62, 259.5)
    """

    track: str = "fs-paper"
    dt: float = 0.01
    smoothing: float = 0.0

    @property
    def name(self) -> str:
        return "lap"

    def trace(self, vehicle: Vehicle) -> LapTrace:
        """The lap trace (``t, s, v, a_long, a_lat``) for this vehicle."""
        from ._lapsim import simulate_lap

        if str(self.track).lower().endswith(".csv"):
            return read_trace_csv(Path(self.track), smoothing=self.smoothing)
        return simulate_lap(vehicle, self.track, dt=self.dt).trace

    def describe(self) -> dict:
        out = {"type": "lap", "track": str(self.track)}
        if self.smoothing:
            out["trace_smoothing_s"] = float(self.smoothing)
        return out
