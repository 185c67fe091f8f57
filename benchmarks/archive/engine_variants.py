"""Before/after ladder of the engine's fixed-step batch solve, one change per rung.

Nothing here is imported by hics_jax. ``hics_jax.engine._simulate._solve_fixed_batch`` is the
*after*; the rungs below rebuild the solve it replaced and then add its three changes one at
a time, reusing the engine's own functions (``_make_road``, ``_initial``, ``_vector_field``,
``_excitation``, ``stable_step``, ``finalize``) wherever the rung allows:

1. ``"before"``: the old engine (``git show ec65e42:hics_jax/engine/_simulate.py``): per-seed
   :class:`~hics_jax.inputs.Road` read with ``road_eval`` (eight gathers per seed and stage
   from ``(B, 2, N)`` arrays), the per-seed vector field ``jax.vmap``-ed over a ``(B, 14)``
   state (``"aos"``), and RK4 as a diffrax ``AbstractERK`` Butcher tableau
   (:class:`RK4Tableau`, a copy of the old ``_RK4``: stage scan, ``(4, *state)`` stage
   buffer). Its metrics are the old engine's, to the last bit.
2. ``"+shared road"``: every seed of a batch is at the same ``s(t)`` (the manoeuvre is
   shared, only the road differs), so the roads are one node-major
   :class:`~hics_jax.inputs.RoadBatch` (``(N + 1, 4, B)``) read with one ``dynamic_slice`` per
   axle, and the cell and Hermite basis are computed once per stage. Still ``(B, 14)``, still
   the tableau.
3. ``"+batch-last"``: the batch is the *last* axis of every state (``x`` is ``(14, B)``, the
   integrals ``(2, 15, B)``): the engine's ``_vector_field`` called on the whole batch, so the
   products are ``(7, 7) @ (7, B)`` and the elementwise ops run over rows of B seeds. Still
   the tableau.
4. ``"+unrolled RK4 (engine)"``: the engine itself (its ``_solve_fixed_batch``, whose RK4 is
   the four stages written out, ``hics_jax.engine._solver._RK4``). :data:`CHECK` runs the
   same combination through this module's own solve, to show that rung 3 plus the unrolled
   RK4 *is* the engine.

Every rung is checked against the engine's metrics (same seeds, same step) before it is
timed (benchmarks/archive/throughput.py); the only differences are floating-point reassociation.
"""

from __future__ import annotations

import sys
from pathlib import Path

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

# archived: _problem.py (the maintained peers) is one folder up
sys.path[:0] = [str(Path(__file__).resolve().parent), str(Path(__file__).resolve().parents[1])]
from _problem import METRICS  # noqa: E402

from hics_jax.engine import OUTPUTS, finalize  # noqa: E402
from hics_jax.engine import _simulate as S  # noqa: E402
from hics_jax.engine._solver import _RK4  # noqa: E402
from hics_jax.inputs import RoadBatch, road_batch, stored_road  # noqa: E402
from hics_jax.models import build_model  # noqa: E402

ENGINE = "+unrolled RK4 (engine)"
RUNGS: dict[str, dict | None] = {
    "before": dict(road="per_seed", layout="aos", solver="tableau"),
    "+shared road": dict(road="shared", layout="aos", solver="tableau"),
    "+batch-last": dict(road="shared", layout="soa", solver="tableau"),
    ENGINE: None,  # hics_jax.engine._simulate._solve_fixed_batch itself
}
# Rung 3 + the unrolled RK4 through this module's solve: must equal the engine.
CHECK = {"soa+unrolled (check)": dict(road="shared", layout="soa", solver="unrolled")}


class RK4Tableau(diffrax.AbstractERK):
    """The old engine's RK4: classic RK4 as an explicit Butcher tableau (diffrax's generic ERK).

    A copy of ``_RK4`` before the engine unrolled it; same tableau, same dense output (cubic
    Hermite from the first and last stage).
    """

    tableau = diffrax.ButcherTableau(
        c=np.array([0.5, 0.5, 1.0]),
        b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
        b_error=np.array([0.0, 0.0, 0.0, 0.0]),
        a_lower=(
            np.array([0.5]),
            np.array([0.0, 0.5]),
            np.array([0.0, 0.0, 1.0]),
        ),
    )
    interpolation_cls = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        return 4


SOLVERS = {"tableau": RK4Tableau, "unrolled": _RK4}


def _field(t, state, args):
    """The engine's ``_vector_field`` on the two integrated parts only (14 states, metric
    integrals): the rungs race the RMS/std integrals, without the engine's per-step contact
    tracking (a third state part whose rate is zero)."""
    x, a = state
    no_track = jnp.zeros((1, *x.shape[1:]), x.dtype)
    dx, da, _ = S._vector_field(t, (x, a, no_track), args)
    return dx, da


