"""Discrete road events (bump, pothole, kerb, step) and the road an engine run drives over.

Every shape is built from half-cosine edges, so height and slope are continuous (C1) and the
engine's cubic Hermite interpolant carries them with the exact slope at the nodes:

- ``bump``: ``h (1 - cos(2π u)) / 2`` for ``u = (s - at) / length`` in [0, 1]; a speed bump
  or a manhole lid, height ``h`` over ``length``.
- ``pothole``: a dip of depth ``h``: down over ``ramp``, flat for ``length``, up over ``ramp``.
- ``kerb``: the same trapezoid upwards: up a kerb of height ``h`` over ``ramp``, along it for
  ``length``, and off it again (a kerb strike).
- ``step``: up by ``h`` over ``length`` and staying up (a new surface, a bridge joint);
  a negative ``h`` is a step down.

Each event starts at distance ``at`` of the road (the rear wheels start at 0 and the front
wheels at the wheelbase, docs/conventions.md) on the ``left``, ``right`` or ``both`` tracks.
The tyre is a point contact, so a feature much shorter than the contact patch (~0.1 m) is
felt more sharply than a real tyre would feel it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._errors import InputError
from ._road import Road, grid_points, iso8608_road

EVENT_KINDS = ("bump", "pothole", "kerb", "step")
TRACKS = ("left", "right", "both")


@dataclass(frozen=True)
class RoadEvent:
    """One discrete event on the road (hashable, so it can sit in a compile cache key).

    Attributes:
        kind: ``"bump"``, ``"pothole"``, ``"kerb"`` or ``"step"``.
        at: distance along the road where the event starts, m (>= 0).
        height: bump or kerb height, pothole depth, step rise (may be negative), m.
        length: bump length; pothole or kerb plateau length (may be 0); step rise length; m.
        ramp: the edge length of a pothole or kerb, m (unused by bump and step).
        track: ``"left"``, ``"right"`` or ``"both"``.

    Example:
        >>> ev = RoadEvent("bump", at=20.0, height=0.03, length=0.5, track="left")
        >>> h, dh = event_heights((ev,), np.array([19.0, 20.25, 20.5]))
        >>> [round(float(x), 6) for x in h[0]], [float(x) for x in h[1]]  # left up, right flat
        ([0.0, 0.03, 0.0], [0.0, 0.0, 0.0])
    """

    kind: str  # one of EVENT_KINDS, checked below with a message that names the key
    at: float
    height: float = 0.02
    length: float = 0.5
    ramp: float = 0.1
    track: str = "both"  # one of TRACKS, checked below

    def __post_init__(self):
        if self.kind not in EVENT_KINDS:
            raise InputError(f"event kind: expected one of {', '.join(EVENT_KINDS)}, "
                             f"got {self.kind!r}")
        if self.track not in TRACKS:
            raise InputError(f"event track: expected left, right or both, got {self.track!r}")
        for name in ("at", "height", "length", "ramp"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int | float | np.floating):
                raise InputError(f"event {name}: expected a number in m, got {val!r}")
            if not math.isfinite(float(val)):
                raise InputError(f"event {name}: must be finite, got {val!r}")
            object.__setattr__(self, name, float(val))
        if self.at < 0:
            raise InputError(f"event at: must be >= 0 m, got {self.at}")
        if self.kind != "step" and not self.height > 0:
            raise InputError(f"event height: a {self.kind} needs a height > 0 m, got "
                             f"{self.height}")
        if self.kind == "step" and self.height == 0:
            raise InputError("event height: a step needs a non-zero height, m")
        plateau = self.kind in ("pothole", "kerb")
        if not (self.length >= 0 if plateau else self.length > 0):
            raise InputError(f"event length: must be {'>=' if plateau else '>'} 0 m, got "
                             f"{self.length}")
        if plateau and not self.ramp > 0:
            raise InputError(f"event ramp: must be > 0 m, got {self.ramp}")

    @property
    def end(self) -> float:
        """Where the event's last edge ends, m (a step stays up after it)."""
        if self.kind in ("pothole", "kerb"):
            return self.at + 2 * self.ramp + self.length
        return self.at + self.length

    @property
    def shortest_edge(self) -> float:
        """The shortest rise or fall of the shape, m (sets the grid step it needs)."""
        if self.kind == "bump":
            return 0.5 * self.length
        if self.kind == "step":
            return self.length
        return self.ramp


