"""The Smith–Walker modal hydraulic suspension (docs/models.md, paper Eqs. 25–28, 31).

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
    """Sign pattern of ``T``: rows FL FR RL RR, columns bounce pitch roll warp.

    Example:
        >>> import numpy as np
        >>> from hics_jax.models import modal_signs
        >>> s = modal_signs()
        >>> bool((s.T @ s == 4 * np.eye(4)).all())  # the four modes are orthogonal
        True
    """
    return np.array(
        [
            [+1.0, +1.0, +1.0, +1.0],
            [+1.0, +1.0, -1.0, -1.0],
            [+1.0, -1.0, +1.0, -1.0],
            [+1.0, -1.0, -1.0, +1.0],
        ]
    )


def t_matrix(susp: HISuspension) -> Float[Array, "4 4"]:
    """``T[i, j]`` = sign × area ratio of unit j's chamber in wheel i's circuit.

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import modal_signs, t_matrix
        >>> t = t_matrix(hics_jax.load_setup("bs19-his").suspension)
        >>> t.shape, bool((jnp.sign(t) == modal_signs()).all())
        ((4, 4), True)
    """
    return jnp.asarray(modal_signs(), susp.area_ratios.dtype) * susp.area_ratios


def his_motion_ratios(susp: HISuspension) -> Float[Array, "4"]:
    return jnp.stack([susp.mr_f, susp.mr_f, susp.mr_r, susp.mr_r])


def his_unit_map(susp: HISuspension) -> Float[Array, "4 4"]:
    """``P`` with ``u = P d``: wheel-station deflections to unit displacements.

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import his_unit_map, t_matrix
        >>> s = hics_jax.load_setup("bs19-his").suspension
        >>> mr = jnp.stack([s.mr_f, s.mr_f, s.mr_r, s.mr_r])
        >>> bool(jnp.allclose(his_unit_map(s) @ (mr[:, None] * t_matrix(s)), jnp.eye(4)))
        True
    """
    inv_t = jnp.linalg.inv(t_matrix(susp))
    return inv_t / his_motion_ratios(susp)[None, :]


def unit_displacements(susp: HISuspension, d: Float[Array, "4"]) -> Float[Array, "4"]:
    """``u = T^{-1} (d / MR)`` (Eq. 31 for displacements).

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import t_matrix, unit_displacements
        >>> s = hics_jax.load_setup("bs19-his").suspension
        >>> mr = jnp.stack([s.mr_f, s.mr_f, s.mr_r, s.mr_r])
        >>> u = unit_displacements(s, mr * t_matrix(s)[:, 2])  # the roll unit's own pattern
        >>> bool(jnp.allclose(u, jnp.array([0.0, 0.0, 1.0, 0.0]), atol=1e-12))
        True
    """
    return his_unit_map(susp) @ d
