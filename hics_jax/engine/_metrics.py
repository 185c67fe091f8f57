"""Per-seed metrics accumulated during the solve (docs/conventions.md), never from stored histories.

Each output ``o(t)`` adds two integrals to the ODE state: ``∫ (o - o_ref) dt`` and
``∫ (o - o_ref)² dt``, with ``o_ref`` its value at the initial equilibrium (which keeps the
cancellation in ``std² = E[o²] - E[o]²`` small). At the end

    rms = sqrt(E[(o - r)²] + 2 r E[o - r] + r²),   std = sqrt(E[(o - r)²] - E[o - r]²),

with ``E[.] = (1/T) ∫ . dt``: the continuous-time RMS over the run and the RMS about its mean.

Contact and travel metrics (:data:`CONTACT_METRICS`, every run, whatever the contact law) are
not integrals: a running minimum or maximum has no derivative to integrate. The solver keeps
them instead, at the end of every accepted step (engine/_simulate.py wraps the method so that
each step updates them from its end state), together with the time each wheel spends lifted
and on its bump stop, counted step by step from the two end values with the crossing
interpolated (:func:`lifted_time`):

- ``contact_loss_<i>``: fraction of the run with wheel i lifted, ``k_t (y - x) < -F0``;
- ``tyre_load_<i>_min``: the smallest total tyre load ``F0 + dynamic``, N (negative only
  on a linear tyre);
- ``travel_<i>_max``: the largest suspension compression from the static ride height at
  rest, m;
- ``bump_stop_<i>``: fraction of the run with wheel i on its bump stop (0 without stops).

The extrema are exact on the step grid (a peak between two step ends is missed by at most
the step's curvature, ``O(dt²)``); the times are exact for margins linear over a step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..models import WHEELS, CarModel, total_tyre_loads, tyre_loads, tyre_loads_linear

OUTPUTS: tuple[str, ...] = (
    "bounce",
    "roll",
    "pitch",
    *(f"wheel_road_{w}" for w in WHEELS),
    *(f"wheel_abs_{w}" for w in WHEELS),
    *(f"tyre_load_{w}" for w in WHEELS),
)
CONTACT_METRICS: tuple[str, ...] = (
    *(f"contact_loss_{w}" for w in WHEELS),
    *(f"tyre_load_{w}_min" for w in WHEELS),
    *(f"travel_{w}_max" for w in WHEELS),
    *(f"bump_stop_{w}" for w in WHEELS),
)
METRICS: tuple[str, ...] = (
    *(f"{o}_{k}" for o in OUTPUTS for k in ("rms", "std")),
    *CONTACT_METRICS,
)
UNITS: dict[str, str] = {
    "bounce": "m",
    "roll": "rad",
    "pitch": "rad",
    **{f"wheel_road_{w}": "m" for w in WHEELS},
    **{f"wheel_abs_{w}": "m" for w in WHEELS},
    **{f"tyre_load_{w}": "N" for w in WHEELS},
    # the contact metrics, keyed as every reader finds a unit: the name less its last part
    "contact_loss": "1",
    **{f"travel_{w}": "m" for w in WHEELS},
    "bump_stop": "1",
}


def outputs(
    model: CarModel,
    q: Float[Array, "7 ..."],
    qd: Float[Array, "7 ..."],
    road: Float[Array, "4 ..."],
    road_rate: Float[Array, "4 ..."],
) -> Float[Array, "15 ..."]:
    """The 15 outputs in :data:`OUTPUTS` order: body motions, wheel-road, wheel, tyre load.

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.engine import OUTPUTS, outputs
        >>> from hics_jax.models import build_model
        >>> model = build_model(hics_jax.load_setup("bs19-passive"))
        >>> q = jnp.zeros(7).at[0].set(0.01).at[3:].set(0.002)  # body up 10 mm, wheels 2 mm
        >>> o = dict(zip(OUTPUTS, [float(x) for x in outputs(model, q, jnp.zeros(7), jnp.zeros(4),
        ...                                                   jnp.zeros(4))]))
        >>> o["bounce"], o["wheel_road_FL"], o["tyre_load_FL"] < 0  # wheel off its static load
        (0.01, 0.002, True)
    """
    return jnp.concatenate(
        [q[:3], q[3:] - road, q[3:], tyre_loads(model, q, qd, road, road_rate)]
    )


def output_matrices(
    model: CarModel,
) -> tuple[Float[Array, "15 14"], Float[Array, "15 4"], Float[Array, "15 4"]]:
    """The outputs linearised at rest, ``o = C_o x + D_y y + D_v y'`` with ``x = [q, q']``.

    Taken by differentiating :func:`outputs` itself, so the layout of the outputs is written
    once; the maps are exact wherever the outputs are linear (the bilateral tyre).

    Example:
        >>> import hics_jax
        >>> from hics_jax.engine import output_matrices
        >>> from hics_jax.models import build_model
        >>> c_o, d_y, d_v = output_matrices(build_model(hics_jax.load_setup("bs19-passive")))
        >>> float(c_o[3, 3]), float(d_y[3, 0])  # wheel_road_FL = x_FL - y_FL
        (1.0, -1.0)
    """
    dt = model.K.dtype
    z7, z4 = jnp.zeros(7, dt), jnp.zeros(4, dt)
    j_q, j_qd, j_y, j_v = jax.jacfwd(outputs, argnums=(1, 2, 3, 4))(model, z7, z7, z4, z4)
    return jnp.concatenate([j_q, j_qd], axis=1), j_y, j_v


def finalize(
    acc: Float[Array, "2 15"], ref: Float[Array, "15"], duration: Float[ArrayLike, ""]
) -> dict[str, Array]:
    """Turn the two integrals per output into ``*_rms`` and ``*_std`` metrics.

    Example:
        >>> import jax.numpy as jnp
        >>> from hics_jax.engine import finalize
        >>> T = 2.0  # a signal that is 0.1 for the first second, 0.3 for the next; reference 0.1
        >>> ref = jnp.full(15, 0.1)
        >>> acc = jnp.stack([jnp.full(15, 0.2), jnp.full(15, 0.04)])  # ∫(o-r) dt, ∫(o-r)² dt
        >>> m = finalize(acc, ref, T)
        >>> round(float(m["bounce_rms"]), 12), round(float(m["bounce_std"]), 12)  # sqrt(0.05), 0.1
        (0.22360679775, 0.1)
    """
    mean_dev = acc[0] / duration
    msq_dev = acc[1] / duration
    rms = jnp.sqrt(jnp.maximum(msq_dev + 2.0 * ref * mean_dev + ref * ref, 0.0))
    std = jnp.sqrt(jnp.maximum(msq_dev - mean_dev * mean_dev, 0.0))
    out = {}
    for i, name in enumerate(OUTPUTS):
        out[f"{name}_rms"] = rms[..., i] if rms.ndim > 1 else rms[i]
        out[f"{name}_std"] = std[..., i] if std.ndim > 1 else std[i]
    return out


def lifted_time(
    margin0: Float[Array, "..."], margin1: Float[Array, "..."], dt: Float[Array, ""] | float
) -> Float[Array, "..."]:
    """Time a wheel spends lifted within one step, from its contact margin at the step ends.

    The margin is ``F0 + k_t (y - x)`` (the wheel is lifted while it is negative). Within a
    step it is taken as linear between its two end values, so a step wholly lifted counts
    ``dt``, one wholly in contact 0, and one that crosses counts the lifted share of ``dt``
    up to the interpolated crossing: exact for a margin linear over the step, and
    second-order accurate in ``dt`` otherwise (the indicator's own RK4 quadrature would
    misplace each crossing by up to ``dt / 2``).

    Example:
        >>> import jax.numpy as jnp
        >>> from hics_jax.engine import lifted_time
        >>> m0, m1 = jnp.array([-1.0, 1.0, -1.0, 3.0]), jnp.array([-2.0, 2.0, 3.0, -1.0])
        >>> [float(x) for x in lifted_time(m0, m1, 0.01)]  # lifted, in contact, lands, lifts off
        [0.01, 0.0, 0.0025, 0.0025]
    """
    m0, m1 = margin0, margin1
    neg = jnp.maximum(-m0, 0.0) + jnp.maximum(-m1, 0.0)
    span = jnp.abs(m0) + jnp.abs(m1)
    both = (m0 < 0) & (m1 < 0)
    share = jnp.where(both, 1.0, neg / jnp.where(span > 0, span, 1.0))
    return dt * share


N_TRACK = 24  # rows of the per-step tracking state, see :func:`track_start`


def contact_observation(
    model: CarModel,
    q: Float[Array, "7 ..."],
    qd: Float[Array, "7 ..."],
    road: Float[Array, "4 ..."],
    road_rate: Float[Array, "4 ..."],
) -> Float[Array, "16 ..."]:
    """What the contact metrics watch at one instant, rows of 4 (FL FR RL RR):

    total tyre load, suspension compression ``d``, lift margin ``F0 + k_t (y - x)`` (< 0:
    lifted) and bump-stop margin ``gap - d`` (< 0: on the stop; 1 without stops).

    Example:
        >>> import jax.numpy as jnp, hics_jax
        >>> from hics_jax.engine import contact_observation
        >>> from hics_jax.models import build_model
        >>> model = build_model(hics_jax.load_setup("bs19-passive-linear"))  # linear tyres
        >>> q = jnp.zeros(7).at[3].set(0.01)  # FL wheel 10 mm up, road flat
        >>> o = contact_observation(model, q, jnp.zeros(7), jnp.zeros(4), jnp.zeros(4))
        >>> round(float(o[0]), 1), float(o[4]), round(float(o[8]), 1), float(o[12])
        (-215.3, 0.01, -215.3, 1.0)
    """
    d = model.D @ q
    lift = model.static_load.reshape((4,) + (1,) * (q.ndim - 1)) + tyre_loads_linear(
        model, q, jnp.zeros_like(qd), road, jnp.zeros_like(road_rate)
    )
    if model.stops is None:
        bump = jnp.ones_like(d)  # never on a stop
    else:
        gap = model.stops.per_wheel()[0].astype(d.dtype)
        bump = gap.reshape((4,) + (1,) * (d.ndim - 1)) - d
    return jnp.concatenate([total_tyre_loads(model, q, qd, road, road_rate), d, lift, bump])


def track_start(obs: Float[Array, "16 ..."]) -> Float[Array, "24 ..."]:
    """The tracking state at ``t = 0``: minimum load, maximum compression, the two times
    (zero), and the last lift and bump margins (rows of 4)."""
    zero = jnp.zeros_like(obs[:4])
    return jnp.concatenate([obs[:4], obs[4:8], zero, zero, obs[8:12], obs[12:16]])


def track_step(
    track: Float[Array, "24 ..."], obs: Float[Array, "16 ..."], dt: Float[ArrayLike, ""]
) -> Float[Array, "24 ..."]:
    """Fold one step's end observation into the tracking state.

    Example:
        >>> import jax.numpy as jnp
        >>> from hics_jax.engine import track_start, track_step
        >>> obs0 = jnp.concatenate([jnp.full(4, 600.0), jnp.zeros(4), jnp.full(4, 600.0),
        ...                         jnp.ones(4)])
        >>> obs1 = obs0.at[0].set(-100.0).at[8].set(-100.0)  # FL lifts within the step
        >>> tr = track_step(track_start(obs0), obs1, 0.007)
        >>> float(tr[0]), round(float(tr[8]), 6)  # min load; lifted 100/700 of the step
        (-100.0, 0.001)
    """
    up = lifted_time(track[16:20], obs[8:12], dt)
    stop = lifted_time(track[20:24], obs[12:16], dt)
    return jnp.concatenate([
        jnp.minimum(track[:4], obs[:4]),
        jnp.maximum(track[4:8], obs[4:8]),
        track[8:12] + up,
        track[12:16] + stop,
        obs[8:12],
        obs[12:16],
    ])


def finalize_tracking(track: Float[Array, "24 ..."],
                      duration: Float[ArrayLike, ""]) -> dict[str, Array]:
    """The :data:`CONTACT_METRICS` from the tracking state at the end of the run."""
    out = {}
    for i, w in enumerate(WHEELS):
        out[f"contact_loss_{w}"] = track[8 + i] / duration
        out[f"tyre_load_{w}_min"] = track[i]
        out[f"travel_{w}_max"] = track[4 + i]
        out[f"bump_stop_{w}"] = track[12 + i] / duration
    return out
