"""The transient ride test: drive a setup over discrete road events and read the response.

:func:`event_response` runs the engine at constant speed over a road with
:class:`~hics_jax.inputs.RoadEvent` s (alone on a flat road, or added to an ISO 8608 road),
records the outputs at ``rate`` Hz, and reduces them per wheel to the numbers a ride
engineer reads (docs/inputs.md):

- **peak tyre load**: the largest dynamic tyre load (load above the static share, N) over
  the run, and the smallest (most negative: towards lifting the wheel);
- **peak travel**: the largest compression and the largest rebound of the suspension
  ``d_i = x_i - z_i`` (docs/conventions.md) caused by the events, m;
- **time to settle**: from the moment the first event reaches the wheel's axle to the last
  time the event-caused travel is more than ``threshold`` (5%) of its peak away from its
  final value; ``NaN`` if it has not settled (stayed in the band for 0.5 s) before the run
  ends.

"Caused by the events" is the run with the events minus the same run without them (the
same seeds); on a flat road that baseline is the static state at speed. The final value is
the static equilibrium on the road the events leave behind (zero but for a step), which the
springs and tyres, being linear, give exactly for any damper law.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .._errors import InputError
from ..models import WHEELS

BODY = ("bounce", "roll", "pitch")
SETTLE_HOLD_S = 0.5  # a settled signal stays in its band this long before the run ends


@dataclass(frozen=True)
class EventResponse:
    """Time histories and per-wheel results of one event run (arrays over seeds first).

    Attributes:
        t: ``(T,)`` times, s.
        road: ``(S, T, 4)`` road height under each wheel, m.
        body: ``(S, T, 3)`` event-caused bounce (m), roll and pitch (rad).
        travel: ``(S, T, 4)`` event-caused suspension travel, compression positive, m.
        tyre_load: ``(S, T, 4)`` dynamic tyre load of the run with the events, N.
        final_travel: ``(4,)`` the static travel the events leave behind, m.
        t_hit: ``(4,)`` when the first event reaches each wheel's axle, s.
        peak_tyre_load, min_tyre_load, peak_compression, peak_rebound, settle_time:
            ``(S, 4)`` the per-wheel results above.
        body_peak: ``(S, 3)`` peak absolute event-caused bounce, roll, pitch.
        body_settle_time: ``(S, 3)``.
    """

    setup: str
    speed: float
    events: tuple
    t: np.ndarray
    road: np.ndarray
    body: np.ndarray
    travel: np.ndarray
    tyre_load: np.ndarray
    final_travel: np.ndarray
    t_hit: np.ndarray
    peak_tyre_load: np.ndarray
    min_tyre_load: np.ndarray
    peak_compression: np.ndarray
    peak_rebound: np.ndarray
    settle_time: np.ndarray
    body_peak: np.ndarray
    body_settle_time: np.ndarray
    threshold: float

    def as_json(self) -> dict:
        def per_wheel(a):
            return {w: float(np.mean(a[:, i])) for i, w in enumerate(WHEELS)}

        def nanmean(a):
            return float(np.mean(a)) if np.all(np.isfinite(a)) else float("nan")

        return {
            "setup": self.setup,
            "speed_mps": self.speed,
            "events": [asdict(ev) for ev in self.events],
            "seeds": int(self.peak_tyre_load.shape[0]),
            "threshold": self.threshold,
            "wheels": {
                w: {
                    "peak_tyre_load_N": float(np.mean(self.peak_tyre_load[:, i])),
                    "min_tyre_load_N": float(np.mean(self.min_tyre_load[:, i])),
                    "peak_travel_m": float(np.mean(self.peak_compression[:, i])),
                    "peak_rebound_m": float(np.mean(self.peak_rebound[:, i])),
                    "settle_time_s": nanmean(self.settle_time[:, i]),
                    "t_hit_s": float(self.t_hit[i]),
                }
                for i, w in enumerate(WHEELS)
            },
            "body": {
                name: {"peak": float(np.mean(self.body_peak[:, j])),
                       "unit": "m" if name == "bounce" else "rad",
                       "settle_time_s": nanmean(self.body_settle_time[:, j])}
                for j, name in enumerate(BODY)
            },
            "peak_tyre_load_N": per_wheel(self.peak_tyre_load),
            "peak_travel_m": per_wheel(self.peak_compression),
        }


def settle_time(dev: np.ndarray, t: np.ndarray, t_hit, final, threshold: float = 0.05,
                hold: float = SETTLE_HOLD_S):
    """Time from ``t_hit`` to the last time ``|dev - final|`` exceeds ``threshold`` × its peak.

    ``dev`` has time on axis ``-2`` and channels on ``-1``. A signal counts as settled only if
    it then stays in the band for at least ``hold`` seconds before the run ends (so that a
    slow oscillation caught between two peaks is not taken as settled); otherwise NaN. 0
    where nothing ever moved.

    Example:
        >>> t = np.linspace(0.0, 5.0, 5001)
        >>> x = np.exp(-t) * np.cos(20 * t)  # decays to 5% of its peak near t = 3
        >>> float(np.round(settle_time(x[:, None], t, np.zeros(1), np.zeros(1))[0], 1))
        3.0
    """
    d = np.abs(dev - final)
    peak = d.max(axis=-2, keepdims=True)
    over = d > threshold * peak
    last = over.shape[-2] - 1 - np.argmax(over[..., ::-1, :], axis=-2)
    out = t[last] - t_hit
    out = np.where(t[last] > t[-1] - hold, np.nan, np.maximum(out, 0.0))
    return np.where(peak[..., 0, :] > 0, out, 0.0)


def event_response(
    setup,
    events,
    *,
    speed: float = 10.0,
    duration: float | None = None,
    iso_class: str | None = None,
    seeds: int = 1,
    master_seed: int = 0,
    dx: float = 0.01,
    rate: float = 1000.0,
    threshold: float = 0.05,
    solver=None,
) -> EventResponse:
    """Drive ``setup`` at ``speed`` over ``events`` and reduce the response (module docstring).

    Args:
        setup: a Setup (from :func:`hics_jax.load_setup`).
        events: a sequence of :class:`~hics_jax.inputs.RoadEvent`; each must start ahead of
            the front wheels (``at`` greater than the wheelbase).
        speed: constant speed, m/s.
        duration: run time, s (default: until the rear wheels leave the last event, plus 3 s).
        iso_class: None for a flat road, or an ISO class to add the events to a random road.
        seeds: random-road seeds (only with ``iso_class``).
        master_seed: the random road's master seed.
        dx: road grid step, m (fine, so that short edges keep their shape).
        rate: recording rate of the histories, Hz.
        threshold: the settling band as a fraction of each signal's peak.
        solver: a :class:`~hics_jax.SolverConfig` (default: fixed-step RK4 at <= 0.5 ms).

    Example:
        >>> import hics_jax
        >>> from hics_jax.inputs import RoadEvent
        >>> r = event_response(hics_jax.load_setup("bs19-passive"),  # as tests/test_events.py
        ...                    [RoadEvent("bump", at=3.0, height=0.01, length=0.5)],
        ...                    speed=10.0, duration=2.0)
        >>> r.peak_tyre_load.shape, bool((r.peak_tyre_load > 0).all())
        ((1, 4), True)
    """
    import jax.numpy as jnp

    from ..engine import RoadSpec, SolverConfig, simulate
    from ..inputs import ConstantSpeed, RoadEvent, event_heights
    from ..models import build_model, corner_matrix, static_equilibrium

    events = tuple(events)
    if not events or not all(isinstance(e, RoadEvent) for e in events):
        raise InputError("events: expected one or more RoadEvent")
    if not (math.isfinite(float(speed)) and speed > 0):
        raise InputError(f"speed: must be > 0 m/s, got {speed!r}")
    if not (0 < threshold < 1):
        raise InputError(f"threshold: must be in (0, 1), got {threshold!r}")
    wb = float(setup.vehicle.wheelbase)
    first = min(e.at for e in events)
    if first <= wb:
        raise InputError(f"event at: {first:g} m is not ahead of the front wheels (they start "
                         f"at the wheelbase, {wb:g} m)")
    if duration is None:
        duration = max(e.end for e in events) / speed + 3.0
    if not (math.isfinite(float(duration)) and duration > 0):
        raise InputError(f"duration: must be > 0 s, got {duration!r}")
    if iso_class is None and seeds != 1:
        raise InputError("seeds: a flat road has one seed; give iso_class for random roads")
    # The a-priori step, not a pilot per road: the event run and its base run must share it.
    solver = SolverConfig(dt_max=5e-4, metric_tol=None) if solver is None else solver
    n_save = round(duration * rate) + 1
    sc = ConstantSpeed(speed=float(speed), duration=float(duration))
    kw = dict(master_seed=master_seed, solver=solver, n_save=n_save, progress=False)
    with_ev = simulate(setup, sc, seeds, road=RoadSpec(iso_class=iso_class, dx=dx, events=events),
                       **kw)
    hist = np.asarray(with_ev.histories)  # (S, T, 19): 15 outputs, then the 4 road heights
    t = np.asarray(with_ev.history_times)
    if iso_class is None:
        base = hist[:, :1, :]  # flat road: the static state at speed, held
    else:
        base = np.asarray(simulate(setup, sc, seeds, road=RoadSpec(iso_class=iso_class, dx=dx),
                                   **kw).histories)
    diff = hist - base
    g = np.asarray(corner_matrix(setup.vehicle), float)  # z = G [x, phi, theta]
    body = diff[..., 0:3]
    travel = diff[..., 7:11] - body @ g.T  # d = x_wheel - z
    tyre = hist[..., 11:15]

    # Where the events leave the road: the static equilibrium there (springs are linear).
    s_end = speed * duration
    h_end, _ = event_heights(events, np.array([s_end + wb, s_end]))
    y_end = np.array([h_end[0, 0], h_end[1, 0], h_end[0, 1], h_end[1, 1]])  # FL FR RL RR
    model = build_model(setup)
    q_end = np.asarray(static_equilibrium(model, jnp.asarray(y_end), jnp.zeros(7)))
    body_end = q_end[:3]
    travel_end = q_end[3:] - g @ body_end

    t_hit = np.array([(first - wb) / speed] * 2 + [first / speed] * 2)
    return EventResponse(
        setup=setup.name,
        speed=float(speed),
        events=events,
        t=t,
        road=hist[..., 15:19],
        body=body,
        travel=travel,
        tyre_load=tyre,
        final_travel=travel_end,
        t_hit=t_hit,
        peak_tyre_load=tyre.max(axis=1),
        min_tyre_load=tyre.min(axis=1),
        peak_compression=np.maximum(travel.max(axis=1), 0.0),
        peak_rebound=np.maximum(-travel.min(axis=1), 0.0),
        settle_time=settle_time(travel, t, t_hit, travel_end, threshold),
        body_peak=np.abs(body).max(axis=1),
        body_settle_time=settle_time(body, t, np.full(3, t_hit[0]), body_end, threshold),
        threshold=float(threshold),
    )


def plot_event_response(resp: EventResponse, path, seed: int = 0):
    """Road, body motion, suspension travel and tyre load against time, per wheel.

    Example:
        >>> import tempfile, pathlib, hics_jax
        >>> from hics_jax.inputs import RoadEvent
        >>> r = event_response(hics_jax.load_setup("bs19-passive"),  # the same compiled run
        ...                    [RoadEvent("bump", at=3.0, height=0.01, length=0.5)],
        ...                    speed=10.0, duration=2.0)
        >>> p = plot_event_response(r, pathlib.Path(tempfile.mkdtemp()) / "ev.png")
        >>> p.suffix, p.stat().st_size > 0
        ('.png', True)
    """
    from .._plotting import new_figure as _figure
    from .._plotting import save_figure as _save

    fig = _figure(9, 10)
    axes = fig.subplots(5, 1, sharex=True)
    t = resp.t
    for i, w in enumerate(WHEELS):
        style = dict(color=f"C{i}", lw=1.0, ls="-" if i % 2 == 0 else "--", label=w)
        axes[0].plot(t, 1e3 * resp.road[seed, :, i], **style)
        axes[2].plot(t, 1e3 * resp.travel[seed, :, i], **style)
        axes[3].plot(t, 1e-3 * resp.tyre_load[seed, :, i], **style)
        st = resp.settle_time[seed, i]
        if np.isfinite(st):
            axes[2].axvline(resp.t_hit[i] + st, color=f"C{i}", lw=0.6, ls=":")
    axes[1].plot(t, 1e3 * resp.body[seed, :, 0], color="k", lw=1.0, label="bounce [mm]")
    axes[4].plot(t, np.degrees(resp.body[seed, :, 1]), color="C4", lw=1.0, label="roll [deg]")
    axes[4].plot(t, np.degrees(resp.body[seed, :, 2]), color="C5", lw=1.0, label="pitch [deg]")
    for ax, lab in zip(axes, ("road under wheel [mm]", "bounce [mm]",
                              "suspension travel [mm]\n(compression +)", "dynamic tyre load [kN]",
                              "roll, pitch [deg]"), strict=True):
        ax.set_ylabel(lab, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
        for th in sorted(set(resp.t_hit.tolist())):
            ax.axvline(th, color="0.6", lw=0.6, ls="--")
    axes[-1].set_xlabel("t [s]")
    kinds = ", ".join(f"{e.kind} {1e3 * e.height:g} mm at {e.at:g} m ({e.track})"
                      for e in resp.events)
    axes[0].set_title(f"{resp.setup} at {resp.speed:g} m/s over {kinds}\n"
                      f"dashed grey: the event reaches the front / rear axle; dotted: "
                      f"travel settled within {100 * resp.threshold:g}%", fontsize=9)
    return _save(fig, path, dpi=90)
