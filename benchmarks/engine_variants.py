"""Copies of the engine's fixed-step batch solve with performance changes, for before/after.

Nothing here is imported by hics_jax: each variant is a copy of
``hics_jax.engine._simulate._solve_fixed_batch`` with one or more of these changes, and is
checked against the engine's own metrics (same seeds, same step) before it is timed.

- shared road (all variants): every seed of a batch is at the same distance ``s(t)`` (the
  manoeuvre is shared; only the road differs), so the cell index and the Hermite basis are
  computed once per stage instead of once per seed, and the four nodes are read with one
  ``dynamic_slice`` of a node-major ``(N + 1, 4, B)`` table (heights, slopes·dx; one extra
  periodic node so the slice never wraps) instead of eight per-seed gathers.
- ``layout="soa"``: the batch is the *last* axis of every state (``x`` is ``(14, B)``, the
  integrals ``(2, 15, B)``), so every elementwise op runs on contiguous rows of B seeds and
  the small matrix products are ``(7, 7) @ (7, B)``; ``"aos"`` is the engine's ``(B, 14)``.
- ``solver="rk4u"``: classic RK4 as a plain diffrax ``AbstractSolver`` with the four stages
  written out (no stage scan, no ``(4, B, …)`` stage buffer and tableau dot); ``"rk4"`` is the
  engine's ``AbstractERK`` tableau.
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
from equinox.internal import ω

from hics_jax.engine import METRICS, OUTPUTS
from hics_jax.engine import _simulate as S
from hics_jax.engine._solver import _RK4
from hics_jax.inputs import trace_eval
from hics_jax.models import build_model, element_forces, generalized_loads


class RK4Unrolled(diffrax.AbstractSolver):
    """Classic RK4, four explicit stages (same formula as the engine's ``_RK4`` tableau)."""

    term_structure: ClassVar = diffrax.AbstractTerm
    # Same dense output as the engine's ``_RK4`` tableau: cubic Hermite from the first and
    # the last stage (``from_k`` reads ``k[0]`` and ``k[-1]``), so SaveAt(ts=...) still works.
    interpolation_cls: ClassVar = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        return 4

    def init(self, terms, t0, t1, y0, args):
        return None

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        h = t1 - t0
        half = 0.5 * h
        f = lambda t, y: terms.vf(t, y, args)  # noqa: E731
        k1 = f(t0, y0)
        k2 = f(t0 + half, (y0**ω + half * k1**ω).ω)
        k3 = f(t0 + half, (y0**ω + half * k2**ω).ω)
        k4 = f(t1, (y0**ω + h * k3**ω).ω)
        y1 = (y0**ω + (h / 6.0) * (k1**ω + 2.0 * (k2**ω + k3**ω) + k4**ω)).ω
        k = jax.tree_util.tree_map(lambda a, b: jnp.stack([h * a, h * b]), k1, k4)
        return y1, None, dict(y0=y0, y1=y1, k=k), None, diffrax.RESULTS.successful

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)


def _road_table(roads):
    """(B, 2, N) heights and slopes -> node-major (N + 1, 4, B): h_L, h_R, dx·s_L, dx·s_R."""
    tab = jnp.concatenate([roads.heights, roads.slopes * roads.dx], axis=1)  # (B, 4, N)
    tab = jnp.concatenate([tab, tab[..., :1]], axis=-1)  # periodic extra node
    return jnp.transpose(tab, (2, 1, 0))


def _shared_road(tab, dx, n_points, s):
    """Height and slope (2, B) of both tracks at the shared distance s (cubic Hermite)."""
    u = s / dx
    cell = jnp.floor(u)
    tau = u - cell
    i0 = jnp.mod(cell.astype(jnp.int32), n_points)
    blk = jax.lax.dynamic_slice_in_dim(tab, i0, 2, axis=0)  # (2, 4, B)
    h0, m0 = blk[0, :2], blk[0, 2:]
    h1, m1 = blk[1, :2], blk[1, 2:]
    t2 = tau * tau
    t3 = t2 * tau
    height = ((2.0 * t3 - 3.0 * t2 + 1.0) * h0 + (t3 - 2.0 * t2 + tau) * m0
              + (3.0 * t2 - 2.0 * t3) * h1 + (t3 - t2) * m1)
    dh = ((6.0 * t2 - 6.0 * tau) * (h0 - h1) + (3.0 * t2 - 4.0 * tau + 1.0) * m0
          + (3.0 * t2 - 2.0 * tau) * m1)
    return height, dh / dx


