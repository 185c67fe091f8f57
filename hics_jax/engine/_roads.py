"""The roads of a batch of seeds, generated once a chunk and shared by the setups on them."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Int

from .._precision import run_dtype
from ..inputs import (
    Road,
    RoadBatch,
    compose_road,
    iso8608_road,
    pad_road,
    road_batch,
)
from ._shapes import bucket
from ._spec import BatchConfig


def make_road(seed_index, master_seed, st: BatchConfig, dtype):
    if st.road.profile is not None or st.road.events or st.road.iso_class is None:
        return compose_road(st.road, seed_index, master_seed, st.road_length, dtype)
    # Draw the phases at the default precision whatever the run's dtype, so a float32 run
    # drives over the same road as a float64 one (random bits depend on the dtype drawn).
    road = iso8608_road(
        seed_index,
        length=st.road_length,
        iso_class=st.road.iso_class,
        dx=st.road.dx,
        master_seed=master_seed,
        band=st.road.band,
        level=st.road.level,
        track_width=st.road.track_width,
        amplitudes=st.road.amplitudes,
    )
    return jax.tree_util.tree_map(lambda a: a.astype(dtype), road)


def make_roads(
    seed_indices: Int[Array, " B"], master_seed: Int[Array, ""], config: BatchConfig, dtype=None
) -> Road | RoadBatch:
    """The roads of a batch of seeds, in the layout :func:`solve_batch` takes as ``roads``.

    A pure function of the seeds and the road part of ``config`` (the spec and the road
    length), not of the setup: generate once, then solve every setup that drives the same
    seeds over the same batch. A fixed-step method gets the node-major :class:`RoadBatch`
    (every seed read at one ``s``), an adaptive one the vmapped :class:`Road` (seed first).

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.engine import BatchConfig, make_roads
        >>> cfg = BatchConfig.for_trace(hics_jax.ConstantSpeed(duration=1.0).trace())
        >>> # 35 m: 720 nodes, padded to the next power of two (engine/_shapes.py)
        >>> make_roads(jnp.arange(3), jnp.asarray(0), cfg).nodes.shape
        (1025, 4, 3)
    """
    dtype = run_dtype(dtype)
    n = seed_indices.shape[0]

    def at_once(idx):
        roads = jax.vmap(lambda i: make_road(i, master_seed, config, dtype))(idx)
        # padded to the ladder's size, so that roads of nearby lengths (another speed or
        # duration) share one compiled solve: it never reads past a road's own end
        n_nodes = bucket(roads.n_points)
        return pad_road(roads, n_nodes) if config.solver.adaptive else road_batch(roads, n_nodes)

    if config.solver.adaptive:
        return at_once(seed_indices)
    one = jax.eval_shape(lambda: at_once(seed_indices[:1]))
    if road_group(n, one.nodes.size * dtype.itemsize) == n:
        return at_once(seed_indices)
    # Many seeds: generated a group at a time into one table (see make_roads_into), so that
    # the temporaries are a group's, not the whole batch's.
    table = RoadBatch(jnp.zeros((*one.nodes.shape[:-1], n), one.nodes.dtype), one.dx, one.s0)
    return make_roads_into(table, seed_indices, master_seed, config, dtype)


# The road table of one group of seeds, generated at a time: the generator's temporaries
# are about three times the table at the generator's precision (the paper's 610 m road in
# float64: 0.4 MB of nodes and 1 MB of temporaries a seed, so groups of 16), and so stay
# below glibc's 32 MB mmap threshold and are reused from the heap, instead of arriving as
# fresh pages, each faulted in and zeroed by the kernel, at every chunk.
ROAD_GROUP_BYTES = 8 * 2**20


def road_group(n: int, bytes_per_seed: int) -> int:
    """Seeds per group for ``n`` roads of ``bytes_per_seed`` of table each: all ``n`` where
    they fit in :data:`ROAD_GROUP_BYTES`, else the largest divisor of ``n`` that does."""
    cap = max(1, ROAD_GROUP_BYTES // max(int(bytes_per_seed), 1))
    if n <= cap:
        return n
    return next(d for d in range(cap, 0, -1) if n % d == 0)


def make_roads_into(
    table: RoadBatch, seed_indices: Int[Array, " B"], master_seed: Int[Array, ""],
    config: BatchConfig, dtype=None,
) -> RoadBatch:
    """:func:`make_roads`'s :class:`RoadBatch` for a fixed-step method, written into ``table``.

    The same numbers, generated a group of seeds at a time (:data:`ROAD_GROUP_BYTES` of
    table a group) into ``table``'s nodes, whatever values they held before (only the shape
    counts). Under ``jax.jit(..., donate_argnums=0)`` the new roads
    take the old table's memory: the driver hands each chunk the last chunk's table, so a
    run of many chunks neither allocates a table nor faults in fresh pages per chunk (about
    half the road time of a chunk on a CPU, bitwise the same roads).

    Example:
        >>> import jax, jax.numpy as jnp, hics_jax
        >>> from hics_jax.engine import BatchConfig, make_roads, make_roads_into
        >>> cfg = BatchConfig.for_trace(hics_jax.ConstantSpeed(duration=1.0).trace())
        >>> ms = jnp.asarray(0)
        >>> write = jax.jit(make_roads_into, donate_argnums=0, static_argnums=3)
        >>> table = make_roads(jnp.arange(8), ms, cfg)
        >>> table = write(table, jnp.arange(8, 16), ms, cfg)  # seeds 8-15, in seeds 0-7's memory
        >>> bool(jnp.all(table.nodes == make_roads(jnp.arange(8, 16), ms, cfg).nodes))
        True
    """
    n = seed_indices.shape[0]
    dtype = run_dtype(dtype)  # the generator's precision; the table stores float32
    g = road_group(n, table.nodes.size // n * dtype.itemsize)

    def group(k, nodes):
        part = make_roads(jax.lax.dynamic_slice_in_dim(seed_indices, k * g, g), master_seed,
                          config, dtype)
        return jax.lax.dynamic_update_slice_in_dim(nodes, part.nodes, k * g, axis=2)

    nodes = jax.lax.fori_loop(0, n // g, group, table.nodes)
    return RoadBatch(nodes, table.dx, table.s0)
