"""Tracks: TOML lists of straights and constant-radius arcs, their mesh and their map.

A track file (docs/inputs.md) holds a few top-level keys and a list of ``[[segment]]`` tables::

    name = "fs-paper"            # optional, defaults to the file name
    description = "..."          # optional
    start = "standing"           # "standing" (v = 0 at s = 0, the default) or "flying"

    [[segment]]
    type = "straight"
    length = "60 m"

    [[segment]]
    type = "arc"
    radius = "20 m"
    length = "70 m"
    direction = "left"           # "left" | "right"
    name = "turn 1"              # optional label

Lengths and radii may carry units. A bad file is refused with a one-line :class:`ConfigError`
that names the segment, for example ``fs-paper.toml segment 3 (arc): radius must be > 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .._config import config_dir, read_toml
from .._errors import ConfigError
from .._units import parse_quantity

BUILTIN_TRACKS = ("fs-paper",)
START_MODES = ("standing", "flying")
_TOP_KEYS = ("name", "description", "start", "segment")
_SEGMENT_KEYS = {
    "straight": ("type", "length", "name"),
    "arc": ("type", "length", "radius", "direction", "name"),
}


@dataclass(frozen=True)
class Segment:
    """One piece of track: a straight or a constant-radius arc.

    Attributes:
        kind: ``"straight"`` or ``"arc"``.
        length: arc length along the centre line, m.
        radius: turn radius, m (``inf`` for a straight).
        direction: ``"left"``, ``"right"`` or ``"straight"``.
        name: optional label.

    Example:
        >>> turn = Segment(kind="arc", length=15.7, radius=10.0, direction="right")
        >>> turn.curvature  # negative: a right-hand turn (left is +)
        -0.1
    """

    kind: Literal["straight", "arc"]
    length: float
    radius: float = math.inf
    direction: Literal["left", "right", "straight"] = "straight"
    name: str = ""

    @property
    def curvature(self) -> float:
        """Signed curvature ``1/R``, 1/m: positive for a left turn (docs/conventions.md)."""
        if self.kind == "straight":
            return 0.0
        return (1.0 if self.direction == "left" else -1.0) / self.radius


@dataclass(frozen=True)
class Track:
    """A track: an ordered tuple of segments and how the lap starts.

    Example:
        >>> t = load_track("fs-paper")
        >>> t.name, len(t.segments), t.length, t.start
        ('fs-paper', 9, 259.5, 'standing')
    """

    segments: tuple[Segment, ...]
    name: str = "track"
    start: Literal["standing", "flying"] = "standing"
    description: str = ""

    @property
    def length(self) -> float:
        return float(sum(seg.length for seg in self.segments))

    def mesh(self, ds: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
        """A distance mesh with nodes on every segment boundary.

        Each segment gets ``ceil(length/ds)`` equal intervals, so no interval straddles a
        change of curvature.

        Returns:
            ``(s, curvature)``: node distances, shape ``(M,)``, and the signed curvature of
            each interval, shape ``(M-1,)``.
        """
        if not (math.isfinite(ds) and ds > 0):
            raise ConfigError(f"ds: mesh step must be > 0 m, got {ds!r}")
        s_parts = [np.zeros(1)]
        k_parts = []
        s_start = 0.0
        for seg in self.segments:
            m = max(math.ceil(seg.length / ds - 1e-9), 1)
            s_parts.append(s_start + seg.length * np.arange(1, m + 1) / m)
            k_parts.append(np.full(m, seg.curvature))
            s_start += seg.length
        return np.concatenate(s_parts), np.concatenate(k_parts)

    def centre_line(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position and heading of the centre line at distances ``s`` (exact arcs).

        The lap starts at the origin heading along +x; a left arc turns anticlockwise.

        Returns:
            ``(x, y, heading)`` in m, m, rad.

        Example:
            >>> t = Track((Segment("arc", math.pi * 10.0, 10.0, "left"),))
            >>> x, y, psi = t.centre_line(np.array([t.length]))
            >>> round(float(x[0]), 9) + 0.0, round(float(y[0]), 9), round(float(psi[0]), 9)
            (0.0, 20.0, 3.141592654)
        """
        s = np.asarray(s, dtype=float)
        # The pose at the start of every segment, then each query from its segment's start.
        x0, y0, p0 = [0.0], [0.0], [0.0]
        for seg in self.segments:
            dx, dy, dp = _advance(seg.curvature, seg.length, p0[-1])
            x0.append(x0[-1] + dx)
            y0.append(y0[-1] + dy)
            p0.append(p0[-1] + dp)
        starts = np.concatenate([[0.0], np.cumsum([seg.length for seg in self.segments])])
        idx = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(self.segments) - 1)
        kappa = np.array([seg.curvature for seg in self.segments])[idx]
        ds = s - starts[idx]
        dx, dy, dp = _advance(kappa, ds, np.asarray(p0)[idx])
        return np.asarray(x0)[idx] + dx, np.asarray(y0)[idx] + dy, np.asarray(p0)[idx] + dp


