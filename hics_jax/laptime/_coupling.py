"""The coupling: ride Monte Carlo on the lap → effective grip and downforce → a new lap.

One iteration (docs/laptime.md, "Method"):

1. The ride model drives the current lap's trace over every road seed (the engine's
   :func:`~hics_jax.engine.solve_batch`, with the outputs saved every ``save_dt``).
2. At every saved instant, per seed: the four tyre loads (the contact law's, so a lifted
   wheel carries 0) corrected for the aero map's change of downforce and balance, their
   spread ``Σ (F_j - N/4)²`` and the aero factor ``C_L / C_L0`` from the ride heights. Each is
   averaged over ``average_time`` (the tyre and the driver do not follow a 15 Hz wheel hop)
   and taken onto the lap's distance mesh.
3. The expectation over seeds gives the effective grip change
   ``μ0 pdy2 / Fz0 E[Σ (F_j - N/4)²]`` (``_tyre``) and the effective aero factor; the JAX lap
   runs with them and gives a new speed profile, hence a new trace.

Iterate (under-relaxed) until the lap that the ride on a trace asks for differs from the
lap that made the trace by less than ``tol`` seconds. The per-seed lap
times then come from each seed's own grip and aero factor on the converged trace (their mean
is close to, not equal to, the lap of the expected grip, which is reported too).

Every trace of one call has the same time grid and every road the same length (the lap is
followed by a tail at its final speed up to a fixed duration), so the ride is compiled once
per setup structure, whatever the lap time.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _stats
from .._concrete import concrete_float
from .._errors import InputError
from .._precision import run_dtype
from .._setup import LapTimeParams, Setup
from .._xla import filter_jit
from ..engine import (
    BatchConfig,
    Executor,
    RoadSpec,
    SolverConfig,
    seed_indices,
    setup_stability_bound,
    solve_batch,
)
from ..inputs import LapTrace, Track, load_track
from ..models import static_wheel_loads
from ._aero import aero_factor, check_aero, heave_pitch, ride_heights
from ._lapsim import LapCar, LapMesh, build_mesh, run_lap
from ._tyre import check_friction, grip_change

# columns of the engine's saved outputs (engine OUTPUTS, then the four road heights)
_BOUNCE, _PITCH, _LOADS, _ROAD = 0, 2, slice(11, 15), slice(15, 19)
_LIFT_SHARE = 0.01  # a wheel below 1% of Fz0 counts as lifted (the smooth law never hits 0)
# the rigid car; 0-d arrays like a loaded vehicle's, so both share one compiled ride_on_lap
ZERO = LapTimeParams(**{k: np.asarray(v) for k, v in dict(
    pdy2=0.0, aero_heave=0.0, aero_pitch=0.0, aero_pitch_loss=0.0,
    aero_pitch_angle=float(np.deg2rad(1.3)), aero_balance_pitch=0.0).items()})
TERMS = ("load_transfer", "load_variation", "contact_loss", "aero")


class LapTimeNotConverged(RuntimeError):
    """The fixed point of ride and lap did not converge in the allowed iterations."""


@dataclass(frozen=True)
class LapTimeConfig:
    """How a lap time is computed (everything but the setup and the seeds).

    Attributes:
        track: built-in name or track TOML path.
        road: the road spec (ISO class A by default).
        solver: the ride's integration method.
        master_seed: the study's master seed.
        tol: convergence tolerance on the lap time between iterations, s.
        max_iterations: ride Monte Carlos allowed before giving up.
        relaxation: the share of each iteration's change of the lap's inputs that is taken
            (under-relaxation: a faster lap loads the tyres more, which slows the next lap,
            so the plain iteration alternates; 0.6 damps that).
        average_time: window of the moving average of loads and aero factor, s.
        save_dt: step of the saved ride outputs, s.
        tail: seconds of ride window beyond the base lap (a lap longer than the base lap
            by more than this is refused).
        ds, transition_length, jerk_time: the lap's mesh step, clothoid length and pedal
            time, as for :func:`~hics_jax.inputs.simulate_lap`.
        params: the sensitivities; None takes the vehicle's ``[laptime]`` table.
    """

    track: str = "fs-paper"
    road: RoadSpec = field(default_factory=RoadSpec)
    solver: SolverConfig = field(default_factory=SolverConfig)
    master_seed: int = 0
    tol: float = 5e-3
    max_iterations: int = 15
    relaxation: float = 0.6
    average_time: float = 0.1
    save_dt: float = 0.005
    tail: float = 2.0
    ds: float = 0.25
    transition_length: float = 4.0
    jerk_time: float = 0.2
    params: LapTimeParams | None = None

    def with_fixed_step(self, setup: Setup) -> LapTimeConfig:
        """This config with the ride's fixed step chosen once, from ``setup``'s values.

        The automatic step (``min(dt_max, safety × RK4's stability bound)``) depends on the
        setup, and rounded to whole steps of the ride window it jumps as a parameter moves;
        chosen once from a baseline and passed to every evaluation of a scan or an
        optimisation, it is held (docs/laptime.md: on bs19-his it is not what makes the
        lap bumpy, but it is a discrete per-setup choice all the same).
        """
        return dataclasses.replace(self, solver=fixed_step_solver(self.solver, setup))


def fixed_step_solver(solver: SolverConfig, setup: Setup) -> SolverConfig:
    """``solver`` with its automatic step (``min(dt_max, safety × RK4's stability bound)``)
    fixed from ``setup``'s values; an adaptive solver or a fixed ``dt`` as it is. Shared by
    both lap-time couplings' ``with_fixed_step``."""
    if solver.adaptive or solver.dt is not None:
        return solver
    fixed = dataclasses.replace(solver, method="rk4") if solver.auto else solver
    bound = setup_stability_bound(concrete_tree(setup), fixed)
    return dataclasses.replace(fixed, dt=float(min(solver.dt_max, solver.safety * bound)))


def lap_params(setup: Setup, params: LapTimeParams | None) -> LapTimeParams:
    """The sensitivities a lap-time call uses: ``params`` if given, else the vehicle's
    ``[laptime]`` table, else none (:data:`ZERO`, the rigid car)."""
    if params is not None:
        return params
    return ZERO if setup.vehicle.laptime is None else setup.vehicle.laptime


def _params(setup: Setup, cfg: LapTimeConfig) -> LapTimeParams:
    return lap_params(setup, cfg.params)


def concrete_tree(tree):
    """The tree's values as numpy, held fixed (works under ``jax.grad``, not under ``jit``)."""
    return jax.tree_util.tree_map(
        lambda x: np.asarray(concrete_float(x, "lap-time setup")) if eqx.is_array(x) and
        np.ndim(x) == 0 else (np.asarray(jax.lax.stop_gradient(x)) if eqx.is_array(x) else x),
        tree)


@dataclass(frozen=True)
class _Window:
    """The fixed time grid of every trace of one call, and the ride's batch config."""

    n_points: int
    dt: float
    duration: float
    road_length: float
    t_save: np.ndarray
    batch: BatchConfig


def _window(cfg: LapTimeConfig, base_time: float, distance: float, v_top: float) -> _Window:
    duration = base_time + cfg.tail
    dt = 0.01
    n = math.ceil(duration / dt)
    duration = n * dt
    # the tail runs at the lap's final speed, at most the top speed: size the road for that
    road_length = distance + v_top * (duration - 0.5 * base_time) + cfg.road.margin
    n_save = math.ceil(duration / cfg.save_dt) + 1
    batch = BatchConfig(road=cfg.road, solver=cfg.solver, road_length=float(road_length),
                        duration=float(duration), n_save=int(n_save))
    return _Window(n_points=n + 1, dt=dt, duration=duration, road_length=road_length,
                   t_save=np.linspace(0.0, duration, n_save), batch=batch)


def lap_trace(lap, mesh: LapMesh, win: _Window, name: str) -> LapTrace:
    """The lap (concrete) on the window's time grid, then its final speed held to the end."""
    tg, vg = np.asarray(lap.t_fine), np.asarray(lap.v_fine)
    sg = np.asarray(lap.s_fine)
    T = float(tg[-1])
    if not T < win.duration - 0.05:
        raise InputError(
            f"lap time: {T:.3f} s exceeds the ride window of {win.duration:.2f} s (the base lap "
            "plus its tail); the setup loses more time than the tail allows"
        )
    t_u = np.arange(win.n_points) * win.dt
    v_u = np.interp(t_u, tg, vg)  # holds the final speed beyond T
    s_u = np.concatenate([[0.0], np.cumsum(0.5 * (v_u[1:] + v_u[:-1]) * win.dt)])
    inside = t_u <= T
    a_long = np.where(inside, np.gradient(v_u, t_u), 0.0)
    mid = np.asarray(mesh.midpoints)
    k_u = np.where(s_u <= float(mesh.s[-1]),
                   np.interp(np.interp(t_u, tg, sg), mid, np.asarray(mesh.kappa)), 0.0)
    return LapTrace(t=jnp.asarray(t_u), s=jnp.asarray(s_u), v=jnp.asarray(v_u),
                    a_long=jnp.asarray(a_long), a_lat=jnp.asarray(v_u * v_u * k_u),
                    dt=float(win.dt), name=name)


def _ride_fn(batch: BatchConfig):
    """The ride's jitted solve, given its roads: keyed without the road spec, so laps on
    every road class share one compile (the roads are generated once per call, outside)."""
    return _ride_solve(dataclasses.replace(batch, road=RoadSpec()))


@lru_cache(maxsize=16)
def _ride_solve(batch: BatchConfig):
    def run(setup, trace, roads):
        out = solve_batch(setup, trace, None, None, batch, roads=roads)
        return out.histories, out.status

    jitted = filter_jit(run)

    def ride(setup, trace, roads):
        # Names are static fields, so they would key the compile: dropped here, at the jit's
        # one door, or each fixed-point iteration's trace ("... lap 3") compiles it again.
        return jitted(setup.nameless(), trace.nameless(), roads)

    return ride


def _box(x, n: int):
    """Centred moving mean of ``n`` samples along the last axis (shorter at the ends)."""
    if n <= 1:
        return x
    lo_off, hi_off = n // 2, n - n // 2
    m = x.shape[-1]
    c = jnp.concatenate([jnp.zeros((*x.shape[:-1], 1), x.dtype), jnp.cumsum(x, axis=-1)],
                        axis=-1)
    k = jnp.arange(m)
    lo = jnp.maximum(k - lo_off, 0)
    hi = jnp.minimum(k + hi_off, m)
    width = jnp.broadcast_to((hi - lo).astype(x.dtype), x.shape)
    return (c[..., hi] - c[..., lo]) / width


class RideOnLap(eqx.Module):
    """What the ride gives the lap, per seed, on the mesh intervals.

    Attributes:
        spread: ``Σ (F_j - N/4)²`` averaged, N², ``(B, M-1)``.
        spread_transfer: the same of the seed-mean loads (the load transfer), ``(M-1,)``.
        spread_lifted: the part of ``spread`` beyond ``spread_transfer`` at instants when a
            wheel is lifted, ``(B, M-1)``.
        aero: ``C_L / C_L0`` averaged, ``(B, M-1)``.
        load_max: the largest tyre load, N, per seed.
        heave, pitch: ride-height heave (m) and pitch (rad) at the saved instants, ``(B, S)``.
        lifted_share: share of saved instants with a wheel lifted, per seed.
    """

    spread: Float[Array, "B Mm1"]
    spread_transfer: Float[Array, " Mm1"]
    spread_lifted: Float[Array, "B Mm1"]
    aero: Float[Array, "B Mm1"]
    load_max: Float[Array, " B"]
    heave: Float[Array, "B S"]
    pitch: Float[Array, "B S"]
    lifted_share: Float[Array, " B"]


@filter_jit
def ride_on_lap(setup: Setup, params: LapTimeParams, car: LapCar, hist, trace_s_at_save,
                v_at_save, mesh: LapMesh, n_avg: int) -> RideOnLap:
    """Turn saved ride outputs ``(B, S, 19)`` into the lap's per-interval inputs."""
    veh = setup.vehicle
    a1, a2 = veh.a1, veh.a2
    f0 = static_wheel_loads(veh)
    loads = f0[None, :, None] + jnp.moveaxis(hist[:, :, _LOADS], 2, 1)  # (B, 4, S)
    road = jnp.moveaxis(hist[:, :, _ROAD], 2, 1)
    h_f, h_r = ride_heights(hist[:, :, _BOUNCE], hist[:, :, _PITCH],
                           jnp.moveaxis(road, 1, 0), a1, a2)
    heave, pitch = heave_pitch(h_f, h_r, a1, a2)
    c = aero_factor(params, heave, pitch)
    # The ride model carries the constant-C_L downforce at the static front share; move the
    # map's extra downforce (and its balance shift) onto the axles, half per wheel.
    d0 = (car.lift_rate(1.0) * v_at_save**2)[None, :]
    share0 = veh.aero_front_share
    share = share0 + params.aero_balance_pitch * pitch
    extra_f = d0 * (c * share - share0)
    extra_r = d0 * (c * (1.0 - share) - (1.0 - share0))
    extra = 0.5 * jnp.stack([extra_f, extra_f, extra_r, extra_r], axis=1)
    loads = jnp.maximum(loads + extra, 0.0)
    fz0 = car.weight / 4.0
    dev2 = (loads - jnp.mean(loads, axis=1, keepdims=True)) ** 2
    lifted = loads < _LIFT_SHARE * fz0
    spread = jnp.sum(dev2, axis=1)
    mean_loads = jnp.mean(loads, axis=0)
    spread_tr = jnp.sum((mean_loads - jnp.mean(mean_loads, axis=0, keepdims=True)) ** 2, axis=0)
    # the spread beyond the seed-mean loads' at instants with a wheel lifted
    any_lifted = jnp.any(lifted, axis=1)
    spread_lifted = jnp.where(any_lifted, spread - spread_tr[None, :], 0.0)
    x = jnp.asarray(trace_s_at_save)
    mid = mesh.midpoints

    def onto_mesh(q):  # (..., S) → (..., M-1)
        q = _box(q, n_avg)
        flat = q.reshape(-1, q.shape[-1])
        out = jax.vmap(lambda row: jnp.interp(mid, x, row))(flat)
        return out.reshape((*q.shape[:-1], mid.shape[0]))

    return RideOnLap(
        spread=onto_mesh(spread), spread_transfer=onto_mesh(spread_tr),
        spread_lifted=onto_mesh(spread_lifted), aero=onto_mesh(c),
        load_max=jnp.max(loads, axis=(1, 2)), heave=heave, pitch=pitch,
        lifted_share=jnp.mean(jnp.any(lifted, axis=1), axis=1),
    )


def _lap_inputs(car: LapCar, params: LapTimeParams, ride: RideOnLap, off: tuple[str, ...] = ()):
    """Per-seed ``(aero, dgrip)`` with the named terms of :data:`TERMS` switched off.

    The spread is the load transfer (the spread of the seed-mean loads) plus the load
    variation (the rest: what the road and the car's own motion add); the contact loss is
    the part of the load variation at instants with a wheel lifted. Switching a term off
    subtracts it.
    """
    spread = ride.spread
    transfer = jnp.broadcast_to(ride.spread_transfer, spread.shape)
    if "load_variation" in off:
        spread = transfer
    elif "contact_loss" in off:
        spread = spread - ride.spread_lifted
    if "load_transfer" in off:
        spread = spread - transfer
    dgrip = grip_change(car.mu, params.pdy2, car.weight / 4.0, spread)
    aero = jnp.ones_like(ride.aero) if "aero" in off else ride.aero
    return aero, dgrip


@filter_jit
def _one_lap(car: LapCar, mesh: LapMesh, aero, dgrip):
    return run_lap(car, mesh, aero, dgrip)


@dataclass(frozen=True)
class LapTimeResult:
    """The lap time a setup buys, per seed, with its base lap and where the time goes.

    Attributes:
        setup: the setup's name.
        track: the track's name.
        seeds: the seed indices.
        lap_time_s: per-seed lap time, s, ``(n_seeds,)`` (a JAX array: differentiable with
            respect to the setup, with the converged trace held fixed).
        base_lap_time_s: the rigid car on a smooth road, s.
        expected_lap_time_s: the lap of the seed-expected grip and downforce, s.
        breakdown_s: seconds each term costs (the expected lap less the lap with that term
            off): ``load_transfer``, ``load_variation`` (of which ``contact_loss``), ``aero``.
        iterations: ride Monte Carlos run to the fixed point.
        history_s: the base lap, then the lap each iteration's ride asks for.
        residuals_s: per iteration, how far the lap the ride asks for is from the lap
            whose trace it rode (the fixed-point residual; the last one is below ``tol``).
        segments: per track segment, ``{"name", "end_m", "base_s", "lap_s", "loss_s"}``.
        s_m, v_base, v_lap: mesh distance and the base and expected laps' speeds there.
        lifted_share: per seed, share of the lap with a wheel lifted.
        params: the sensitivities used.
        trace: the converged lap trace the last ride ran on.
    """

    setup: str
    track: str
    seeds: np.ndarray
    lap_time_s: Any
    base_lap_time_s: float
    expected_lap_time_s: float
    breakdown_s: dict[str, float]
    iterations: int
    history_s: list[float]
    residuals_s: list[float]
    segments: list[dict]
    s_m: np.ndarray
    v_base: np.ndarray
    v_lap: np.ndarray
    lifted_share: np.ndarray
    params: dict[str, float]
    trace: LapTrace | None = None

    def as_json(self) -> dict:
        laps = np.asarray(jax.lax.stop_gradient(self.lap_time_s), float)
        s = _stats.summarize(laps)
        return {
            "setup": self.setup, "track": self.track, "seeds": int(self.seeds.size),
            "base_lap_time_s": self.base_lap_time_s,
            "lap_time_s": {"mean": s["mean"], "std": s["std"], "ci95": s["ci95"]},
            "lap_time_loss_s": _stats.summarize(laps - self.base_lap_time_s),
            "expected_lap_time_s": self.expected_lap_time_s,
            "breakdown_s": self.breakdown_s,
            "iterations": self.iterations,
            "residual_s": float(self.residuals_s[-1]) if self.residuals_s else 0.0,
            "history_s": self.history_s,
            "residuals_s": self.residuals_s,
            "segments": self.segments,
            "lifted_share_mean": float(np.mean(self.lifted_share)),
            "params": self.params,
            "per_seed_lap_time_s": laps.tolist(),
        }


def _fixed_point(ride, expected, car, params, mesh, cfg, base, trace, trace_of):
    """Iterate ride and lap until the ride on a lap's trace gives that lap back.

    ``ride(trace) -> (RideOnLap, status)`` runs the ride on a trace, ``expected(r)`` gives
    the lap's inputs it asks for, ``trace_of(lap, it)`` the trace of a lap. Starts from the
    base lap and its ``trace``; relaxes the inputs by ``cfg.relaxation``.

    Returns:
        ``(lap, trace, r, history, residuals)``: the converged lap, the trace its ride ran
        on, that ride, the lap times (the base lap's first) and the residuals.

    Raises:
        LapTimeNotConverged: a ride solve failed, a lap is not finite, or no fixed point
            within ``cfg.max_iterations``.
    """
    om = float(cfg.relaxation)
    if not 0 < om <= 1:
        raise InputError(f"relaxation: must lie in (0, 1], got {om!r}")
    n_int = mesh.n_intervals
    x = (jnp.ones(n_int), jnp.zeros(n_int))  # the lap's inputs: the base lap's
    lap, history, residuals = base, [float(base.lap_time)], []
    for it in range(1, cfg.max_iterations + 1):
        r, status = ride(trace)
        bad = np.asarray(status) != 0
        if bad.any():
            raise LapTimeNotConverged(
                f"lap time: the ride solve failed on {int(bad.sum())} of {bad.size} seeds "
                f"(iteration {it})")
        if it == 1:
            check_friction(float(params.pdy2), float(car.weight) / 4.0, float(jnp.max(r.load_max)))
            check_aero(params, np.asarray(r.heave), np.asarray(r.pitch))
        fx = expected(r)
        lap_fx = _one_lap(car, mesh, *fx)  # the lap this ride asks for
        t_fx = float(lap_fx.lap_time)
        if not math.isfinite(t_fx):
            raise LapTimeNotConverged(f"lap time: the lap of iteration {it} is not finite")
        history.append(t_fx)
        residuals.append(abs(t_fx - float(lap.lap_time)))
        # converged: the ride on this lap's trace gives this lap back, within tol
        if abs(t_fx - float(lap.lap_time)) < cfg.tol:
            return lap_fx, trace, r, history, residuals
        x = tuple(xi + om * (fi - xi) for xi, fi in zip(x, fx, strict=True))
        lap = _one_lap(car, mesh, *x)
        trace = trace_of(lap, it)
    steps = ", ".join(f"{x:.4f}" for x in history)
    raise LapTimeNotConverged(
        f"lap time: no fixed point within {cfg.tol:g} s after {cfg.max_iterations} "
        f"iterations (lap times {steps} s)")


def _per_seed_laps(car, mesh, aero, dg):
    """Each seed's lap on its own inputs: one compiled lap for every seed and the base lap
    alike, so that zero sensitivities give the base lap bit for bit (a vmapped lap may round
    differently)."""
    return jnp.stack([_one_lap(car, mesh, aero[i], dg[i]).lap_time for i in range(aero.shape[0])])


def _segment_losses(base, lap, mesh) -> list[dict]:
    """Each segment's time on the base lap and on the lap, and the loss between them."""
    s_nodes = np.asarray(mesh.s)
    ends = np.asarray(mesh.segment_end)
    tb = np.interp(ends, s_nodes, np.asarray(base.t_mesh))
    tl = np.interp(ends, s_nodes, np.asarray(lap.t_mesh))
    db, dl = np.diff(np.concatenate([[0.0], tb])), np.diff(np.concatenate([[0.0], tl]))
    return [{"name": n, "end_m": float(e), "base_s": float(b), "lap_s": float(x),
             "loss_s": float(x - b)}
            for n, e, b, x in zip(mesh.segment_names, ends, db, dl, strict=True)]


def lap_time(
    setup: Setup,
    track: str = "fs-paper",
    seeds: int | np.ndarray = 8,
    *,
    config: LapTimeConfig | None = None,
    dtype=None,
    hold: LapTimeResult | None = None,
) -> LapTimeResult:
    """The lap time of ``setup`` on ``track`` over road seeds, ride and lap at a fixed point.

    Args:
        setup: the car (from :func:`hics_jax.load_setup`).
        track: built-in name or track TOML path (standing start).
        seeds: a count N (indices 0 … N-1) or an array of seed indices.
        config: everything else (:class:`LapTimeConfig`); its ``track`` is replaced by
            ``track``.
        dtype: the ride's dtype (float64 by default).
        hold: a previous result on the same track and seeds whose converged trace is
            held: no fixed point is sought, the ride runs once on that trace (``iterations``
            0). With it, ``lap_time_s`` is exactly the function ``jax.grad`` differentiates.

    Returns:
        A :class:`LapTimeResult`; ``.lap_time_s`` has shape ``(n_seeds,)``.

    Raises:
        InputError: a bad input (a ``pdy2`` that makes the friction negative, an aero map
            with negative downforce, both at loads and ride heights this lap reaches).
        LapTimeNotConverged: no fixed point within ``config.max_iterations``.

    Example:
        >>> import hics_jax
        >>> res = hics_jax.lap_time(hics_jax.load_setup("bs19-passive"), seeds=2)  # doctest: +SKIP
        >>> res.lap_time_s.shape  # doctest: +SKIP
        (2,)
    """
    cfg = dataclasses.replace(config or LapTimeConfig(), track=track)
    idx = seed_indices(seeds)
    dtype = run_dtype(dtype)
    traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(setup))
    setup_d = setup.astype(dtype)
    fixed = concrete_tree(setup_d) if traced else setup_d
    params = concrete_tree(_params(fixed, cfg))
    # what needs no ride: μ at zero load, the pitch factor's range
    check_friction(float(params.pdy2), 1.0, 0.0)
    check_aero(params, np.zeros(1), np.zeros(1))
    car = LapCar.from_vehicle(fixed.vehicle, pdy2=float(params.pdy2))
    power, share = float(car.power), float(car.driven_share)
    if not (math.isfinite(power) and 0 < power <= 1e6):
        raise InputError(f"vehicle [lapsim] power: must lie in (0, 1000 kW], got "
                         f"{power / 1e3:g} kW")
    if not (math.isfinite(share) and 0 < share <= 1):
        raise InputError(f"vehicle [lapsim] driven_share: must lie in (0, 1], got {share:g}")
    trk = track if isinstance(track, Track) else load_track(track)
    mesh = build_mesh(car, trk, ds=cfg.ds, transition_length=cfg.transition_length,
                      jerk_time=cfg.jerk_time)
    n_int = mesh.n_intervals
    base = _one_lap(car, mesh, jnp.ones(n_int), jnp.zeros(n_int))
    base_time = float(base.lap_time)
    v_top = float(jnp.max(base.v_fine))
    win = _window(cfg, base_time, float(mesh.s[-1]), max(v_top, 1.0) * 1.5)
    n_avg = max(round(cfg.average_time / float(win.t_save[1] - win.t_save[0])), 1)
    ride_fn = _ride_fn(win.batch)
    # the seeds' roads: one generation for every iteration of the fixed point
    roads = Executor(win.batch, 1, dtype).roads(idx, cfg.master_seed)
    wheelbase = float(fixed.vehicle.wheelbase)

    def ride_inputs(s_for, trace):
        s_save = np.interp(win.t_save, np.asarray(trace.t), np.asarray(trace.s))
        if s_save[-1] + wheelbase > win.road_length - 1.0:
            raise InputError("lap-time ride window: the road is too short for the tail")
        v_save = jnp.asarray(np.interp(win.t_save, np.asarray(trace.t), np.asarray(trace.v)))
        hist, status = ride_fn(s_for, trace, roads)
        p_for = params if s_for is fixed else _params(s_for, cfg)
        r = ride_on_lap(s_for.nameless(), p_for, car, hist, s_save, v_save, mesh, n_avg)
        return r, status

    def expected(r: RideOnLap, off=()):
        aero, dg = _lap_inputs(car, params, r, off)
        return jnp.mean(aero, axis=0), jnp.mean(dg, axis=0)

    if hold is not None:
        trace = hold.trace
        r, _ = ride_inputs(fixed, trace)
        lap = _one_lap(car, mesh, *expected(r))
        history, residuals = [base_time, float(lap.lap_time)], []
    else:
        first = lap_trace(base, mesh, win, f"{trk.name} lap 0")
        lap, trace, r, history, residuals = _fixed_point(
            lambda trace: ride_inputs(fixed, trace), expected, car, params, mesh, cfg, base,
            first, lambda lap, it: lap_trace(lap, mesh, win, f"{trk.name} lap {it}"))
    # ``trace`` is the one the last ride ran on; ``lap`` is the lap it gives (within tol).
    expected_time = float(lap.lap_time)
    breakdown = {term: expected_time - float(_one_lap(car, mesh, *expected(r, (term,))).lap_time)
                 for term in TERMS}
    # per-seed laps: the traced setup's ride on the converged trace (what jax.grad sees)
    if traced:
        r_final, _ = ride_inputs(setup_d, trace)
        per_seed = _per_seed_laps(car, mesh, *_lap_inputs(car, _params(setup_d, cfg), r_final))
    else:
        per_seed = _per_seed_laps(car, mesh, *_lap_inputs(car, params, r))
    s_nodes = np.asarray(mesh.s)
    return LapTimeResult(
        setup=setup.name, track=trk.name, seeds=idx, lap_time_s=per_seed,
        base_lap_time_s=base_time, expected_lap_time_s=expected_time, breakdown_s=breakdown,
        iterations=0 if hold is not None else len(history) - 1, history_s=history,
        residuals_s=residuals,
        segments=_segment_losses(base, lap, mesh),
        s_m=s_nodes, v_base=np.interp(s_nodes, np.asarray(base.s_fine), np.asarray(base.v_fine)),
        v_lap=np.interp(s_nodes, np.asarray(lap.s_fine), np.asarray(lap.v_fine)),
        lifted_share=np.asarray(r.lifted_share),
        params={k: float(getattr(params, k)) for k in
                ("pdy2", "aero_heave", "aero_pitch", "aero_pitch_loss", "aero_pitch_angle",
                 "aero_balance_pitch")},
        trace=trace,
    )
