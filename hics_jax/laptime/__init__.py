"""The lap time a setup buys: the ride feeds grip and downforce back into the lap.

A load-sensitive tyre (:mod:`._tyre`), an aero map (:mod:`._aero`), the point-mass lap in JAX
(:mod:`._lapsim`) and the fixed point of ride and lap (:mod:`._coupling`); docs/laptime.md.
"""

from ._aero import aero_factor, check_aero
from ._axle import BS19_MU, AxleCar, calibrate_mu, lltd_curve, steady_transfer
from ._axle import build_mesh as build_axle_mesh
from ._axle import run_lap as run_axle_lap
from ._coupling import (
    TERMS,
    ZERO,
    LapTimeConfig,
    LapTimeNotConverged,
    LapTimeResult,
    lap_time,
    lap_trace,
)
from ._implicit import AxleLapConfig, AxleLapResult, axle_lap_time, fixed_point_map
from ._lapsim import SOFTMIN_WIDTH, LapCar, LapMesh, build_mesh, run_lap, soft_min
from ._plots import plot_time_loss
from ._tyre import check_friction, friction, grip_change

__all__ = [
    "BS19_MU",
    "SOFTMIN_WIDTH",
    "TERMS",
    "ZERO",
    "AxleCar",
    "AxleLapConfig",
    "AxleLapResult",
    "LapCar",
    "LapMesh",
    "LapTimeConfig",
    "LapTimeNotConverged",
    "LapTimeResult",
    "aero_factor",
    "axle_lap_time",
    "build_axle_mesh",
    "build_mesh",
    "calibrate_mu",
    "check_aero",
    "check_friction",
    "fixed_point_map",
    "friction",
    "grip_change",
    "lap_time",
    "lap_trace",
    "lltd_curve",
    "plot_time_loss",
    "run_axle_lap",
    "run_lap",
    "soft_min",
    "steady_transfer",
]
