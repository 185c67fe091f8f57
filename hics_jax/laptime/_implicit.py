"""The axle-limited coupling (docs/laptime.md): the ride Monte Carlo on the lap → per-axle
grip and downforce → a new axle-limited lap, differentiated through the fixed point by the
implicit function theorem. The command line's default lap; in Python,
:func:`axle_lap_time` (:func:`hics_jax.lap_time` is the point-mass lap).

One evaluation of the fixed-point map ``x ↦ F(x, θ)`` (docs/laptime.md, "Method"):

1. The lap (:func:`~._lapsim.run_lap`) with inputs ``x`` (the aero factor and each axle's
   grip change per mesh interval) gives a speed profile, hence a trace on a fixed time grid.
2. The ride model drives that trace over every road seed (the engine's
   :func:`~hics_jax.engine.solve_batch`, fixed-step RK4 at one step chosen once, outputs
   saved every ``save_dt``).
3. At every saved instant, per seed: each axle's grip from the ride's four tyre loads (the
   contact law's, so a lifted wheel carries 0) less its grip at the quasi-steady loads the
   lap already holds, and the aero factor from the ride heights; each averaged over
   ``average_time`` and taken onto the mesh by distance. Their seed mean is ``F(x, θ)``.

Everything in ``F`` is a JAX function of ``x`` and the setup ``θ``, so the fixed point
``x* = F(x*, θ)`` is found by Anderson acceleration and differentiated by the implicit
function theorem. The per-seed lap times ``T(x*, θ)`` come from each seed's own inputs on the
converged trace, from the same ride as ``F``; their cotangent ``c`` gives
``(∂T/∂θ)ᵀ c + (∂F/∂θ)ᵀ λ`` with ``(I - ∂F/∂x)ᵀ λ = (∂T/∂x)ᵀ c``, solved by GMRES with one
reverse pass of the ride per iteration.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _stats
from .._errors import InputError
from .._precision import run_dtype
from .._setup import LapTimeParams, Setup
from ..engine import (
    BatchConfig,
    Executor,
    RoadSpec,
    SolverConfig,
    seed_indices,
    solve_batch,
    whole_step,
)
from ..inputs import LapTrace, Track, load_track
from ..models import static_wheel_loads
from ._aero import aero_factor, check_aero, heave_pitch, ride_heights
from ._axle import (
    POWER_MAX,
    LapCar,
    LapMesh,
    build_mesh,
    check_static_stability,
    run_lap,
    safe_interp,
)
from ._coupling import (
    TERMS,
    LapTimeNotConverged,
    concrete_tree,
    fixed_step_solver,
    lap_params,
)
from ._tyre import check_friction

# columns of the engine's saved outputs (engine OUTPUTS, then the four road heights)
_BOUNCE, _PITCH, _LOADS, _ROAD = 0, 2, slice(11, 15), slice(15, 19)
_LIFT_SHARE = 0.01  # a wheel below 1% of Fz0 counts as lifted (the smooth law never hits 0)




@dataclass(frozen=True)
class AxleLapConfig:
    """How a lap time is computed (everything but the setup and the seeds).

    Attributes:
        track: built-in name or track TOML path.
        road: the road spec (ISO class A by default).
        solver: the ride's integration method. A fixed-step method without ``dt`` gets its
            step once, from the setup of the call (:meth:`with_fixed_step` holds one step
            for a whole scan or optimisation, so that the lap time is smooth in the setup).
        master_seed: the study's master seed.
        tol: convergence tolerance on the lap time, s: the lap the ride on a lap's trace
            asks for differs from that lap by less than this.
        max_iterations: ride Monte Carlos allowed before giving up.
        memory: Anderson acceleration's memory (0: the damped plain iteration).
        relaxation: the share of each step's residual taken (Anderson's mixing).
        adjoint_tol: relative tolerance of the adjoint (GMRES) solve.
        adjoint_max_steps: GMRES iterations allowed (each one reverse pass of the ride).
        average_time: window of the moving average of grip and aero factor, s.
        segment_mean: feed the lap each track segment's mean grip change per axle and mean
            aero factor instead of their values per mesh interval (a fixed point of a few
            dozen effective unknowns; docs/laptime.md, "Why: the map, not the solver").
        save_dt: step of the saved ride outputs, s.
        tail: seconds of ride window beyond the base lap (a lap longer than the base lap
            by more than this is refused).
        ds, transition_length, jerk_time: the lap's mesh step, clothoid length and pedal
            time, as for :func:`~hics_jax.inputs.simulate_lap`.
        params: the sensitivities; None takes the vehicle's ``[laptime]`` table.
        mu: ``μ0`` of the axle-limited lap (None: the vehicle's ``[laptime] axle_mu``, its
            calibration, ``BS19_MU`` for the built-ins; without one, ``[lapsim] mu``, the
            point-mass lap's).
    """

    track: str = "fs-paper"
    road: RoadSpec = field(default_factory=RoadSpec)
    solver: SolverConfig = field(default_factory=SolverConfig)
    master_seed: int = 0
    tol: float = 1e-6
    max_iterations: int = 12
    memory: int = 6
    relaxation: float = 1.0
    adjoint_tol: float = 1e-6
    adjoint_max_steps: int = 40
    average_time: float = 0.1
    segment_mean: bool = False
    save_dt: float = 0.005
    tail: float = 2.0
    ds: float = 0.25
    transition_length: float = 4.0
    jerk_time: float = 0.2
    params: LapTimeParams | None = None
    mu: float | None = None
    grids: tuple | None = None

    def with_held_grids(self, setup: Setup, track: str | None = None) -> AxleLapConfig:
        """This config with every per-setup discrete size held from ``setup``: the ride's
        step (:meth:`with_fixed_step`), the lap's jerk-limiting grid, and the ride window and
        road length (sized from the base lap, which the setup's LLTD moves; a road of
        another length is another realisation). Pass it to every evaluation of a scan or an
        optimisation, so that the lap time is a smooth function of the setup."""
        cfg = self.with_fixed_step(setup)
        s = concrete_tree(setup.astype(run_dtype(None)))
        car = LapCar.from_setup(s, concrete_tree(_params(s, cfg)))  # cfg.mu: the params
        mesh = build_mesh(car, track or cfg.track, ds=cfg.ds,
                          transition_length=cfg.transition_length, jerk_time=cfg.jerk_time)
        base = _one_lap(car, mesh, jnp.ones(mesh.n_intervals), jnp.zeros((2, mesh.n_intervals)))
        grids = (mesh.n_grid, mesh.n_window, float(base.lap_time), float(jnp.max(base.v_fine)))
        return dataclasses.replace(cfg, grids=grids)

    def with_fixed_step(self, setup: Setup) -> AxleLapConfig:
        """This config with the ride's fixed step chosen once, from ``setup``'s values.

        The automatic step (``min(dt_max, safety × RK4's stability bound)``) depends on the
        setup; rounded to whole steps of the ride window it jumps as a parameter moves.
        Chosen once from a baseline and passed to every evaluation, it is held.
        """
        return dataclasses.replace(self, solver=fixed_step_solver(self.solver, setup))


def _params(setup: Setup, cfg: AxleLapConfig) -> LapTimeParams:
    p = lap_params(setup, cfg.params)
    if cfg.mu is None:
        return p
    return dataclasses.replace(p, axle_mu=np.asarray(float(cfg.mu), np.asarray(p.pdy2).dtype))


@dataclass(frozen=True)
class _Window:
    """The fixed time grid of every trace of one call, and the ride's batch config."""

    n_points: int
    dt: float
    duration: float
    road_length: float
    n_save: int
    batch: BatchConfig


def _window(cfg: AxleLapConfig, base_time: float, distance: float, v_top: float) -> _Window:
    duration = base_time + cfg.tail
    dt = 0.01
    n = math.ceil(duration / dt)
    duration = n * dt
    # the tail runs at the lap's final speed, at most the top speed: size the road for that
    road_length = distance + v_top * (duration - 0.5 * base_time) + cfg.road.margin
    n_save = math.ceil(duration / cfg.save_dt) + 1
    solver = cfg.solver
    if not solver.adaptive and solver.dt is not None:
        solver = dataclasses.replace(solver, dt=whole_step(solver.dt, duration))

    # keyed without the road spec: laps on every road class share one compile (the roads
    # are generated once per call, outside)
    batch = BatchConfig(road=RoadSpec(), solver=solver, road_length=float(road_length),
                        duration=float(duration), n_save=int(n_save))
    return _Window(n_points=n + 1, dt=dt, duration=duration, road_length=road_length,
                   n_save=int(n_save), batch=batch)


def lap_trace(lap, mesh: LapMesh, n_points: int, dt: float) -> LapTrace:
    """The lap on a fixed time grid, then its final speed held to the end (JAX, smooth in
    the lap: no mask switches at the lap's end, the held speed has no acceleration)."""
    t_u = jnp.arange(n_points, dtype=lap.t_fine.dtype) * dt
    v_u = safe_interp(t_u, lap.t_fine, lap.v_fine)  # holds the final speed beyond T
    s_u = jnp.concatenate([jnp.zeros(1, v_u.dtype),
                           jnp.cumsum(0.5 * (v_u[1:] + v_u[:-1]) * dt)])
    a_long = jnp.gradient(v_u, dt)
    s_at = safe_interp(t_u, lap.t_fine, lap.s_fine)
    kappa = safe_interp(s_at, mesh.midpoints, mesh.kappa)  # the final straight's beyond
    return LapTrace(t=t_u, s=s_u, v=v_u, a_long=a_long, a_lat=v_u * v_u * kappa,
                    dt=float(dt), name="")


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
        dgrip: each axle's grip at the ride's loads less its grip at the loads of the same
            ride on a smooth road, averaged, N, ``(B, 2, M-1)``.
        dgrip_lifted: the part of ``dgrip`` at instants with a wheel lifted.
        aero: ``C_L / C_L0`` averaged, ``(B, M-1)``.
        load_max: the largest tyre load, N, per seed.
        heave, pitch: ride-height heave (m) and pitch (rad) at the saved instants, ``(B, S)``.
        lifted_share: share of saved instants with a wheel lifted, per seed.
    """

    dgrip: Float[Array, "B 2 Mm1"]
    dgrip_lifted: Float[Array, "B 2 Mm1"]
    aero: Float[Array, "B Mm1"]
    load_max: Float[Array, " B"]
    heave: Float[Array, "B S"]
    pitch: Float[Array, "B S"]
    lifted_share: Float[Array, " B"]


def ride_on_lap(setup: Setup, params: LapTimeParams, car: LapCar, hist, trace: LapTrace,
                t_save, mesh: LapMesh, n_avg: int) -> RideOnLap:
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
    s_save = safe_interp(t_save, trace.t, trace.s)
    v_save = safe_interp(t_save, trace.t, trace.v)
    # The ride model carries the constant-C_L downforce at the static front share; move the
    # map's extra downforce (and its balance shift) onto the axles, half per wheel.
    d0 = (car.lift_rate(1.0) * v_save**2)[None, :]
    share0 = veh.aero_front_share
    share = share0 + params.aero_balance_pitch * pitch
    extra_f = d0 * (c * share - share0)
    extra_r = d0 * (c * (1.0 - share) - (1.0 - share0))
    extra = 0.5 * jnp.stack([extra_f, extra_f, extra_r, extra_r], axis=1)
    loads = jnp.maximum(loads + extra, 0.0)
    # The last seed is the smooth road: the same car on the same manoeuvre, whose grip the
    # quasi-steady lap already stands for; a seed's ride costs what its road adds to that.
    g = car.wheel_grip(loads)
    g_axle = jnp.stack([g[:, 0] + g[:, 1], g[:, 2] + g[:, 3]], axis=1)  # (B+1, 2, S)
    dgrip = g_axle[:-1] - g_axle[-1:]
    loads, c, heave, pitch = loads[:-1], c[:-1], heave[:-1], pitch[:-1]
    lifted = loads < _LIFT_SHARE * car.fz0
    any_lifted = jnp.any(lifted, axis=1)
    dgrip_lifted = jnp.where(any_lifted[:, None, :], dgrip, 0.0)
    mid = mesh.midpoints

    def onto_mesh(q):  # (..., S) → (..., M-1)
        q = _box(q, n_avg)
        flat = q.reshape(-1, q.shape[-1])
        out = jax.vmap(lambda row: safe_interp(mid, s_save, row))(flat)
        return out.reshape((*q.shape[:-1], mid.shape[0]))

    return RideOnLap(
        dgrip=onto_mesh(dgrip), dgrip_lifted=onto_mesh(dgrip_lifted), aero=onto_mesh(c),
        load_max=jnp.max(loads, axis=(1, 2)), heave=heave, pitch=pitch,
        lifted_share=jnp.mean(any_lifted, axis=1),
    )


def _segment_mean(r: RideOnLap, mesh: LapMesh) -> RideOnLap:
    """``r`` with its per-interval inputs replaced by each track segment's mean."""
    mid = mesh.midpoints
    seg = jnp.searchsorted(mesh.segment_end, mid, side="left")
    segs = jnp.arange(mesh.segment_end.shape[0], dtype=seg.dtype)
    onehot = (seg[:, None] == segs[None, :]).astype(mid.dtype)
    count = jnp.maximum(onehot.sum(0), 1.0)

    def mean(q):
        return ((q @ onehot) / count.reshape((1,) * (q.ndim - 1) + (-1,))) @ onehot.T

    return dataclasses.replace(r, dgrip=mean(r.dgrip), dgrip_lifted=mean(r.dgrip_lifted),
                               aero=mean(r.aero))


def _lap_inputs(ride: RideOnLap, off: tuple[str, ...] = ()):
    """Per-seed ``(aero, dgrip)`` with the named ride terms of :data:`TERMS` off."""
    dgrip = ride.dgrip
    if "load_variation" in off:
        dgrip = jnp.zeros_like(dgrip)
    elif "contact_loss" in off:
        dgrip = dgrip - ride.dgrip_lifted
    aero = jnp.ones_like(ride.aero) if "aero" in off else ride.aero
    return aero, dgrip


def _pack(aero, dgrip, weight):
    """The fixed point's unknowns ``(3, M-1)``: the aero factor and the axles' grip changes
    in units of the car's weight (so that all three rows are of order one)."""
    return jnp.concatenate([aero[None], dgrip / weight], axis=0)


def _unpack(x, weight):
    return x[0], x[1:] * weight


class _Problem(eqx.Module):
    """The static pieces of one call's map: mesh, roads, windows (arrays as leaves)."""

    mesh: LapMesh
    roads: Any
    t_save: Array
    batch: BatchConfig = eqx.field(static=True)
    n_points: int = eqx.field(static=True)
    dt: float = eqx.field(static=True)
    n_avg: int = eqx.field(static=True)
    segment_mean: bool = eqx.field(static=True, default=False)


def _ride(prob: _Problem, setup: Setup, params: LapTimeParams, x, car: LapCar):
    weight = jax.lax.stop_gradient(car.weight)
    lap = run_lap(car, prob.mesh, *_unpack(x, weight))
    trace = lap_trace(lap, prob.mesh, prob.n_points, prob.dt)
    out = solve_batch(setup, trace, None, None, prob.batch, roads=prob.roads)
    r = ride_on_lap(setup, params, car, out.histories, trace, prob.t_save, prob.mesh,
                    prob.n_avg)
    if prob.segment_mean:
        r = _segment_mean(r, prob.mesh)
    return r, out.status, lap.lap_time


def _fmap(x, setup: Setup, params: LapTimeParams, prob: _Problem):
    """``F(x, θ)``: the seed-mean lap inputs that the ride on the trace of ``lap(x)`` gives."""
    car = LapCar.from_setup(setup, params)
    r, status, t_x = _ride(prob, setup, params, x, car)
    aero, dg = _lap_inputs(r)
    fx = _pack(jnp.mean(aero, axis=0), jnp.mean(dg, axis=0), jax.lax.stop_gradient(car.weight))
    t_fx = run_lap(car, prob.mesh, *_unpack(fx, jax.lax.stop_gradient(car.weight))).lap_time
    return fx, (r, status, t_x, t_fx)


_fmap_jit = eqx.filter_jit(_fmap)


def _fmap_and_laps(x, diff, static, params: LapTimeParams | None, mu: float | None,
                   prob: _Problem):
    """``G(x, θ) = (F(x, θ), T(x, θ))`` from one ride: the fixed-point map and each seed's lap
    on its own inputs from the ride on the trace of ``lap(x)``. ``θ`` is the setup's array
    leaves ``diff``; the sensitivities are ``params`` if given, else the setup's own."""
    setup = eqx.combine(diff, static)
    p = lap_params(setup, params)
    if mu is not None:
        p = dataclasses.replace(p, axle_mu=jnp.asarray(mu, jnp.result_type(p.pdy2)))
    car = LapCar.from_setup(setup, p)
    r, _, _ = _ride(prob, setup, p, x, car)
    aero, dg = _lap_inputs(r)
    fx = _pack(jnp.mean(aero, axis=0), jnp.mean(dg, axis=0), jax.lax.stop_gradient(car.weight))
    return fx, _per_seed_laps(car, prob.mesh, aero, dg)


# Compiled once per structure and shape; the numbers (setup, fixed point, cotangents) are
# arguments, so every gradient of a scan or an optimisation reuses both programs.
@eqx.filter_jit
def _linearized(x, diff, static, params, mu, prob: _Problem):
    """Each seed's lap at ``(x, θ)``, and ``G``'s pullback: the ride's residuals, so that
    every adjoint product after it is one reverse pass (:func:`_pullback`)."""
    (_, laps), pullback = jax.vjp(
        lambda xx, dd: _fmap_and_laps(xx, dd, static, params, mu, prob), x, diff)
    return laps, pullback


@eqx.filter_jit
def _pullback(pullback, ct_fx, ct_laps):
    """``(∂G/∂x)ᵀ c, (∂G/∂θ)ᵀ c`` for ``c = (ct_fx, ct_laps)``: one reverse pass."""
    return pullback((ct_fx, ct_laps))


def _adjoint(pullback, x_star, ct_laps, cfg: AxleLapConfig):
    """The setup's cotangent of the per-seed laps at the fixed point ``x* = F(x*, θ)``:
    ``(∂T/∂θ)ᵀ c + (∂F/∂θ)ᵀ λ`` with ``(I − ∂F/∂x)ᵀ λ = (∂T/∂x)ᵀ c``.

    GMRES runs here, on the host (scipy), each iteration one call of the compiled reverse
    pass. A GMRES compiled around the ride (lineax's) holds that reverse pass twice, in its
    loop and for the final ``(∂F/∂θ)ᵀ λ``, which doubled the adjoint's build.
    """
    from scipy.sparse.linalg import LinearOperator, gmres

    if isinstance(ct_laps, jax.core.Tracer):
        raise InputError("lap time: the total derivative through the fixed point is taken "
                         "eagerly: jax.grad of axle_lap_time, not under jit or vmap")
    zero_fx, zero_laps = jnp.zeros_like(x_star), jnp.zeros_like(ct_laps)
    shape, dtype = x_star.shape, np.dtype(x_star.dtype)
    rhs = np.asarray(_pullback(pullback, zero_fx, ct_laps)[0], dtype).ravel()
    products = [0]

    def matvec(v):  # (I − ∂F/∂x)ᵀ λ
        products[0] += 1
        lam = jnp.asarray(np.reshape(v, shape), dtype)
        return np.asarray(v, dtype).ravel() - np.asarray(
            _pullback(pullback, lam, zero_laps)[0], dtype).ravel()

    steps = int(cfg.adjoint_max_steps)
    op = LinearOperator((rhs.size, rhs.size), matvec=matvec, dtype=dtype)
    lam, info = gmres(op, rhs, rtol=float(cfg.adjoint_tol), atol=0.0, restart=steps,
                      maxiter=1)
    if info != 0 or not np.all(np.isfinite(lam)):
        raise LapTimeNotConverged(
            f"lap time: the adjoint solve of the fixed point did not converge within "
            f"{steps} GMRES iterations (tolerance {cfg.adjoint_tol:g})")
    return _pullback(pullback, jnp.asarray(lam.reshape(shape), dtype), ct_laps)[1]


def _total(diff, static, params, mu, prob: _Problem, x_star, cfg: AxleLapConfig):
    """Each seed's lap at the fixed point as a function of the setup's array leaves
    ``diff``: its value the converged one, its derivative the implicit function theorem's
    (:func:`_adjoint`)."""

    @jax.custom_vjp
    def laps(d):
        return _linearized(x_star, d, static, params, mu, prob)[0]

    def fwd(d):
        return _linearized(x_star, d, static, params, mu, prob)

    def bwd(pullback, ct):
        return (_adjoint(pullback, x_star, ct, cfg),)

    laps.defvjp(fwd, bwd)
    return laps(diff)


def _anderson(step, x0, cfg: AxleLapConfig, t_window: float):
    """Anderson acceleration (type II, Walker and Ni, SIAM J. Numer. Anal. 49, 2011) of
    ``x ↦ F(x)`` from ``x0``, until the lap the ride asks for is within ``cfg.tol`` of the
    lap that made its trace.

    Returns:
        ``(x, fx, aux, history, residuals)`` at the converged iterate ``x``.
    """
    beta, m = float(cfg.relaxation), int(cfg.memory)
    if not 0 < beta <= 1:
        raise InputError(f"relaxation: must lie in (0, 1], got {beta!r}")
    if m < 0:
        raise InputError(f"memory: must be >= 0, got {m!r}")
    x = np.asarray(x0)
    xs, gs, history, residuals = [], [], [], []
    for it in range(1, cfg.max_iterations + 1):
        fx, aux = step(jnp.asarray(x))
        _, status, t_x, t_fx = aux
        bad = np.asarray(status) != 0
        if bad.any():
            raise LapTimeNotConverged(
                f"lap time: the ride solve failed on {int(bad.sum())} of {bad.size} seeds "
                f"(iteration {it})")
        t_x, t_fx = float(t_x), float(t_fx)
        if not (math.isfinite(t_x) and math.isfinite(t_fx)):
            raise LapTimeNotConverged(f"lap time: the lap of iteration {it} is not finite")
        if not t_x < t_window - 0.05:
            raise InputError(
                f"lap time: {t_x:.3f} s exceeds the ride window of {t_window:.2f} s (the base "
                "lap plus its tail); the setup loses more time than the tail allows")
        history.append(t_fx)
        residuals.append(abs(t_fx - t_x))
        if abs(t_fx - t_x) < cfg.tol:
            return x, fx, aux, history, residuals
        g = np.asarray(fx) - x
        xs.append(x.ravel())
        gs.append(g.ravel())
        if len(xs) > m + 1:
            xs.pop(0)
            gs.pop(0)
        x_new = x.ravel() + beta * g.ravel()
        if len(xs) > 1:
            dx = np.diff(np.stack(xs), axis=0).T  # (n, k)
            dg = np.diff(np.stack(gs), axis=0).T
            # least squares, Tikhonov-regularised so that near-parallel columns do not blow up
            lam = 1e-10 * float(np.sum(dg * dg))
            gamma = np.linalg.solve(dg.T @ dg + lam * np.eye(dg.shape[1]), dg.T @ g.ravel())
            x_new = x_new - (dx + beta * dg) @ gamma
        x = x_new.reshape(x.shape)
    steps = ", ".join(f"{t:.6f}" for t in history)
    raise LapTimeNotConverged(
        f"lap time: no fixed point within {cfg.tol:g} s after {cfg.max_iterations} "
        f"ride Monte Carlos (lap times {steps} s)")



@eqx.filter_jit
def _one_lap(car: LapCar, mesh: LapMesh, aero, dgrip):
    return run_lap(car, mesh, aero, dgrip)


@dataclass(frozen=True)
class AxleLapResult:
    """The lap time a setup buys, per seed, with its base lap and where the time goes.

    Attributes:
        setup: the setup's name.
        track: the track's name.
        seeds: the seed indices.
        lap_time_s: per-seed lap time, s, ``(n_seeds,)`` (a JAX array: differentiable with
            respect to the setup through the converged fixed point, or with the trace held
            when the call passed ``hold=``).
        base_lap_time_s: the rigid car (its quasi-steady load transfer included) on a smooth
            road, s.
        expected_lap_time_s: the lap of the seed-expected grip and downforce, s.
        breakdown_s: seconds each term costs (the expected lap less the lap with that term
            off): ``load_transfer`` (the quasi-steady transfer, part of the base lap too),
            ``load_variation`` (what the ride adds to the loads, of which ``contact_loss``
            at instants with a wheel lifted), ``aero``.
        iterations: ride Monte Carlos run to the fixed point.
        history_s: the base lap, then the lap each iteration's ride asks for.
        residuals_s: per iteration, how far the lap the ride asks for is from the lap
            whose trace it rode (the last one is below ``tol``).
        residual_s: the last of them.
        segments: per track segment, ``{"name", "end_m", "base_s", "lap_s", "loss_s"}``.
        s_m, v_base, v_lap: mesh distance and the base and expected laps' speeds there.
        lifted_share: per seed, share of the lap with a wheel lifted.
        params: the sensitivities used.
        solver_dt: the ride's fixed step, s.
        lltd_front: the front share of the steady lateral load transfer.
        trace: the converged lap trace the last ride ran on.
        x: the converged lap inputs (the fixed point).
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
    solver_dt: float | None = None
    lltd_front: float | None = None
    trace: LapTrace | None = None
    x: Any = None

    @property
    def residual_s(self) -> float:
        return float(self.residuals_s[-1]) if self.residuals_s else 0.0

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
            "residual_s": self.residual_s,
            "history_s": self.history_s,
            "residuals_s": self.residuals_s,
            "segments": self.segments,
            "lifted_share_mean": float(np.mean(self.lifted_share)),
            "lltd_front": self.lltd_front,
            "solver_dt_s": self.solver_dt,
            "params": self.params,
            "per_seed_lap_time_s": laps.tolist(),
        }


def _per_seed_laps(car, mesh, aero, dg):
    """Each seed's lap on its own inputs: one compiled lap for every seed and the base lap
    alike, so that zero sensitivities give the base lap bit for bit."""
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


def check_car(car: LapCar) -> None:
    """Refuse a power or load sensitivity outside the physical range, naming the key."""
    p = float(car.power)
    if not (math.isfinite(p) and 0 < p <= POWER_MAX):
        raise InputError(f"vehicle [lapsim] power: must lie in (0, {POWER_MAX / 1e3:g} kW], "
                         f"got {p / 1e3:g} kW")
    mu = float(car.mu)
    if not (math.isfinite(mu) and 0 < mu <= 5):
        raise InputError(f"vehicle [laptime] mu: must lie in (0, 5], got {mu:g}")


def check_axle_grip(car: LapCar, lap, mesh) -> None:
    """Refuse a tyre whose friction (hence an axle's grip) goes negative at a load this
    lap's quasi-steady car reaches, naming the key (``pdy2``)."""
    u = np.asarray(lap.raw.u)
    kap = np.abs(np.asarray(mesh.kappa))
    um = 0.5 * (u[1:] + u[:-1])
    f_lat = float(car.mass) * um * kap
    share = float(car.aero_front_share)
    down = float(car.lift_rate(1.0)) * um
    a_max = float(car.weight) / float(car.mass)  # the most |a_x| a tyre of μ ~ 1 gives
    worst = 0.0
    for axle, sh in ((0, share), (1, 1.0 - share)):
        n = float(car.axle_load[axle]) + sh * down + float(car.longitudinal_transfer) * \
            float(car.mass) * a_max * float(np.max([float(car.mu), 1.0]))
        d = np.abs(float(car.lateral_transfer[axle]) * f_lat)
        worst = max(worst, float(np.max(0.5 * n + np.minimum(d, 0.5 * n))))
    check_friction(float(car.pdy2), float(car.fz0), worst)


def axle_lap_time(
    setup: Setup,
    track: str = "fs-paper",
    seeds: int | np.ndarray = 8,
    *,
    config: AxleLapConfig | None = None,
    dtype=None,
    hold: AxleLapResult | None = None,
    _solve=None,
) -> AxleLapResult:
    """The lap time of ``setup`` on ``track`` over road seeds, ride and lap at a fixed point.

    Args:
        setup: the car (from :func:`hics_jax.load_setup`).
        track: built-in name or track TOML path (standing start).
        seeds: a count N (indices 0 … N-1) or an array of seed indices.
        config: everything else (:class:`AxleLapConfig`); its ``track`` is replaced by
            ``track``.
        dtype: the ride's dtype (float64 by default).
        hold: a previous result on the same track and seeds whose converged lap inputs and
            trace are held: no fixed point is sought, the ride runs once on that trace
            (``iterations`` 0), and ``jax.grad`` differentiates with the trace held (the
            held-trace derivative). Without it, ``jax.grad`` gives the total derivative
            through the fixed point (implicit function theorem).

    Returns:
        A :class:`AxleLapResult`; ``.lap_time_s`` has shape ``(n_seeds,)``.

    Raises:
        InputError: a bad input (a power outside (0, 1 MW], a ``pdy2`` that makes a tyre's
            friction negative at the lap's loads, an aero map with negative downforce).
        LapTimeNotConverged: no fixed point within ``config.max_iterations``, or (under
            ``jax.grad``) an adjoint solve that does not converge.

    Example:
        >>> import hics_jax
        >>> res = hics_jax.lap_time(hics_jax.load_setup("bs19-passive"), seeds=2)  # doctest: +SKIP
        >>> res.lap_time_s.shape  # doctest: +SKIP
        (2,)
    """
    cfg = dataclasses.replace(config or AxleLapConfig(), track=track)
    idx = seed_indices(seeds)
    dtype = run_dtype(dtype)
    traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(setup))
    setup_d = setup.astype(dtype).nameless()  # cfg.mu reaches the car as the params' axle_mu
    fixed = concrete_tree(setup_d) if traced else setup_d
    cfg = cfg.with_fixed_step(fixed)
    params = concrete_tree(_params(fixed, cfg))
    # what needs no ride: μ at zero load, the pitch factor's range, power
    check_friction(float(params.pdy2), 1.0, 0.0)
    check_aero(params, np.zeros(1), np.zeros(1))
    check_static_stability(fixed, setup.name)
    car = LapCar.from_setup(fixed, params)
    check_car(car)
    trk = track if isinstance(track, Track) else load_track(track)
    mesh = build_mesh(car, trk, ds=cfg.ds, transition_length=cfg.transition_length,
                      jerk_time=cfg.jerk_time)
    n_int = mesh.n_intervals
    zeros = jnp.zeros((2, n_int))
    base = _one_lap(car, mesh, jnp.ones(n_int), zeros)
    check_axle_grip(car, base, mesh)
    base_time = float(base.lap_time)
    v_top = float(jnp.max(base.v_fine))
    t_win, v_win = base_time, v_top
    if cfg.grids is not None:  # held from a baseline (with_held_grids)
        mesh = dataclasses.replace(mesh, n_grid=int(cfg.grids[0]), n_window=int(cfg.grids[1]))
        base = _one_lap(car, mesh, jnp.ones(n_int), zeros)
        base_time = float(base.lap_time)
        t_win, v_win = float(cfg.grids[2]), float(cfg.grids[3])
    win = _window(cfg, t_win, float(mesh.s[-1]), max(v_win, 1.0) * 1.5)
    n_avg = max(round(cfg.average_time / cfg.save_dt), 1)
    # the seeds' roads: one generation for every iteration of the fixed point
    road_batch = dataclasses.replace(win.batch, road=cfg.road)
    roads = Executor(road_batch, 1, dtype).roads(idx, cfg.master_seed)
    # and one smooth road, the reference of every seed's grip (ride_on_lap)
    roads = dataclasses.replace(roads, nodes=jnp.concatenate(
        [roads.nodes, jnp.zeros_like(roads.nodes[..., :1])], axis=-1))
    t_save = jnp.linspace(0.0, win.duration, win.n_save, dtype=jnp.dtype(dtype))
    prob = _Problem(mesh=mesh, roads=roads, t_save=t_save, batch=win.batch,
                    n_points=win.n_points, dt=win.dt, n_avg=n_avg,
                    segment_mean=bool(cfg.segment_mean))
    weight = float(car.weight)

    if hold is not None:
        x_star = jnp.asarray(hold.x)
        r = _ride_held_jit(prob, fixed, params, car, hold.trace)
        fx = _pack(*(jnp.mean(a, axis=0) for a in _lap_inputs(r)), weight)
        aux = (r,)
        history, residuals = [base_time, float(_one_lap(car, mesh, *_unpack(fx, weight))
                                              .lap_time)], []
    else:
        x0 = _pack(jnp.ones(n_int), zeros, weight)
        x_star, fx, aux, history, residuals = (_solve or _anderson)(
            lambda x: _fmap_jit(x, fixed, params, prob), x0, cfg, win.duration)
        history = [base_time, *history]
    r = aux[0]
    if not hold:
        check_friction(float(params.pdy2), float(car.fz0), float(jnp.max(r.load_max)))
    check_aero(params, np.asarray(r.heave), np.asarray(r.pitch))
    x_star = jnp.asarray(x_star)
    # the lap the ride on x*'s trace asks for (within tol of lap(x*))
    lap = _one_lap(car, mesh, *_unpack(fx, weight))
    expected_time = float(lap.lap_time)
    aero_e, dg_e = (jnp.mean(a, axis=0) for a in _lap_inputs(r))
    breakdown = {}
    for term in TERMS:
        if term == "load_transfer":
            rigid = LapCar.from_setup(fixed, params, transfer=False)
            t_off = float(_one_lap(rigid, mesh, aero_e, dg_e).lap_time)
        else:
            a_off, d_off = (jnp.mean(a, axis=0) for a in _lap_inputs(r, (term,)))
            t_off = float(_one_lap(car, mesh, a_off, d_off).lap_time)
        breakdown[term] = expected_time - t_off
    if traced:
        # the traced setup's lap on the fixed point: through the implicit function theorem,
        # or with the trace held
        # jitted, so that under jax.grad each is one cached program, not a fresh trace
        if hold is not None:
            params_t = _params(setup_d, cfg) if cfg.params is None else params
            car_t = LapCar.from_setup(setup_d, params_t)
            r_t = _ride_held_jit(prob, setup_d, params_t, car_t, hold.trace)
            per_seed = _per_seed_laps(car_t, mesh, *_lap_inputs(r_t))
        else:
            diff, static = eqx.partition(setup_d, eqx.is_inexact_array)
            per_seed = _total(diff, static, None if cfg.params is None else params,
                              None if cfg.mu is None else float(cfg.mu), prob, x_star, cfg)
    else:
        per_seed = _per_seed_laps(car, mesh, *_lap_inputs(r))
    trace = (hold.trace if hold is not None else
             lap_trace(_one_lap(car, mesh, *_unpack(x_star, weight)), mesh, win.n_points, win.dt))
    s_nodes = np.asarray(mesh.s)
    lltd = float(car.lateral_transfer[0] * 2 * fixed.vehicle.b1) / float(
        car.lateral_transfer[0] * 2 * fixed.vehicle.b1 + car.lateral_transfer[1] * 2
        * fixed.vehicle.b2)
    return AxleLapResult(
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
                 "aero_balance_pitch")} | {"mu": float(car.mu)},
        solver_dt=cfg.solver.dt, lltd_front=lltd, trace=trace, x=np.asarray(x_star),
    )


class _Stop(Exception):
    pass


def fixed_point_map(setup: Setup, track: str = "fs-paper", seeds: int | np.ndarray = 8, *,
                    config: AxleLapConfig | None = None, dtype=None):
    """The map ``x ↦ (F(x), aux)`` whose fixed point :func:`axle_lap_time` seeks, and its
    start ``x0`` (the base lap's inputs): for studying the fixed point (its Jacobian's
    spectrum, its smoothness; ``benchmarks/laptime_fixed_point.py jacobian``). ``aux`` is
    ``(ride, status, lap(x), lap(F(x)))``. Forward-mode derivatives of ``F`` need the
    ride's solver with ``adjoint=diffrax.ForwardMode()``."""
    got = {}

    def grab(step, x0, cfg, t_window):
        got.update(step=step, x0=x0)
        raise _Stop

    try:
        axle_lap_time(setup, track, seeds, config=config, dtype=dtype, _solve=grab)
    except _Stop:
        pass
    return got["step"], got["x0"]


def _ride_held(prob: _Problem, setup, params, car, trace: LapTrace) -> RideOnLap:
    """The ride on a held trace (the held-trace derivative: no path through the lap)."""
    trace = jax.lax.stop_gradient(trace)
    out = solve_batch(setup, trace, None, None, prob.batch, roads=prob.roads)
    r = ride_on_lap(setup, params, car, out.histories, trace, prob.t_save, prob.mesh,
                    prob.n_avg)
    return _segment_mean(r, prob.mesh) if prob.segment_mean else r


_ride_held_jit = eqx.filter_jit(_ride_held)