def solve_fixed_batch_variant(setup, man, seed_idx, master_seed, st, *, layout="soa",
                              solver="rk4u"):
    """A copy of ``_solve_fixed_batch`` (fixed step, batch in state) with the options above.

    Returns (metrics dict of (B,) arrays, num_steps).
    """
    dtype = man.v.dtype
    roads = jax.vmap(lambda i: S._make_road(i, master_seed, st, dtype))(seed_idx)
    model = build_model(setup)
    vehicle = setup.vehicle
    x0, ref = jax.vmap(lambda r: S._initial(model, vehicle, man, r))(roads)
    n_out = len(OUTPUTS)
    wb = vehicle.wheelbase
    dxr, n_points = roads.dx, roads.heights.shape[-1]
    tab = _road_table(roads)
    pd = model.P @ model.D
    minv = 1.0 / model.mass

    def excitation(t):
        smp = trace_eval(man, t)
        hf, sf = _shared_road(tab, dxr, n_points, smp.s + wb)
        hr, sr = _shared_road(tab, dxr, n_points, smp.s)
        loads = generalized_loads(vehicle, smp.v, smp.a_lat, smp.a_long)
        return jnp.concatenate([hf, hr]), smp.v * jnp.concatenate([sf, sr]), loads

    if layout == "soa":
        def field(t, state, args):
            _, ref_ = args
            x, _ = state
            q, qd = x[:7], x[7:]
            y, yr, loads = excitation(t)
            fd = pd.T @ element_forces(model, pd @ qd)
            tl = model.k_tyre[:, None] * (y - q[3:]) + model.c_tyre[:, None] * (yr - qd[3:])
            force = loads[:, None] - model.K @ q - fd
            force = force.at[3:].add(model.k_tyre[:, None] * y
                                     + model.c_tyre[:, None] * (yr - qd[3:]))
            dev = jnp.concatenate([q[:3], q[3:] - y, q[3:], tl]) - ref_
            return jnp.concatenate([qd, force * minv[:, None]]), jnp.stack([dev, dev * dev])

        state0 = (x0.T, jnp.zeros((2, n_out, x0.shape[0]), dtype))
        args = (tab, ref.T)
    else:
        def one(x, y, yr, loads, r):
            q, qd = x[:7], x[7:]
            qdd = S.acceleration(model, q, qd, y, yr, loads)
            dev = S.outputs(model, q, qd, y, yr) - r
            return jnp.concatenate([qd, qdd]), jnp.stack([dev, dev * dev])

        def field(t, state, args):
            _, ref_ = args
            y, yr, loads = excitation(t)  # (4, B)
            return jax.vmap(one, in_axes=(0, 1, 1, None, 0))(state[0], y, yr, loads, ref_)

        state0 = (x0, jnp.zeros((x0.shape[0], 2, n_out), dtype))
        args = (tab, ref)

    cfg = st.solver
    dt = S.stable_step(model, cfg) if cfg.dt is None else jnp.asarray(cfg.dt, dtype)
    slv = RK4Unrolled() if solver == "rk4u" else _RK4()
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field), slv, t0=jnp.zeros((), dtype), t1=jnp.asarray(st.duration, dtype),
        dt0=dt, y0=state0, args=args, saveat=diffrax.SaveAt(t1=True),
        stepsize_controller=diffrax.ConstantStepSize(), max_steps=cfg.max_steps(st.duration),
        throw=False,
    )
    acc = sol.ys[1][-1]
    if layout == "soa":
        acc = jnp.transpose(acc, (2, 0, 1))
    metrics = jax.vmap(lambda a, r: S.finalize(a, r, st.duration))(acc, ref)
    return metrics, sol.stats["num_steps"]


def variant_fn(setup_name: str, duration: float, devices: int = 1, **opts):
    """fn(idx) -> (B, 30) metrics (METRICS order) of one variant, jitted, on 1 or n devices.

    With ``devices > 1`` the seeds are sharded with ``shard_map`` exactly as the engine does.
    """
    from jax.sharding import Mesh, PartitionSpec

    import hics_jax as h

    setup_c, man = S.prepare(h.load_setup(setup_name), h.ConstantSpeed(duration=duration))
    from _problem import static_config

    st = static_config(setup_c, man)

    def per_device(setup_c, man, idx):
        m, _ = solve_fixed_batch_variant(setup_c, man, idx, jnp.asarray(0), st, **opts)
        return jnp.stack([m[k] for k in METRICS], axis=-1)

    if devices > 1:
        mesh = Mesh(np.asarray(jax.local_devices()[:devices]), ("seeds",))
        per_device = jax.shard_map(per_device, mesh=mesh,
                                   in_specs=(PartitionSpec(), PartitionSpec(),
                                             PartitionSpec("seeds")),
                                   out_specs=PartitionSpec("seeds"), check_vma=False)
    fn = jax.jit(per_device)

    def call(idx):
        idx = np.asarray(idx)
        pad = (-len(idx)) % devices
        full = np.concatenate([idx, np.full(pad, idx[0])]) if pad else idx
        return fn(setup_c, man, jnp.asarray(full))[: len(idx)]

    return call
