"""Plots of the inputs: track map by speed, lap traces, g-g-v envelope, road profile and PSD.

Figures are built with ``matplotlib.figure.Figure`` (the Agg canvas, no pyplot state), so
they work headless and never change the user's backend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._constants import GRAVITY as G
from .._errors import InputError
from .._plotting import new_figure, save_figure
from ._lapsim import LapSimResult, PointMass
from ._road import ISO_BAND, Road, iso_psd
from ._trace import LapTrace

# the package's one way to make and write a figure, under the names this module uses
_figure = new_figure
_save = save_figure


def welch_psd(x: np.ndarray, dx: float, segment: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD (Hann window, 50% overlap) of a uniformly sampled signal.

    A thin front to :func:`scipy.signal.welch` in the road's units (``dx`` instead of a
    sampling rate).

    Returns ``(n, psd)`` with ``n`` in cycles per unit of ``dx`` and ``psd`` in units² per
    cycle, normalised so that ``Σ psd Δn`` is the signal's variance.

    Example:
        >>> import numpy as np
        >>> x = np.random.default_rng(0).normal(size=8192)  # white noise, variance 1
        >>> n, p = welch_psd(x, dx=0.1, segment=1024)
        >>> n.shape, round(float(np.sum(p) * (n[1] - n[0])), 1)  # Σ psd Δn is the variance
        ((513,), 1.0)
    """
    from scipy.signal import welch

    x = np.asarray(x, float)
    nseg = int(min(segment, x.size))
    # Segments start every nseg // 2 samples; each has its mean removed.
    return welch(x, fs=1.0 / dx, window="hann", nperseg=nseg, noverlap=nseg - nseg // 2,
                 detrend="constant", scaling="density")


def _lap_arrays(lap: LapSimResult | LapTrace):
    tr = lap.trace if isinstance(lap, LapSimResult) else lap
    return tuple(np.asarray(x) for x in (tr.t, tr.s, tr.v, tr.a_long, tr.a_lat))


def plot_track_map(lap: LapSimResult, path=None, ax=None):
    """The track's centre line, coloured by the simulated speed.

    Example:
        >>> import tempfile, pathlib
        >>> from hics_jax import load_vehicle
        >>> from hics_jax.inputs import simulate_lap
        >>> lap = simulate_lap(load_vehicle("bs19"), "fs-paper")
        >>> path = plot_track_map(lap, pathlib.Path(tempfile.mkdtemp()) / "map.png")
        >>> path.name, path.stat().st_size > 0
        ('map.png', True)
    """
    from matplotlib.collections import LineCollection

    if lap.track is None:
        raise InputError("track map: this lap comes from a trace and has no track geometry")
    fig = None
    if ax is None:
        fig = _figure(6, 5)
        ax = fig.add_subplot()
    x, y, _ = lap.track.centre_line(lap.s)
    pts = np.stack([x, y], axis=1)
    lc = LineCollection(np.stack([pts[:-1], pts[1:]], axis=1), cmap="viridis", linewidths=3)
    lc.set_array(0.5 * (lap.v[1:] + lap.v[:-1]))
    ax.add_collection(lc)
    ax.plot(x[:1], y[:1], "ko", label="start")
    ax.autoscale()
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{lap.track.name}: lap {lap.lap_time:.2f} s")
    ax.legend(loc="best")
    ax.figure.colorbar(lc, ax=ax, label="speed [m/s]")
    if fig is not None and path is not None:
        return _save(fig, path)
    return ax


def plot_lap_traces(lap: LapSimResult | LapTrace, path=None, axes=None):
    """Speed, longitudinal and lateral acceleration against time.

    Example:
        >>> from hics_jax import load_vehicle
        >>> from hics_jax.inputs import simulate_lap
        >>> axes = plot_lap_traces(simulate_lap(load_vehicle("bs19"), "fs-paper"))
        >>> [ax.get_ylabel() for ax in axes]
        ['v [m/s]', 'a_long [g]', 'a_lat [g] (left +)']
    """
    t, _, v, a_long, a_lat = _lap_arrays(lap)
    fig = None
    if axes is None:
        fig = _figure(7, 6)
        axes = fig.subplots(3, 1, sharex=True)
    axes[0].plot(t, v)
    axes[0].set_ylabel("v [m/s]")
    axes[1].plot(t, a_long / G)
    axes[1].set_ylabel("a_long [g]")
    axes[2].plot(t, a_lat / G)
    axes[2].set_ylabel("a_lat [g] (left +)")
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    if fig is not None and path is not None:
        return _save(fig, path)
    return axes


def ggv_envelope(car: PointMass, speeds, n_points: int = 181):
    """Boundary of the g-g-v envelope: ``a_lat, a_long`` (m/s²) per speed, shape (S, 2n).

    Example:
        >>> from hics_jax import load_vehicle
        >>> from hics_jax.inputs import PointMass
        >>> car = PointMass.from_vehicle(load_vehicle("bs19"))
        >>> lat, lon = ggv_envelope(car, [10.0, 30.0], n_points=11)
        >>> lat.shape, bool(lat[1].max() > lat[0].max())  # downforce widens the envelope
        ((2, 22), True)
    """
    speeds = np.atleast_1d(np.asarray(speeds, float))
    frac = np.linspace(-1.0, 1.0, n_points)
    out_lat, out_long = [], []
    for v in speeds:
        ay = frac * car.lateral_limit(v)
        acc, brk = car.accel_limit(v, ay), -car.brake_limit(v, ay)
        out_lat.append(np.concatenate([ay, ay[::-1]]))
        out_long.append(np.concatenate([acc, brk[::-1]]))
    return np.asarray(out_lat), np.asarray(out_long)


