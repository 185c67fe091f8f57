"""Manoeuvre traces on a uniform time grid: the lap simulator's output and CSV inputs.

A :class:`LapTrace` is what the engine consumes: speed, accelerations and distance on a
uniform time grid, evaluated anywhere in time by :func:`trace_eval` (pure ``jnp``). A CSV
trace (an OptimumLap export, logged data) has a header line and at least the columns

    t       time, s (strictly increasing; shifted so that the trace starts at 0)
    v       speed, m/s (>= 0)
    a_long  longitudinal acceleration, m/s² (forward positive)
    a_lat   lateral acceleration, m/s² (positive toward the LEFT)

in any order; other columns (``s`` among them) are ignored, and ``s`` is recomputed as the
trapezoid integral of ``v``. A trace sampled unevenly is resampled linearly on a uniform grid.

A trace is taken as it is. One whose accelerations jump (``|da/dt|`` above
:data:`STEP_JERK`, far beyond what a car's tyres and driver produce) gets a warning that
names the column and the time: such steps ring the suspension's modes. Smoothing is opt-in:
:func:`smooth_trace`, or ``smoothing=`` on :func:`read_trace_csv`.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._errors import InputError
from .._io import atomic_write

TRACE_COLUMNS = ("t", "v", "a_long", "a_lat")
STEP_JERK = 1000.0  # m/s³: a faster change of a_long or a_lat is taken as a step


def _as_leaf(x):
    """A number as a 0-d array leaf (a traced or JAX array is kept as it is)."""
    return x if isinstance(x, jax.Array) else np.asarray(x, dtype=np.float64)


class LapTrace(eqx.Module):
    """A manoeuvre on a uniform time grid ``t = 0, dt, …, lap_time``.

    Attributes:
        t: time, s, shape ``(M,)``.
        s: distance travelled, m: the trapezoid integral of ``v``.
        v: speed, m/s.
        a_long: longitudinal acceleration, m/s², forward positive.
        a_lat: lateral acceleration, m/s², positive toward the left.
        dt: grid step, s: a 0-d array, so that a trace of another duration or grid step
            (another constant speed run, another lap) is data to a compiled solve, not a
            constant in it.
        name: a label (static).

    Example:
        >>> import numpy as np
        >>> tr = trace_from_arrays(np.array([0.0, 1.0, 2.0]), np.array([10.0, 12.0, 14.0]),
        ...                        np.full(3, 2.0), np.zeros(3), name="accel")
        >>> tr.n_points, tr.lap_time, tr.distance  # s is the trapezoid integral of v
        (3, 2.0, 24.0)
    """

    t: Float[Array, " M"]
    s: Float[Array, " M"]
    v: Float[Array, " M"]
    a_long: Float[Array, " M"]
    a_lat: Float[Array, " M"]
    dt: Float[ArrayLike, ""] = eqx.field(converter=_as_leaf)
    name: str = eqx.field(static=True, default="trace")

    @property
    def lap_time(self) -> float:
        return float(self.t[-1])

    @property
    def distance(self) -> float:
        return float(self.s[-1])

    @property
    def n_points(self) -> int:
        return int(self.t.shape[0])

    def nameless(self) -> LapTrace:
        """The same trace under the default name. The name is a static field, so it would key
        a compiled program: the lap-time fixed point names each iteration's trace anew, and
        without this its ride would compile once per iteration.

        Example:
            >>> import numpy as np
            >>> tr = trace_from_arrays(np.array([0.0, 1.0]), np.array([10.0, 12.0]),
            ...                        np.zeros(2), np.zeros(2), name="lap 3")
            >>> tr.nameless().name
            'trace'
        """
        return dataclasses.replace(self, name="trace")


class TraceSample(NamedTuple):
    """The manoeuvre at one time: distance, speed and the two accelerations (SI).

    Example:
        >>> import numpy as np
        >>> tr = trace_from_arrays(np.array([0.0, 2.0]), np.array([10.0, 14.0]), np.full(2, 2.0),
        ...                        np.zeros(2))
        >>> smp = trace_eval(tr, 1.0)
        >>> smp._fields, float(smp.v)
        (('s', 'v', 'a_long', 'a_lat'), 12.0)
    """

    s: Float[Array, ""]
    v: Float[Array, ""]
    a_long: Float[Array, ""]
    a_lat: Float[Array, ""]


def trace_eval(trace: LapTrace, t: Float[ArrayLike, ""]) -> TraceSample:
    """The trace at time ``t``: linear in ``v``, ``a_long`` and ``a_lat``; ``s = ∫ v dt``.

    The cell is found by direct indexing, ``floor(t / dt)``. ``s`` is the exact integral of
    the piecewise-linear speed, so ``d s/dt = v`` holds everywhere. Outside ``[0, lap_time]``
    the end values are held and ``s`` keeps growing at the held speed. Pure ``jnp`` with
    static shapes: use it in a diffrax vector field, under ``jit`` and ``vmap``. The arrays are
    cast to the dtype of ``t`` when ``t`` is a float array (float32 runs).

    Example:
        >>> tr = trace_from_arrays(np.array([0.0, 1.0, 2.0]), np.array([0.0, 2.0, 2.0]),
        ...                        np.array([2.0, 0.0, 0.0]), np.zeros(3))
        >>> smp = trace_eval(tr, 0.5)
        >>> float(smp.v), float(smp.s)
        (1.0, 0.25)
        >>> float(trace_eval(tr, 3.0).s)  # 1 m by t = 1 s, then 2 m/s
        5.0
    """
    t = jnp.asarray(t)
    dtype = t.dtype if jnp.issubdtype(t.dtype, jnp.floating) else trace.v.dtype
    t = t.astype(dtype)
    s_arr, v_arr = trace.s.astype(dtype), trace.v.astype(dtype)
    last = trace.t.shape[0] - 1
    dt = jnp.asarray(trace.dt, dtype)
    t_end = last * dt
    tc = jnp.clip(t, 0.0, t_end)
    k = jnp.clip(jnp.floor(tc / dt).astype(jnp.int32), 0, last - 1)
    tau = tc - k.astype(dtype) * dt
    w = tau / dt

    def lerp(x):
        x = x.astype(dtype)
        return x[k] + w * (x[k + 1] - x[k])

    v0, v1 = v_arr[k], v_arr[k + 1]
    s = s_arr[k] + tau * v0 + 0.5 * tau * tau * (v1 - v0) / dt
    v = v0 + w * (v1 - v0)
    s = s + v * (t - tc)  # held speed outside the trace
    return TraceSample(s=s, v=v, a_long=lerp(trace.a_long), a_lat=lerp(trace.a_lat))


def pad_trace(trace: LapTrace, n_points: int) -> LapTrace:
    """The trace continued to ``n_points`` points past its end, as :func:`trace_eval`
    already reads it there: end values held, ``s`` growing at the end speed. Within
    ``[0, lap_time]`` it evaluates to the same numbers, so a compiled solve can take traces
    of many lengths at one padded shape (its ``lap_time`` is then the padded one: keep the
    run's duration apart).

    Example:
        >>> import numpy as np
        >>> tr = trace_from_arrays(np.array([0.0, 1.0, 2.0]), np.array([10.0, 12.0, 14.0]),
        ...                        np.full(3, 2.0), np.zeros(3))
        >>> long = pad_trace(tr, 5)
        >>> long.n_points, [float(x) for x in long.s[2:]]
        (5, [24.0, 38.0, 52.0])
        >>> float(trace_eval(long, 1.5).s) == float(trace_eval(tr, 1.5).s)
        True
    """
    extra = int(n_points) - trace.n_points
    if extra <= 0:
        return trace
    xp = jnp if any(isinstance(x, jax.Array) for x in (trace.t, trace.v)) else np
    k = xp.arange(1, extra + 1, dtype=trace.t.dtype) * xp.asarray(trace.dt, trace.t.dtype)

    def held(x):
        return xp.concatenate([x, xp.broadcast_to(x[-1:], (extra,))])

    return dataclasses.replace(
        trace,
        t=xp.concatenate([trace.t, trace.t[-1] + k]),
        s=xp.concatenate([trace.s, trace.s[-1] + trace.v[-1] * k]),
        v=held(trace.v), a_long=held(trace.a_long), a_lat=held(trace.a_lat))


def trace_from_arrays(
    t: ArrayLike | Sequence[float],
    v: ArrayLike | Sequence[float],
    a_long: ArrayLike | Sequence[float],
    a_lat: ArrayLike | Sequence[float],
    *,
    dt: float | None = None,
    name: str = "trace",
    where: str = "trace",
) -> LapTrace:
    """Build a :class:`LapTrace` from samples ``(t, v, a_long, a_lat)``, checking them.

    Times are shifted to start at 0. A uniform grid is kept as it is; otherwise the samples
    are resampled linearly with step ``dt`` (default: the median sample spacing), shrunk so
    that the grid ends exactly at the last sample. ``s`` is the trapezoid integral of ``v``.

    Raises:
        InputError: fewer than two samples, NaN or infinite values, time not strictly
            increasing, or a negative speed; the message names the column and the row.

    Example:
        >>> import numpy as np
        >>> tr = trace_from_arrays(np.array([5.0, 5.5, 6.0]), np.array([20.0, 20.0, 20.0]),
        ...                        np.zeros(3), np.array([0.0, 9.81, 0.0]))
        >>> [float(x) for x in tr.t], tr.distance  # time shifted to start at 0
        ([0.0, 0.5, 1.0], 20.0)
        >>> trace_from_arrays(np.array([0.0, 1.0]), np.array([1.0, -1.0]), np.zeros(2), np.zeros(2))
        Traceback (most recent call last):
        ...
        hics_jax._errors.InputError: trace: column 'v' row 2: speed must be >= 0, got -1.0
    """
    cols = {}
    for key, x in (("t", t), ("v", v), ("a_long", a_long), ("a_lat", a_lat)):
        arr = np.asarray(x, dtype=float).reshape(-1)
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise InputError(f"{where}: column {key!r} row {bad[0] + 1}: not a finite number")
        cols[key] = arr
    n = cols["t"].size
    if any(c.size != n for c in cols.values()):
        raise InputError(f"{where}: columns t, v, a_long, a_lat must have the same length")
    if n < 2:
        raise InputError(f"{where}: need at least two samples, got {n}")
    steps = np.diff(cols["t"])
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        raise InputError(
            f"{where}: column 't' row {bad[0] + 2}: time must increase strictly "
            f"({float(cols['t'][bad[0] + 1])!r} after {float(cols['t'][bad[0]])!r})"
        )
    bad = np.flatnonzero(cols["v"] < 0)
    if bad.size:
        raise InputError(
            f"{where}: column 'v' row {bad[0] + 1}: speed must be >= 0, "
            f"got {float(cols['v'][bad[0]])!r}"
        )
    tt = cols["t"] - cols["t"][0]
    uniform = np.allclose(steps, steps.mean(), rtol=1e-9, atol=0.0)
    if uniform and dt is None:
        tg = tt
        res = {k: cols[k] for k in ("v", "a_long", "a_lat")}
        step = float(tt[-1] / (n - 1))
    else:
        step0 = float(np.median(steps)) if dt is None else float(dt)
        if not (math.isfinite(step0) and step0 > 0):
            raise InputError(f"{where}: dt must be > 0 s, got {dt!r}")
        m = max(math.ceil(tt[-1] / step0 - 1e-9), 1)
        tg = np.linspace(0.0, tt[-1], m + 1)
        res = {k: np.interp(tg, tt, cols[k]) for k in ("v", "a_long", "a_lat")}
        step = float(tt[-1] / m)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (res["v"][1:] + res["v"][:-1]) * np.diff(tg))])
    f = jnp.asarray
    return LapTrace(
        t=f(tg), s=f(s), v=f(res["v"]), a_long=f(res["a_long"]), a_lat=f(res["a_lat"]),
        dt=step, name=name,
    )


def read_trace_csv(
    path: str | Path, *, dt: float | None = None, smoothing: float = 0.0
) -> LapTrace:
    """Read a CSV trace with a header and the columns ``t, v, a_long, a_lat``.

    The trace is taken as it is (``smoothing=0``) and a warning names the column and time
    of its largest acceleration step if it holds one (:data:`STEP_JERK`); ``smoothing > 0``
    smooths it over that many seconds first (:func:`smooth_trace`).

    Raises:
        InputError: a missing file or column, a non-number, NaN, time not strictly
            increasing, or a negative speed (the message names the column and the row).

    Example:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "lap.csv")
        >>> _ = open(p, "w").write("t,v,a_long,a_lat,gear\\n0,10,0,0,2\\n1,10,0,5,2\\n")
        >>> tr = read_trace_csv(p)
        >>> tr.lap_time, tr.distance, float(tr.a_lat[1])
        (1.0, 10.0, 5.0)
    """
    path = Path(path)
    where = path.name
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        raise InputError(f"trace file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: cannot read trace ({err})") from None
    rows = [r for r in rows if any(cell.strip() for cell in r)]
    if not rows:
        raise InputError(f"{where}: empty file (need a header t,v,a_long,a_lat)")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in TRACE_COLUMNS if c not in header]
    if missing:
        raise InputError(
            f"{where}: missing column {missing[0]!r} in the header "
            f"(need {', '.join(TRACE_COLUMNS)}; got {', '.join(header) or 'nothing'})"
        )
    idx = {c: header.index(c) for c in TRACE_COLUMNS}
    data = {c: np.empty(len(rows) - 1) for c in TRACE_COLUMNS}
    for r, row in enumerate(rows[1:], start=1):
        for c, j in idx.items():
            try:
                data[c][r - 1] = float(row[j])
            except (IndexError, ValueError):
                cell = row[j] if j < len(row) else ""
                raise InputError(
                    f"{where}: column {c!r} row {r}: expected a number, got {cell!r}"
                ) from None
    trace = trace_from_arrays(
        data["t"], data["v"], data["a_long"], data["a_lat"], dt=dt, name=path.stem, where=where
    )
    if smoothing:
        trace = smooth_trace(trace, smoothing)
    for key, (jerk, at) in largest_jerk(trace).items():
        if jerk > STEP_JERK:
            warnings.warn(
                f"{where}: column {key!r} steps at t = {at:.3f} s (|da/dt| = {jerk:.0f} m/s³); "
                "it is taken as it is: steps ring the suspension (smoothing is opt-in)",
                UserWarning,
                stacklevel=2,
            )
            break
    return trace




def largest_jerk(trace: LapTrace) -> dict[str, tuple[float, float]]:
    """``{column: (largest |da/dt| in m/s³, the time it happens in s)}`` for both accelerations.

    Example:
        >>> import numpy as np
        >>> tr = trace_from_arrays(np.linspace(0, 1, 101), np.full(101, 10.0), np.zeros(101),
        ...                        np.where(np.arange(101) < 50, 0.0, 10.0))
        >>> {k: (round(j), round(t, 2)) for k, (j, t) in largest_jerk(tr).items()}
        {'a_long': (0, 0.0), 'a_lat': (1000, 0.49)}
    """
    out = {}
    for key in ("a_long", "a_lat"):
        j = np.abs(np.diff(np.asarray(getattr(trace, key)))) / trace.dt
        i = int(np.argmax(j))
        out[key] = (float(j[i]), float(np.asarray(trace.t)[i]))
    return out


def smooth_trace(trace: LapTrace, window: float) -> LapTrace:
    """The trace with ``v``, ``a_long`` and ``a_lat`` averaged twice over ``window / 2``.

    A triangular kernel ``window`` seconds long (ends held): a step ``Δa`` becomes a ramp
    whose jerk is at most ``2 Δa / window``. ``v`` is smoothed by the same kernel, so
    ``v' = a_long`` still holds where the trace held it, and ``s`` is re-integrated.

    Raises:
        InputError: ``window`` negative or not finite.

    Example:
        >>> import numpy as np
        >>> tr = trace_from_arrays(np.linspace(0, 1, 101), np.full(101, 10.0), np.zeros(101),
        ...                        np.where(np.arange(101) < 50, 0.0, 10.0))
        >>> round(largest_jerk(smooth_trace(tr, 0.2))["a_lat"][0])  # 2 * 10 / 0.2
        100
    """
    if not (math.isfinite(window) and window >= 0):
        raise InputError(f"trace smoothing: window must be >= 0 s, got {window!r}")
    half = round(0.5 * window / trace.dt)
    if half < 2:
        return trace
    box = np.ones(half) / half

    def smooth(x):
        x = np.asarray(x, dtype=float)
        for _ in range(2):
            x = np.convolve(np.pad(x, (half // 2, half - 1 - half // 2), mode="edge"), box,
                            mode="valid")
        return x

    t = np.asarray(trace.t)
    v = np.maximum(smooth(trace.v), 0.0)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    f = jnp.asarray
    return LapTrace(t=trace.t, s=f(s), v=f(v), a_long=f(smooth(trace.a_long)),
                    a_lat=f(smooth(trace.a_lat)), dt=trace.dt, name=trace.name)


def write_trace_csv(trace: LapTrace, path: str | Path) -> Path:
    """Write a trace as CSV with the header ``t,s,v,a_long,a_lat`` (full float precision).

    Example:
        >>> import tempfile, pathlib, numpy as np
        >>> tr = trace_from_arrays(np.array([0.0, 1.0]), np.array([10.0, 12.0]), np.full(2, 2.0),
        ...                        np.zeros(2))
        >>> path = write_trace_csv(tr, pathlib.Path(tempfile.mkdtemp()) / "lap.csv")
        >>> path.read_text().splitlines()[0], read_trace_csv(path).distance
        ('t,s,v,a_long,a_lat', 11.0)
    """
    path = Path(path)
    arrays = (trace.t, trace.s, trace.v, trace.a_long, trace.a_lat)
    cols = np.stack([np.asarray(x, dtype=float) for x in arrays], axis=1)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, newline="") as fh:
            fh.write("t,s,v,a_long,a_lat\n")
            for row in cols:
                fh.write(",".join(repr(float(x)) for x in row) + "\n")
    except OSError as err:
        raise InputError(f"path: cannot write {path} ({err})") from None
    return path
