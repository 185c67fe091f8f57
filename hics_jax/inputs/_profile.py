"""Measured road profiles: a CSV of ``s, left, right`` (m) made into the engine's road table.

A profile file (docs/inputs.md) has a header line naming the columns ``s``, ``left`` and
``right`` (any order; ``#`` comment lines and blank lines are skipped) and one row per
sample: the distance ``s`` along the road and the height of each wheel track, all in m.

What :func:`load_profile` does with it, in this order:

1. Validates every row: the right number of fields, numbers, finite, ``s`` strictly
   increasing. A bad row raises :class:`~hics_jax.InputError` naming the file and its line.
2. Puts it on a uniform grid. A file whose steps agree to 1e-4 of the mean step is taken as
   uniform and used as it is. Otherwise (or when a step ``dx`` is asked for) the heights are
   **resampled** with a not-a-knot cubic spline through the samples (``scipy``), on the grid
   ``s0 + j dx``, ``dx`` the median step of the file unless given.
3. Removes each track's mean height and, with ``detrend=True``, its least-squares line
   (a survey on a grade, or a drifting profilometer).
4. Takes the slopes ``dy/ds`` at the nodes from the not-a-knot cubic spline through the
   uniform heights, so the engine's cubic Hermite interpolant (:func:`road_eval`) is exactly
   that C2 spline.

The car starts with its rear wheels at the first sample (``s`` is shifted to start at 0) and
the front wheels one wheelbase further on. The profile is not periodic: a run must end
before the front wheels reach the last sample, which :func:`check_profile_covers` enforces.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np

from .._errors import InputError
from ._road import Road

PROFILE_COLUMNS = ("s", "left", "right")
# Ranges of a file's values (docs/limits.md). Physical: refused, naming the line. A distance
# beyond 10,000 km or a height beyond 10 km is no road survey (and its squares overflow the
# classifier's PSD). Typical: a road's heights about their mean (or trend) stay within two
# metres; beyond it, a warning names the line.
S_PHYSICAL = 1e7  # m
HEIGHT_PHYSICAL = 1e4  # m
HEIGHT_TYPICAL = 2.0  # m, about the mean (or the trend)
_UNIFORM_RTOL = 1e-4  # steps that agree to this fraction of the mean step count as uniform
_MIN_ROWS = 4  # a not-a-knot cubic spline needs four samples


class RoadProfile:
    """A measured two-track profile on a uniform grid, ready to drive over.

    Hashable by content (a SHA-256 of the table), so it can sit in the engine's
    :class:`~hics_jax.RoadSpec`, which is part of a compile cache key; the arrays are plain
    numpy and become constants of the compiled run.

    Attributes:
        heights: ``(2, N)`` left and right heights on the grid, m (mean removed).
        slopes: ``(2, N)`` ``dy/ds`` at the nodes.
        dx: grid step, m.
        s_start: the file's first ``s``, m (the grid is shifted to start at 0).
        path: the file it came from (or ``"<array>"``).
        last_line: the line number of the file's last data row (for error messages).
        resampled: whether the file's spacing was not uniform and the heights were resampled.
        detrended: whether a linear trend was removed as well as the mean.
        removed_mean: ``(2,)`` the mean heights taken out, m.
        removed_slope: ``(2,)`` the trend slopes taken out (0 unless detrended).

    Example:
        >>> import numpy as np
        >>> s = np.arange(0.0, 100.0, 0.05)
        >>> prof = profile_from_arrays(s, 0.01 + 0.002 * np.sin(s), 0.002 * np.cos(s))
        >>> prof.n_points, prof.dx, prof.resampled, round(float(prof.removed_mean[0]), 4)
        (2000, 0.05, False, 0.01)
    """

    def __init__(self, heights, slopes, dx, *, s_start=0.0, path="<array>", last_line=0,
                 resampled=False, detrended=False, removed_mean=(0.0, 0.0),
                 removed_slope=(0.0, 0.0)):
        self.heights = np.asarray(heights, float)
        self.slopes = np.asarray(slopes, float)
        self.dx = float(dx)
        self.s_start = float(s_start)
        self.path = str(path)
        self.last_line = int(last_line)
        self.resampled = bool(resampled)
        self.detrended = bool(detrended)
        self.removed_mean = np.asarray(removed_mean, float)
        self.removed_slope = np.asarray(removed_slope, float)
        h = hashlib.sha256()
        h.update(np.float64(self.dx).tobytes())
        h.update(np.ascontiguousarray(self.heights).tobytes())
        h.update(np.ascontiguousarray(self.slopes).tobytes())
        self.digest = h.hexdigest()

    def __hash__(self) -> int:
        return hash(self.digest)

    def __eq__(self, other) -> bool:
        return isinstance(other, RoadProfile) and other.digest == self.digest

    def __repr__(self) -> str:
        return (f"RoadProfile({self.path!r}, n_points={self.n_points}, dx={self.dx}, "
                f"digest={self.digest[:12]})")

    @property
    def n_points(self) -> int:
        return int(self.heights.shape[-1])

    @property
    def span(self) -> float:
        """Distance from the first to the last node, m: how far a wheel can go on it."""
        return (self.n_points - 1) * self.dx

    @property
    def s(self) -> np.ndarray:
        """Node distances, m, from 0 (the file's first ``s``)."""
        return self.dx * np.arange(self.n_points)

    def road(self, dtype=None) -> Road:
        """The profile as the engine's :class:`Road` table.

        Example:
            >>> import numpy as np
            >>> s = np.linspace(0.0, 10.0, 201)
            >>> road = profile_from_arrays(s, np.sin(s), np.cos(s)).road()
            >>> road.heights.shape, road.dx
            ((2, 201), 0.05)
        """
        import jax.numpy as jnp

        dtype = jnp.float64 if dtype is None else dtype
        return Road(heights=jnp.asarray(self.heights, dtype),
                    slopes=jnp.asarray(self.slopes, dtype), dx=self.dx, s0=0.0)


def _spline_slopes(h: np.ndarray, dx: float) -> np.ndarray:
    from scipy.interpolate import CubicSpline

    s = dx * np.arange(h.shape[-1])
    return CubicSpline(s, h, axis=-1, bc_type="not-a-knot")(s, 1)


def profile_from_arrays(s, left, right, *, dx=None, detrend=False, path="<array>",
                        lines=None, max_points: int | None = None) -> RoadProfile:
    """Build a :class:`RoadProfile` from sample arrays (the same rules as :func:`load_profile`).

    Args:
        s: strictly increasing distances, m.
        left, right: heights of the two tracks, m.
        dx: resample onto this step, m (default: keep a uniform file's step; resample a
            non-uniform one at its median step).
        detrend: remove each track's least-squares line as well as its mean.
        path: named in error messages.
        lines: the file line of each sample, for error messages (default: the sample index).
        max_points: refuse a resampling onto more grid points than this (a memory bound).

    Example:
        >>> import numpy as np
        >>> s = np.sort(np.random.default_rng(0).uniform(0.0, 50.0, 800))  # uneven steps
        >>> prof = profile_from_arrays(s, np.sin(s), np.sin(s))
        >>> prof.resampled, prof.n_points > 700
        (True, True)
    """
    s = np.asarray(s, float)
    h = np.stack([np.asarray(left, float), np.asarray(right, float)])
    lines = np.arange(1, s.size + 1) if lines is None else np.asarray(lines)
    if s.ndim != 1 or h.shape != (2, s.size):
        raise InputError(f"{path}: s, left and right must be 1-D arrays of one length")
    for name, col, limit in (("s", s, S_PHYSICAL), ("left", h[0], HEIGHT_PHYSICAL),
                             ("right", h[1], HEIGHT_PHYSICAL)):
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            raise InputError(f"{path}: line {lines[bad[0]]}: {name} is {float(col[bad[0]])!r}, "
                             "expected a finite number")
        bad = np.flatnonzero(np.abs(col) > limit)
        if bad.size:
            raise InputError(f"{path}: line {lines[bad[0]]}: {name} = {float(col[bad[0]]):.6g} m "
                             f"is outside the physical range of a road survey (|{name}| <= "
                             f"{limit:g} m)")
    steps = np.diff(s)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = bad[0] + 1
        raise InputError(f"{path}: line {lines[i]}: s = {float(s[i])!r} m does not increase "
                         f"(the row before has s = {float(s[i - 1])!r} m)")
    if s.size < _MIN_ROWS:
        where = f"line {lines[-1]}: " if s.size else ""
        raise InputError(
            f"{path}: {where}profile too short: {s.size} samples, need at least {_MIN_ROWS}"
        )
    mean_step = (s[-1] - s[0]) / (s.size - 1)
    uniform = bool(np.max(np.abs(steps - mean_step)) <= _UNIFORM_RTOL * mean_step)
    given_dx = dx is not None
    if dx is not None:
        dx = float(dx)
        if not (math.isfinite(dx) and dx > 0):
            raise InputError(f"dx: must be > 0 m, got {dx!r}")
        resample = not (uniform and abs(mean_step - dx) <= _UNIFORM_RTOL * dx)
    else:
        resample = not uniform
        dx = float(np.median(steps)) if resample else float(mean_step)
    if resample:
        from scipy.interpolate import CubicSpline

        n = math.floor(min((s[-1] - s[0]) / dx, 1e18) + 1e-9) + 1
        if max_points is not None and n > max_points:
            raise InputError(f"dx: resampling {s[-1] - s[0]:.6g} m at {dx:g} m makes {n:.3g} "
                             f"grid points, over the {max_points:.3g} the memory budget allows")
        if n < _MIN_ROWS:
            where = "dx: too coarse for the profile: " if given_dx else ""
            raise InputError(f"{where}{path}: line {lines[-1]}: profile too short: "
                             f"{s[-1] - s[0]:.4g} m holds fewer than {_MIN_ROWS} steps of {dx} m")
        grid = s[0] + dx * np.arange(n)
        h = CubicSpline(s, h, axis=-1, bc_type="not-a-knot")(grid)
    else:
        dx = float(mean_step)
    x = dx * np.arange(h.shape[-1])
    mean = h.mean(axis=-1)
    slope = np.zeros(2)
    if detrend:
        xc = x - x.mean()
        slope = (h - mean[:, None]) @ xc / (xc @ xc)
        h = h - mean[:, None] - slope[:, None] * xc[None, :]
        # The line removed is mean + slope (s - s_mean); report its value at s = 0 as "mean".
        mean = mean - slope * x.mean()
    else:
        h = h - mean[:, None]
    _warn_if_unusual(h, s, dx, lines, path, resample)
    return RoadProfile(
        h, _spline_slopes(h, dx), dx, s_start=float(s[0]), path=path, last_line=int(lines[-1]),
        resampled=resample, detrended=detrend, removed_mean=mean, removed_slope=slope,
    )


def _warn_if_unusual(h: np.ndarray, s: np.ndarray, dx: float, lines, path, resampled: bool):
    """One warning naming the line of the largest excursion beyond :data:`HEIGHT_TYPICAL`."""
    import warnings

    peak = np.abs(h)
    j = np.unravel_index(int(np.argmax(peak)), peak.shape)
    if not peak[j] > HEIGHT_TYPICAL:
        return
    k = j[1]
    if resampled:  # the file's row nearest the grid node
        k = int(np.clip(np.searchsorted(s, s[0] + dx * k), 0, s.size - 1))
    track = ("left", "right")[j[0]]
    warnings.warn(f"{path}: line {lines[k]}: {track} lies {float(h[j]):+.3g} m from the "
                  f"track's mean, beyond the +-{HEIGHT_TYPICAL:g} "
                  "m typical of a road profile (a survey on a grade? detrending removes its trend)",
                  UserWarning, stacklevel=3)


def read_profile_csv(path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Read and check a profile CSV: ``(s, left, right, line_numbers)``, without resampling.

    Example:
        >>> import pathlib, tempfile
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "p.csv"
        >>> _ = p.write_text("s,left,right\\n0,0,0\\n0.1,0.001,0\\n0.2,0,0.001\\n")
        >>> s, left, right, lines = read_profile_csv(p)
        >>> s.tolist(), lines.tolist()
        ([0.0, 0.1, 0.2], [2, 3, 4])
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"road file: cannot read {path} ({err})") from None
    header = None
    rows: list[tuple[float, float, float]] = []
    lines: list[int] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        if header is None:
            names = [f.lower() for f in fields]
            missing = [c for c in PROFILE_COLUMNS if c not in names]
            extra = [f for f in names if f not in PROFILE_COLUMNS]
            if missing or extra or len(set(names)) != len(names):
                what = (f"missing column(s) {', '.join(missing)}" if missing else
                        f"unknown column(s) {', '.join(extra)}" if extra else "repeated column")
                raise InputError(f"{path}: line {lineno}: bad header {line!r}: {what}; "
                                 "expected the columns s, left, right (m)")
            header = [names.index(c) for c in PROFILE_COLUMNS]
            continue
        if len(fields) != len(PROFILE_COLUMNS):
            raise InputError(f"{path}: line {lineno}: expected 3 fields (s, left, right), "
                             f"got {len(fields)}")
        try:
            vals = [float(fields[i]) for i in header]
        except ValueError:
            raise InputError(f"{path}: line {lineno}: not a number in {line!r}") from None
        rows.append(tuple(vals))
        lines.append(lineno)
    if header is None:
        raise InputError(f"{path}: no header line; expected the columns s, left, right (m)")
    arr = np.asarray(rows, float).reshape(-1, 3)
    return arr[:, 0], arr[:, 1], arr[:, 2], np.asarray(lines, int)


def load_profile(path, *, dx=None, detrend=False, max_points: int | None = None) -> RoadProfile:
    """Read a measured profile CSV (columns ``s, left, right`` in m) into a :class:`RoadProfile`.

    Args:
        path: the CSV file.
        dx: resample onto this step, m (default: the file's own step if uniform, else its
            median step, by not-a-knot cubic spline).
        detrend: also remove each track's linear trend (the mean is always removed).
        max_points: refuse a resampling onto more grid points than this (a memory bound).

    Raises:
        InputError: naming the file and the line, for a bad header, a row that is not three
            finite numbers, an ``s`` that does not increase, or fewer than four samples.

    Example:
        >>> import pathlib, tempfile, numpy as np
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "road.csv"
        >>> s = np.arange(0.0, 60.0, 0.05)
        >>> np.savetxt(p, np.column_stack([s, 0.01 * np.sin(s), 0.002 * s]), delimiter=",",
        ...            header="s,left,right", comments="")
        >>> prof = load_profile(p, detrend=True)
        >>> prof.n_points, round(float(prof.removed_slope[1]), 6)
        (1200, 0.002)
        >>> float(abs(prof.heights[1]).max()) < 1e-12  # the right track was a pure grade
        True
    """
    s, left, right, lines = read_profile_csv(path)
    return profile_from_arrays(s, left, right, dx=dx, detrend=detrend, path=str(path), lines=lines,
                               max_points=max_points)


def check_profile_covers(profile: RoadProfile, distance: float, wheelbase: float | None,
                         margin: float) -> None:
    """Refuse a profile that ends before the run's front wheels do (the file's last line).

    The front wheels drive ``distance + wheelbase``; when the wheelbase is not a number yet
    (the setup is being differentiated) the road margin stands in for it.

    Example:
        >>> import numpy as np
        >>> s = np.arange(0.0, 20.0, 0.05)
        >>> prof = profile_from_arrays(s, np.sin(s), np.sin(s), path="short.csv", lines=s * 0 + 401)
        >>> try:
        ...     check_profile_covers(prof, distance=25.0, wheelbase=1.53, margin=10.0)
        ... except Exception as err:
        ...     print(err)  # doctest: +NORMALIZE_WHITESPACE
        short.csv: line 401: profile too short: it is 19.95 m long, the run needs 26.53 m
        (25 m driven + wheelbase 1.53 m)
    """
    ahead, what = (wheelbase, "wheelbase") if wheelbase is not None else (margin, "road margin")
    need = float(distance) + float(ahead)
    if profile.span + 1e-9 < need:
        raise InputError(
            f"{profile.path}: line {profile.last_line}: profile too short: it is "
            f"{profile.span:.4g} m long, the run needs {need:.4g} m ({float(distance):.4g} m "
            f"driven + {what} {float(ahead):.4g} m)"
        )