def _advance(kappa, ds, psi0):
    """Displacement and heading change along ``ds`` at constant curvature ``kappa``."""
    kappa, ds, psi0 = np.broadcast_arrays(*(np.asarray(a, float) for a in (kappa, ds, psi0)))
    dp = kappa * ds
    straight = np.abs(dp) < 1e-12
    safe = np.where(straight, 1.0, kappa)
    dx = np.where(straight, ds * np.cos(psi0), (np.sin(psi0 + dp) - np.sin(psi0)) / safe)
    dy = np.where(straight, ds * np.sin(psi0), (np.cos(psi0) - np.cos(psi0 + dp)) / safe)
    if dx.ndim == 0:
        return float(dx), float(dy), float(dp)
    return dx, dy, dp


def _segment(raw: Any, i: int, where: str) -> Segment:
    label = f"{where} segment {i}"
    if not isinstance(raw, dict):
        raise ConfigError(f"{label}: expected a table, got {type(raw).__name__}")
    kind = raw.get("type")
    if kind is None:
        raise ConfigError(f"{label}: missing key 'type' (straight or arc)")
    if kind not in _SEGMENT_KEYS:
        raise ConfigError(f"{label}: unknown type {kind!r} (allowed: arc, straight)")
    label = f"{label} ({kind})"
    allowed = _SEGMENT_KEYS[kind]
    unknown = sorted(set(raw) - set(allowed))
    if unknown:
        raise ConfigError(
            f"{label}: unknown key {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})"
        )
    for key in allowed:
        if key not in raw and key != "name":
            raise ConfigError(f"{label}: missing key {key!r}")

    def positive(key: str) -> float:
        x = parse_quantity(raw[key], "length", f"{label} {key}")
        if not x > 0:
            raise ConfigError(f"{label}: {key} must be > 0, got {raw[key]!r}")
        return x

    name = raw.get("name", "")
    if not isinstance(name, str):
        raise ConfigError(f"{label} name: expected a string, got {name!r}")
    length = positive("length")
    if kind == "straight":
        return Segment("straight", length, name=name)
    radius = positive("radius")
    direction = raw["direction"]
    if direction not in ("left", "right"):
        raise ConfigError(f"{label} direction: expected 'left' or 'right', got {direction!r}")
    return Segment("arc", length, radius, direction, name)


def track_from_dict(raw: dict[str, Any], where: str = "track") -> Track:
    """Validate a parsed track table and build a :class:`Track`.

    Raises:
        ConfigError: unknown or missing keys, an empty track, a bad segment (named).

    Example:
        >>> track_from_dict({"segment": [{"type": "arc", "length": 5, "radius": 0,
        ...                               "direction": "left"}]}, "t.toml")
        Traceback (most recent call last):
        ...
        hics_jax._errors.ConfigError: t.toml segment 1 (arc): radius must be > 0, got 0
    """
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a track table")
    unknown = sorted(set(raw) - set(_TOP_KEYS))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(sorted(_TOP_KEYS))})"
        )
    segments = raw.get("segment")
    if segments is None:
        raise ConfigError(f"{where}: missing [[segment]] tables (the track is empty)")
    if not isinstance(segments, list) or not segments:
        raise ConfigError(f"{where}: the track is empty (add [[segment]] tables)")
    start = raw.get("start", "standing")
    if start not in START_MODES:
        raise ConfigError(f"{where} start: expected 'standing' or 'flying', got {start!r}")
    name = raw.get("name", Path(where).stem)
    description = raw.get("description", "")
    for key, val in (("name", name), ("description", description)):
        if not isinstance(val, str):
            raise ConfigError(f"{where} {key}: expected a string, got {val!r}")
    segs = tuple(_segment(seg, i + 1, where) for i, seg in enumerate(segments))
    return Track(segs, name=name, start=start, description=description)


def load_track(name_or_path: str | Path) -> Track:
    """Load a built-in track (``"fs-paper"``) or a track TOML file.

    Example:
        >>> [seg.direction for seg in load_track("fs-paper").segments][:3]
        ['straight', 'left', 'right']
    """
    s = str(name_or_path)
    if s in BUILTIN_TRACKS:
        path = config_dir() / "tracks" / f"{s}.toml"
    else:
        path = Path(s)
        if path.suffix.lower() != ".toml" and not path.exists():
            raise ConfigError(
                f"unknown track {s!r}: give a built-in ({', '.join(BUILTIN_TRACKS)}), "
                "a .toml track file or a .csv trace"
            )
    return track_from_dict(read_toml(path, "track"), path.name)