def plot_ggv(car: PointMass, lap: LapSimResult | LapTrace | None = None, path=None, ax=None):
    """The g-g-v envelope at a few speeds, with the lap's operating points on top.

    Example:
        >>> from hics_jax import load_vehicle
        >>> from hics_jax.inputs import PointMass
        >>> ax = plot_ggv(PointMass.from_vehicle(load_vehicle("bs19")))
        >>> ax.get_title(), len(ax.get_lines())
        ('g-g-v envelope', 5)
    """
    fig = None
    if ax is None:
        fig = _figure(6, 5)
        ax = fig.add_subplot()
    v_top = car.top_speed()
    speeds = np.linspace(5.0, min(v_top, 40.0), 5)
    lat, lon = ggv_envelope(car, speeds)
    for v, la, lo in zip(speeds, lat, lon, strict=True):
        ax.plot(la / G, lo / G, label=f"{v:.0f} m/s")
    if lap is not None:
        _, _, _, a_long, a_lat = _lap_arrays(lap)
        ax.plot(a_lat / G, a_long / G, ".", ms=2, color="k", alpha=0.4, label="lap")
    ax.set_xlabel("a_lat [g] (left +)")
    ax.set_ylabel("a_long [g]")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    ax.set_title("g-g-v envelope")
    if fig is not None and path is not None:
        return _save(fig, path)
    return ax


def plot_lap(lap: LapSimResult | LapTrace, out, car: PointMass | None = None) -> list[Path]:
    """All lap plots: one PNG with every panel, or a folder of separate PNGs.

    Args:
        lap: a simulated lap or a trace.
        out: a ``.png`` path (one figure) or a folder (``track_map.png``, ``lap_traces.png``,
            ``ggv.png``).
        car: the point-mass car, for the envelope (left out when None).

    Example:
        >>> import tempfile
        >>> from hics_jax import load_vehicle
        >>> from hics_jax.inputs import PointMass, simulate_lap
        >>> veh = load_vehicle("bs19")
        >>> lap = simulate_lap(veh, "fs-paper")
        >>> paths = plot_lap(lap, tempfile.mkdtemp(), PointMass.from_vehicle(veh))
        >>> sorted(p.name for p in paths)
        ['ggv.png', 'lap_traces.png', 'track_map.png']
    """
    out = Path(out)
    has_map = isinstance(lap, LapSimResult) and lap.track is not None
    if out.suffix.lower() == ".png":
        fig = _figure(13, 8)
        grid = fig.add_gridspec(3, 2)
        axes = [fig.add_subplot(grid[i, 1]) for i in range(3)]
        plot_lap_traces(lap, axes=axes)
        if has_map:
            plot_track_map(lap, ax=fig.add_subplot(grid[0:2, 0]))
        if car is not None:
            plot_ggv(car, lap, ax=fig.add_subplot(grid[2, 0]))
        return [_save(fig, out)]
    if out.suffix:
        raise InputError(f"out: expected a .png file or a folder, got {str(out)!r}")
    paths = [plot_lap_traces(lap, out / "lap_traces.png")]
    if has_map:
        paths.append(plot_track_map(lap, out / "track_map.png"))
    if car is not None:
        paths.append(plot_ggv(car, lap, out / "ggv.png"))
    return paths


def plot_road(
    road: Road, path, iso_class: str = "A", level: str = "upper", band=ISO_BAND, segment=None
) -> Path:
    """The two tracks' profiles, and their Welch PSD against the ISO 8608 line.

    ``segment`` is the Welch segment length in samples (default: a quarter of the road, at
    most 8192, so that about seven half-overlapping segments are averaged).

    Example:
        >>> import tempfile, pathlib
        >>> from hics_jax.inputs import iso8608_road
        >>> road = iso8608_road(0, length=200.0)
        >>> path = plot_road(road, pathlib.Path(tempfile.mkdtemp()) / "road.png")
        >>> path.suffix, path.stat().st_size > 0
        ('.png', True)
    """
    h = np.asarray(road.heights)
    if segment is None:
        segment = int(min(8192, max(road.n_points // 4, 16)))
    s = road.s
    fig = _figure(8, 7)
    ax1, ax2 = fig.subplots(2, 1)
    for row, label in zip(h, ("left", "right"), strict=True):
        ax1.plot(s, 1e3 * row, lw=0.7, label=label)
        n, p = welch_psd(row, road.dx, segment)
        keep = n > 0
        ax2.loglog(n[keep], p[keep], lw=0.8, label=f"{label} (Welch)")
    nb = np.geomspace(band[0], band[1], 50)
    ax2.loglog(nb, iso_psd(nb, iso_class, level), "k--", label=f"ISO 8608 class {iso_class}")
    ax1.set_xlabel("s [m]")
    ax1.set_ylabel("height [mm]")
    ax1.legend(loc="best")
    ax2.set_xlabel("spatial frequency n [cycles/m]")
    ax2.set_ylabel("Gd(n) [m³]")
    ax2.set_xlim(band[0] / 2, band[1] * 2)
    ax2.set_ylim(iso_psd(band[1], iso_class, level) / 1e3, iso_psd(band[0], iso_class, level) * 10)
    ax2.legend(loc="best")
    ax2.grid(True, which="both", alpha=0.3)
    return _save(fig, path)
