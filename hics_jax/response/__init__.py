"""The responses ride engineers read: transient event tests, frequency responses, mode shapes.

- :func:`event_response` drives a setup over discrete road events (bump, pothole, kerb,
  step; :class:`~hics_jax.inputs.RoadEvent`) and reports peak tyre load, peak travel and
  time to settle per wheel; :func:`plot_event_response` draws it.
- :func:`transmissibility` gives the road-to-body, wheel-road and tyre-load gains of the
  linearised model; :func:`plot_frf` draws one or more setups with their modes marked.
- :func:`plot_modes` draws each mode shape on a side and a front view of the car.
"""

from ._frf import (
    BAND_HZ,
    FRF_OUTPUTS,
    FRF_UNITS,
    Transmissibility,
    plot_frf,
    plot_modes,
    transmissibility,
)
from ._transient import EventResponse, event_response, plot_event_response, settle_time

__all__ = [
    "BAND_HZ",
    "FRF_OUTPUTS",
    "FRF_UNITS",
    "EventResponse",
    "Transmissibility",
    "event_response",
    "plot_event_response",
    "plot_frf",
    "plot_modes",
    "settle_time",
    "transmissibility",
]
