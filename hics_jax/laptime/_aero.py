"""The aero map: downforce and its balance as functions of the ride heights.

With ``h_f``, ``h_r`` the changes of the front and rear ride heights from static (body corner
height above the road under the axle, up positive), ``h = (a2 h_f + a1 h_r) / L`` the heave at
the CG and ``θ = (h_r - h_f) / L`` the pitch change (nose down positive),

    C_L(h, θ) = C_L0 (1 + aero_heave h + aero_pitch θ) (1 - aero_pitch_loss) ** ((θ / θ_ref)²)
    front share = front_share0 + aero_balance_pitch θ,        θ_ref = aero_pitch_angle

The last factor is the paper's IndyCar figure as one setting: ``aero_pitch_loss = 0.5`` at
``aero_pitch_angle = 1.3 deg`` loses half the downforce at 1.3° of pitch either way. It is
quadratic in ``θ`` for small pitch (``1 + ln(1 - loss) (θ/θ_ref)²``) and, unlike a quadratic,
never negative: the soft BS19 springs pitch the car by up to about 6° under braking, far
beyond the angle such a figure is measured at. All zero is today's constant ``C_L``.
"""

from __future__ import annotations

import numpy as np

from .._errors import InputError
from .._setup import LapTimeParams

LINEAR_KEYS = ("aero_heave", "aero_pitch")


def aero_factor(p: LapTimeParams, heave, pitch):
    """``C_L / C_L0`` at heave ``heave`` (m) and pitch ``pitch`` (rad).

    Example:
        >>> import jax.numpy as jnp
        >>> from hics_jax._setup import LapTimeParams
        >>> indy = LapTimeParams(pdy2=0.0, aero_heave=0.0, aero_pitch=0.0, aero_pitch_loss=0.5,
        ...                      aero_pitch_angle=jnp.deg2rad(1.3), aero_balance_pitch=0.0)
        >>> [round(float(aero_factor(indy, 0.0, jnp.deg2rad(a))), 3) for a in (0.0, 1.3, 2.6)]
        [1.0, 0.5, 0.062]
    """
    linear = 1.0 + p.aero_heave * heave + p.aero_pitch * pitch
    return linear * (1.0 - p.aero_pitch_loss) ** ((pitch / p.aero_pitch_angle) ** 2)


def check_aero(p: LapTimeParams, heave: np.ndarray, pitch: np.ndarray) -> None:
    """Refuse a map with zero or negative downforce at a ride height the car reaches."""
    loss = float(p.aero_pitch_loss)
    if not 0 <= loss < 1:
        raise InputError(f"vehicle [laptime] aero_pitch_loss: must lie in [0, 1), got {loss:g}")
    heave, pitch = np.asarray(heave, float), np.asarray(pitch, float)
    terms = [float(p.aero_heave) * heave, float(p.aero_pitch) * pitch]
    linear = 1.0 + terms[0] + terms[1]
    worst = int(np.argmin(linear))
    if linear.ravel()[worst] > 0:
        return
    key = LINEAR_KEYS[int(np.argmin([t.ravel()[worst] for t in terms]))]
    raise InputError(
        f"vehicle [laptime] {key}: the aero map gives negative downforce "
        f"(C_L/C_L0 = {linear.ravel()[worst]:.3g}) at a heave of "
        f"{1e3 * heave.ravel()[worst]:.1f} mm and a pitch of "
        f"{np.rad2deg(pitch.ravel()[worst]):.2f} deg, which this lap reaches"
    )


def ride_heights(bounce, pitch, road, a1, a2):
    """Front and rear ride-height changes, m: body corner height less the road under the axle.

    ``road`` is ``(4, ...)`` in FL, FR, RL, RR order; body heights are ``x - a1 θ`` (front) and
    ``x + a2 θ`` (rear), the conventions' corner heights averaged over each axle.
    """
    h_f = bounce - a1 * pitch - 0.5 * (road[0] + road[1])
    h_r = bounce + a2 * pitch - 0.5 * (road[2] + road[3])
    return h_f, h_r


def heave_pitch(h_f, h_r, a1, a2):
    """``(heave at the CG, pitch change nose down)`` from the axle ride heights."""
    wb = a1 + a2
    return (a2 * h_f + a1 * h_r) / wb, (h_r - h_f) / wb


