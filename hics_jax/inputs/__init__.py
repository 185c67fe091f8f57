"""Inputs that excite the models: ISO 8608 roads, tracks, the lap simulator and traces.

- Roads (SPEC §6.1): :func:`iso8608_road` generates one seed of a two-track road on a
  uniform grid (jittable, vmappable over seeds); :func:`road_eval` gives height and slope at
  any distance with a C1 cubic Hermite interpolant; :func:`road_batch` and
  :func:`road_batch_eval` do the same for a batch of roads driven at one distance.
- Tracks (SPEC §6.2): :func:`load_track` reads a TOML ``[[segment]]`` list.
- Lap simulation: :func:`simulate_lap` is a quasi-steady point-mass lap simulator (the open
  equivalent of OptimumLap) that returns the lap on a distance mesh and a :class:`LapTrace`
  on a uniform time grid; :func:`read_trace_csv` reads the same structure from a CSV.
- :func:`trace_eval` evaluates a trace at any time inside JAX.
"""

from ._lapsim import LapSimResult, PointMass, simulate_lap
from ._plots import (
    ggv_envelope,
    plot_ggv,
    plot_lap,
    plot_lap_traces,
    plot_road,
    plot_track_map,
    welch_psd,
)
from ._road import (
    ISO_BAND,
    ISO_CLASSES,
    N0,
    Road,
    RoadBatch,
    iso8608_road,
    iso_class_k,
    iso_level,
    iso_psd,
    iso_rms,
    isotropic_coherence,
    road_batch,
    road_batch_eval,
    road_eval,
    road_spectrum,
)
from ._trace import (
    STEP_JERK,
    TRACE_COLUMNS,
    LapTrace,
    TraceSample,
    largest_jerk,
    load_trace,
    read_trace_csv,
    smooth_trace,
    trace_eval,
    trace_from_arrays,
    write_trace_csv,
)
from ._track import BUILTIN_TRACKS, Segment, Track, load_track, track_from_dict

__all__ = [
    "BUILTIN_TRACKS",
    "ISO_BAND",
    "ISO_CLASSES",
    "N0",
    "STEP_JERK",
    "TRACE_COLUMNS",
    "LapSimResult",
    "LapTrace",
    "PointMass",
    "Road",
    "RoadBatch",
    "Segment",
    "TraceSample",
    "Track",
    "ggv_envelope",
    "iso8608_road",
    "iso_class_k",
    "iso_level",
    "iso_psd",
    "iso_rms",
    "isotropic_coherence",
    "largest_jerk",
    "load_trace",
    "load_track",
    "plot_ggv",
    "plot_lap",
    "plot_lap_traces",
    "plot_road",
    "plot_track_map",
    "read_trace_csv",
    "road_batch",
    "road_batch_eval",
    "road_eval",
    "road_spectrum",
    "simulate_lap",
    "smooth_trace",
    "trace_eval",
    "trace_from_arrays",
    "track_from_dict",
    "welch_psd",
    "write_trace_csv",
]
