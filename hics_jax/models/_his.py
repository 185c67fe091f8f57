"""The Smith–Walker modal hydraulic suspension (SPEC §5.2, paper Eqs. 25–28, 31).

Four units: bounce, pitch, roll, warp. Cylinder strokes are ``d / MR``; unit displacements
are ``u = T^{-1} (d / MR)``; cylinder forces ``F_cyl = T^{-T} (k ∘ u + c(u'))``; wheel-station
forces ``F_cyl / MR``. Written with ``P = T^{-1} diag(1/MR)`` this is ``u = P d`` and
``F = P^T f_unit``, which conserves power: ``F · d' = f_unit · u'``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._setup import HISuspension

UNITS = ("bounce", "pitch", "roll", "warp")


def modal_signs() -> np.ndarray:
    """Sign pattern of ``T``: rows FL FR RL RR, columns bounce pitch roll warp."""
    return np.array(
        [
            [+1.0, +1.0, +1.0, +1.0],
            [+1.0, +1.0, -1.0, -1.0],
            [+1.0, -1.0, +1.0, -1.0],
            [+1.0, -1.0, -1.0, +1.0],
        ]
    )


def t_matrix(susp: HISuspension) -> Float[Array, "4 4"]:
    """``T[i, j]`` = sign × area ratio of unit j's chamber in wheel i's circuit."""
    return jnp.asarray(modal_signs(), susp.area_ratios.dtype) * susp.area_ratios


def his_motion_ratios(susp: HISuspension) -> Float[Array, "4"]:
    return jnp.stack([susp.mr_f, susp.mr_f, susp.mr_r, susp.mr_r])


def his_unit_map(susp: HISuspension) -> Float[Array, "4 4"]:
    """``P`` with ``u = P d``: wheel-station deflections to unit displacements."""
    inv_t = jnp.linalg.inv(t_matrix(susp))
    return inv_t / his_motion_ratios(susp)[None, :]


def unit_displacements(susp: HISuspension, d: Float[Array, "4"]) -> Float[Array, "4"]:
    """``u = T^{-1} (d / MR)`` (Eq. 31 for displacements)."""
    return his_unit_map(susp) @ d