def _rise(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-cosine 0 → 1 over u in [0, 1] and its derivative d/du (flat outside)."""
    c = np.clip(u, 0.0, 1.0)
    inside = (u > 0.0) & (u < 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * c)), np.where(inside, 0.5 * np.pi * np.sin(np.pi * c), 0.0)


def _shape(ev: RoadEvent, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Height and slope of one event along ``s``."""
    if ev.kind == "bump":
        r, dr = _rise(2.0 * (s - ev.at) / ev.length)  # up over the first half
        f, df = _rise(2.0 * (s - ev.at) / ev.length - 1.0)  # down over the second
        return ev.height * (r - f), ev.height * 2.0 / ev.length * (dr - df)
    if ev.kind == "step":
        r, dr = _rise((s - ev.at) / ev.length)
        return ev.height * r, ev.height / ev.length * dr
    sign = -1.0 if ev.kind == "pothole" else 1.0
    r, dr = _rise((s - ev.at) / ev.ramp)
    f, df = _rise((s - ev.at - ev.ramp - ev.length) / ev.ramp)
    return sign * ev.height * (r - f), sign * ev.height / ev.ramp * (dr - df)


def event_heights(events, s) -> tuple[np.ndarray, np.ndarray]:
    """Summed height and slope of ``events`` on both tracks at distances ``s``: ``(2, N)`` each.

    Example:
        >>> step = RoadEvent("step", at=5.0, height=0.05, length=0.2)
        >>> h, dh = event_heights([step], np.array([4.0, 5.1, 6.0]))
        >>> [round(float(x), 4) for x in h[1]], round(float(dh[1, 1]), 4)  # pi h / (2 L) mid-rise
        ([0.0, 0.025, 0.05], 0.3927)
    """
    s = np.asarray(s, float)
    h = np.zeros((2, s.size))
    dh = np.zeros((2, s.size))
    for ev in events:
        y, dy = _shape(ev, s)
        rows = {"left": (0,), "right": (1,), "both": (0, 1)}[ev.track]
        for r in rows:
            h[r] += y
            dh[r] += dy
    return h, dh


def check_events(events, dx: float, road_span: float) -> None:
    """Refuse events the road grid cannot carry or that lie beyond the road.

    An edge shorter than two grid steps would be smeared by the interpolant; the message
    names the road's ``dx`` so that the caller can refine it.

    Example:
        >>> try:
        ...     check_events([RoadEvent("kerb", at=10.0, ramp=0.05)], dx=0.05, road_span=50.0)
        ... except Exception as err:
        ...     print(err)  # doctest: +NORMALIZE_WHITESPACE
        event ramp: the kerb at 10 m has an edge of 0.05 m, shorter than 2 road steps
        (dx = 0.05 m); use a smaller road dx
    """
    for ev in events:
        if not isinstance(ev, RoadEvent):
            raise InputError(f"events: expected RoadEvent items, got {type(ev).__name__}")
        if ev.shortest_edge < 2.0 * dx - 1e-12:
            key = {"bump": "length", "step": "length"}.get(ev.kind, "ramp")
            raise InputError(
                f"event {key}: the {ev.kind} at {ev.at:g} m has an edge of "
                f"{ev.shortest_edge:g} m, shorter than 2 road steps (dx = {dx:g} m); "
                "use a smaller road dx"
            )
        if ev.end > road_span:
            raise InputError(f"event at: the {ev.kind} at {ev.at:g} m ends at {ev.end:g} m, "
                             f"beyond the road the run drives ({road_span:.4g} m)")


def compose_road(spec, seed_index, master_seed, length: float, dtype) -> Road:
    """The road of one seed for a road spec with a profile, events or no random part.

    The base is the spec's measured profile if it has one, else the ISO 8608 road of the
    seed (exactly :func:`iso8608_road` with the spec's settings), else (``iso_class=None``)
    a flat road; the events are added on its grid. Heights and slopes of the profile and of
    the events are numpy constants; only the random part depends on the (traced) seed.

    Example:
        >>> import jax.numpy as jnp
        >>> from hics_jax import RoadSpec
        >>> spec = RoadSpec(iso_class=None, events=(RoadEvent("bump", at=10.0),))
        >>> road = compose_road(spec, 0, 0, 20.0, jnp.float64)
        >>> road.n_points, round(float(road.heights.max()), 6)
        (400, 0.02)
    """
    import jax
    import jax.numpy as jnp

    if spec.profile is not None:
        base = spec.profile.road(jnp.float64)
    elif spec.iso_class is None:
        n = grid_points(length, spec.dx)  # the grid of the random road of the same spec
        zeros = jnp.zeros((2, n), jnp.float64)
        base = Road(heights=zeros, slopes=zeros, dx=float(spec.dx))
    else:
        base = iso8608_road(
            seed_index, length=length, iso_class=spec.iso_class, dx=spec.dx,
            master_seed=master_seed, band=spec.band, level=spec.level,
            track_width=spec.track_width, amplitudes=spec.amplitudes,
        )
    if spec.events:
        h, dh = event_heights(spec.events, base.s)
        base = Road(heights=base.heights + jnp.asarray(h, base.heights.dtype),
                    slopes=base.slopes + jnp.asarray(dh, base.slopes.dtype),
                    dx=base.dx, s0=base.s0)
    return jax.tree_util.tree_map(lambda a: a.astype(dtype), base)


def check_road_inputs(spec, distance: float, wheelbase: float | None) -> None:
    """Validate a road spec's profile and events against the run before compiling it.

    Example:
        >>> from hics_jax import RoadSpec
        >>> check_road_inputs(RoadSpec(events=(RoadEvent("bump", at=10.0),)), 25.0, 1.53)
    """
    from ._profile import check_profile_covers

    if spec.profile is not None:
        check_profile_covers(spec.profile, distance, wheelbase, spec.margin)
        dx, span = spec.profile.dx, spec.profile.span
    else:
        dx, span = float(spec.dx), float(distance) + float(spec.margin)
    if spec.events:
        check_events(spec.events, dx, span)
