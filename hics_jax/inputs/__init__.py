"""Inputs that excite the models: ISO 8608 roads, tracks, the lap simulator and traces.

- Roads (docs/inputs.md): :func:`iso8608_road` generates one seed of a two-track road on a
  uniform grid (jittable, vmappable over seeds); :func:`road_eval` gives height and slope at
  any distance with a C1 cubic Hermite interpolant; :func:`road_batch` and
  :func:`road_batch_eval` do the same for a batch of roads driven at one distance.
- Measured roads: :func:`load_profile` reads a CSV of ``s, left, right`` into a
  :class:`RoadProfile` (uniform grid, mean and optionally trend removed) that the engine
  drives over; :func:`classify_profile` estimates its ISO 8608 class, ``Gd(n0)`` and waviness.
- Discrete events: :class:`RoadEvent` (bump, pothole, kerb, step) added to any road.
- Tracks (docs/inputs.md): :func:`load_track` reads a TOML ``[[segment]]`` list.
- Lap simulation: :func:`simulate_lap` is a quasi-steady point-mass lap simulator (the open
  equivalent of OptimumLap) that returns the lap on a distance mesh and a :class:`LapTrace`
  on a uniform time grid; :func:`read_trace_csv` reads the same structure from a CSV.
- :func:`trace_eval` evaluates a trace at any time inside JAX.
"""

from ._classify import (
    CLASS_LIMITS,
    Classification,
    TrackClass,
    classify_profile,
    eq32_class_of,
    iso_class_of,
    plot_classification,
    power_law_profile,
)
from ._events import EVENT_KINDS, RoadEvent, check_road_inputs, compose_road, event_heights
from ._lapsim import (
    POWER_SPEED_FLOOR,
    SPEED_CAP,
    LapSimResult,
    PointMass,
    clothoid_curvature,
    simulate_lap,
)
from ._plots import (
    ggv_envelope,
    plot_ggv,
    plot_lap,
    plot_lap_traces,
    plot_road,
    plot_track_map,
    welch_psd,
)
from ._profile import (
    PROFILE_COLUMNS,
    RoadProfile,
    load_profile,
    profile_from_arrays,
    read_profile_csv,
)
from ._road import (
    AMPLITUDES,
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
    pad_road,
    road_batch,
    road_batch_eval,
    road_eval,
    road_spectrum,
    stored_road,
)
from ._scenario import ConstantSpeed, Lap, trace_astype
from ._trace import (
    STEP_JERK,
    TRACE_COLUMNS,
    LapTrace,
    TraceSample,
    largest_jerk,
    pad_trace,
    read_trace_csv,
    smooth_trace,
    trace_eval,
    trace_from_arrays,
    write_trace_csv,
)
from ._track import BUILTIN_TRACKS, Segment, Track, load_track, track_from_dict

__all__ = [
    "AMPLITUDES",
    "BUILTIN_TRACKS",
    "CLASS_LIMITS",
    "EVENT_KINDS",
    "ISO_BAND",
    "ISO_CLASSES",
    "N0",
    "POWER_SPEED_FLOOR",
    "PROFILE_COLUMNS",
    "SPEED_CAP",
    "STEP_JERK",
    "TRACE_COLUMNS",
    "Classification",
    "ConstantSpeed",
    "Lap",
    "LapSimResult",
    "LapTrace",
    "PointMass",
    "Road",
    "RoadBatch",
    "RoadEvent",
    "RoadProfile",
    "Segment",
    "TraceSample",
    "Track",
    "TrackClass",
    "check_road_inputs",
    "classify_profile",
    "clothoid_curvature",
    "compose_road",
    "eq32_class_of",
    "event_heights",
    "ggv_envelope",
    "iso8608_road",
    "iso_class_k",
    "iso_class_of",
    "iso_level",
    "iso_psd",
    "iso_rms",
    "isotropic_coherence",
    "largest_jerk",
    "load_profile",
    "load_track",
    "pad_road",
    "pad_trace",
    "plot_classification",
    "plot_ggv",
    "plot_lap",
    "plot_lap_traces",
    "plot_road",
    "plot_track_map",
    "power_law_profile",
    "profile_from_arrays",
    "read_profile_csv",
    "read_trace_csv",
    "road_batch",
    "road_batch_eval",
    "road_eval",
    "road_spectrum",
    "simulate_lap",
    "smooth_trace",
    "stored_road",
    "trace_astype",
    "trace_eval",
    "trace_from_arrays",
    "track_from_dict",
    "welch_psd",
    "write_trace_csv",
]