def _aos_field(t, state, args):
    """The old engine's field: the per-seed ``_vector_field`` vmapped over a ``(B, 14)`` state.

    ``roads`` is either per-seed :class:`Road` s (batch axis 0 of every leaf: ``road_eval``
    per seed) or one :class:`RoadBatch` (batch axis 2 of ``nodes``: the lookup index is the
    same for all seeds, so the vmapped ``dynamic_slice`` stays one slice of all seeds).
    """
    model, vehicle, man, roads, ref = args
    axis = 2 if isinstance(roads, RoadBatch) else 0
    road_axes = jax.tree_util.tree_map(lambda _: axis, roads)

    def one(x, a, road, r):
        return _field(t, (x, a), (model, vehicle, man, road, r))

    return jax.vmap(one, in_axes=(0, 0, road_axes, 0))(state[0], state[1], roads, ref)


def solve_fixed_batch_variant(setup, man, seed_idx, master_seed, st, *, road="per_seed",
                              layout="aos", solver="tableau"):
    """``_solve_fixed_batch`` with the rung's road table, state layout and RK4.

    ``road="per_seed", layout="aos", solver="tableau"`` is the old engine's solve, line for
    line (``"soa"`` needs the shared road). Returns ``(metrics, status, num_steps)`` as the
    engine does (metrics: dict of ``(B,)`` arrays).
    """
    if (road, layout) == ("per_seed", "soa"):
        raise ValueError("the batch-last layout reads the roads as one RoadBatch (shared)")
    dtype = man.v.dtype
    # as the engine's table holds them (float32 nodes), so every rung drives the same road
    roads = jax.vmap(lambda i: stored_road(S._make_road(i, master_seed, st, dtype)))(seed_idx)
    model = build_model(setup)
    vehicle = setup.vehicle
    x0, ref = jax.vmap(lambda r: S._initial(model, vehicle, man, r))(roads)
    n_out = len(OUTPUTS)
    table = road_batch(roads) if road == "shared" else roads
    if layout == "soa":  # the engine's field, on the whole batch
        field = _field
        state0 = (x0.T, jnp.zeros((2, n_out, x0.shape[0]), dtype))
        args = (model, vehicle, man, table, ref.T)
    else:
        field = _aos_field
        state0 = (x0, jnp.zeros((x0.shape[0], 2, n_out), dtype))
        args = (model, vehicle, man, table, ref)

    cfg = st.solver
    if cfg.dt is None:
        dt = S.stable_step(model, cfg)
        too_stiff = dt < cfg.dt_min
        dt = jnp.maximum(dt, jnp.asarray(cfg.dt_min, dt.dtype))
    else:
        dt = jnp.asarray(cfg.dt, dtype)
        too_stiff = dt > S.stability_bound(model, cfg)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field), SOLVERS[solver](), t0=jnp.zeros((), dtype),
        t1=jnp.asarray(st.duration, dtype), dt0=dt, y0=state0, args=args,
        saveat=diffrax.SaveAt(subs=[diffrax.SubSaveAt(t1=True)]),
        stepsize_controller=cfg.step_controller(), max_steps=cfg.max_steps(st.duration),
        throw=False,
    )
    ok = (sol.result == diffrax.RESULTS.successful) & ~too_stiff
    solved = jnp.broadcast_to(ok, seed_idx.shape)
    acc = sol.ys[0][1][-1]
    if layout == "soa":
        acc = jnp.transpose(acc, (2, 0, 1))  # (B, 2, 15)
    metrics = jax.vmap(lambda a, r: finalize(a, r, st.duration))(acc, ref)
    finite = jnp.all(jnp.stack([jnp.isfinite(m) for m in metrics.values()]), axis=0)
    status = jnp.where(solved, jnp.where(finite, S.STATUS_OK, S.STATUS_NONFINITE),
                       S.STATUS_SOLVER_FAILED).astype(jnp.int32)
    return metrics, status, jnp.broadcast_to(sol.stats["num_steps"], seed_idx.shape)


def rung_options(rung: str) -> dict | None:
    """The ``solve_fixed_batch_variant`` options of a rung (None: the engine)."""
    if rung in RUNGS:
        return RUNGS[rung]
    if rung in CHECK:
        return CHECK[rung]
    raise KeyError(f"unknown rung {rung!r}: {[*RUNGS, *CHECK]}")


def variant_fn(setup_name: str, duration: float, devices: int = 1, rung: str | None = None,
               **opts):
    """fn(idx) -> (B, 30) metrics (METRICS order) of one rung, jitted, on 1 or n devices.

    Give a ``rung`` name (:data:`RUNGS`, :data:`CHECK`) or ``road``/``layout``/``solver``
    options. The engine rung calls the engine's ``_solve_fixed_batch`` under the same
    harness, so all rungs are timed alike (no ``simulate`` bookkeeping in any of them).
    With ``devices > 1`` the seeds are sharded with ``shard_map`` exactly as the engine does.
    """
    from _problem import bench_setup, static_config
    from jax.sharding import Mesh, PartitionSpec

    import hics_jax as h

    if rung is not None:
        if opts:
            raise TypeError("give a rung or options, not both")
        opts = rung_options(rung)
    setup_c, man = S.prepare(bench_setup(setup_name), h.ConstantSpeed(duration=duration))
    st = static_config(setup_c, man)

    def per_device(setup_c, man, idx):
        ms = jnp.asarray(0)
        if opts is None:
            m = S._solve_fixed_batch(setup_c, man, S.make_roads(idx, ms, st), st)[0]
        else:
            m = solve_fixed_batch_variant(setup_c, man, idx, ms, st, **opts)[0]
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
