"""Per-seed metrics accumulated during the solve (SPEC §7), never from stored histories.

Each output ``o(t)`` adds two integrals to the ODE state: ``∫ (o - o_ref) dt`` and
``∫ (o - o_ref)² dt``, with ``o_ref`` its value at the initial equilibrium (which keeps the
cancellation in ``std² = E[o²] - E[o]²`` small). At the end

    rms = sqrt(E[(o - r)²] + 2 r E[o - r] + r²),   std = sqrt(E[(o - r)²] - E[o - r]²),

with ``E[.] = (1/T) ∫ . dt``: the continuous-time RMS over the run and the RMS about its mean.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ..models import CarModel, tyre_loads
from ..models._geometry import WHEELS

OUTPUTS: tuple[str, ...] = (
    "bounce",
    "roll",
    "pitch",
    *(f"wheel_road_{w}" for w in WHEELS),
    *(f"wheel_abs_{w}" for w in WHEELS),
    *(f"tyre_load_{w}" for w in WHEELS),
)
METRICS: tuple[str, ...] = tuple(f"{o}_{k}" for o in OUTPUTS for k in ("rms", "std"))
UNITS: dict[str, str] = {
    "bounce": "m",
    "roll": "rad",
    "pitch": "rad",
    **{f"wheel_road_{w}": "m" for w in WHEELS},
    **{f"wheel_abs_{w}": "m" for w in WHEELS},
    **{f"tyre_load_{w}": "N" for w in WHEELS},
}


def outputs(
    model: CarModel,
    q: Float[Array, "7"],
    qd: Float[Array, "7"],
    road: Float[Array, "4"],
    road_rate: Float[Array, "4"],
) -> Float[Array, "15"]:
    """The 15 outputs in :data:`OUTPUTS` order: body motions, wheel-road, wheel, tyre load."""
    return jnp.concatenate(
        [q[:3], q[3:] - road, q[3:], tyre_loads(model, q, qd, road, road_rate)]
    )


def finalize(
    acc: Float[Array, "2 15"], ref: Float[Array, "15"], duration: float
) -> dict[str, Array]:
    """Turn the two integrals per output into ``*_rms`` and ``*_std`` metrics."""
    mean_dev = acc[0] / duration
    msq_dev = acc[1] / duration
    rms = jnp.sqrt(jnp.maximum(msq_dev + 2.0 * ref * mean_dev + ref * ref, 0.0))
    std = jnp.sqrt(jnp.maximum(msq_dev - mean_dev * mean_dev, 0.0))
    out = {}
    for i, name in enumerate(OUTPUTS):
        out[f"{name}_rms"] = rms[..., i] if rms.ndim > 1 else rms[i]
        out[f"{name}_std"] = std[..., i] if std.ndim > 1 else std[i]
    return out
