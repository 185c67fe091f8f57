"""Spectral cross-check: the expected metrics of a linear setup, without Monte Carlo.

At constant speed ``V`` each road component ``a_i cos(2π n_i s + φ_i)`` of either track is a
sinusoid of ``ω_i = 2π n_i V`` at the wheels, reaching the front wheels ``wheelbase`` earlier
in distance. For a linear model every output is then a sum over components of

    o_i(t) = Re[ e^{iφ_i} z_i(t) ],   z_i(t) = c_i e^{iω_i t} + C_o e^{A t} (x0_i - X_i),

where ``c_i`` is the steady-state output phasor (frequency response), ``X_i`` the steady state
and ``x0_i`` the engine's initial condition (static equilibrium on the road at ``t = 0``), so
the second term is the start-up transient. With independent uniform phases, the expectation
over roads of the run's time variance and mean square are exact sums of closed-form integrals:

    E[std²] = Σ_i ½ [ (1/T)∫|z_i|² dt - |(1/T)∫ z_i dt|² ],
    E[rms²] = o_static² + Σ_i ½ (1/T)∫|z_i|² dt.

The Monte Carlo mean of ``std²`` and ``rms²`` over seeds must converge to these. The stationary
limit (``T → ∞``) is ``Σ_i ½ |c_i|²``, the classical PSD integral.
"""

from __future__ import annotations

import numpy as np

from .._errors import InputError
from .._setup import Setup
from ..inputs import ConstantSpeed, road_spectrum
from ..models import (
    build_model,
    generalized_loads,
    linear_matrices,
    state_space,
    static_equilibrium,
)
from ._metrics import OUTPUTS, output_matrices
from ._simulate import RoadSpec


def _int_exp(mu: np.ndarray, t: float) -> np.ndarray:
    """∫_0^T e^{μ t} dt, safe at μ → 0."""
    small = np.abs(mu * t) < 1e-8
    safe = np.where(small, 1.0, mu)
    return np.where(small, t + 0.5 * mu * t * t, np.expm1(safe * t) / safe)


def spectral_prediction(
    setup: Setup,
    scenario: ConstantSpeed | None = None,
    road: RoadSpec | None = None,
) -> dict[str, dict[str, float]]:
    """Expected ``*_std`` and ``*_rms`` of the linearised setup at constant speed.

    Args:
        setup: any setup; its dampers are taken at their low-speed rates (exact for the
            ``-linear`` built-ins).
        scenario: the constant-speed case (default 25 m/s, 24 s).
        road: the road spec; it must use independent tracks.

    Returns:
        ``{output: {"std2": E[std²], "rms2": E[rms²], "std": sqrt(E[std²]),
        "rms": sqrt(E[rms²]), "std_stationary": sqrt(Σ ½|c|²)}}`` for the 15 outputs.

    Example:
        >>> import hics_jax
        >>> from hics_jax.engine import spectral_prediction
        >>> p = spectral_prediction(hics_jax.load_setup("bs19-passive-linear"))
        >>> 1e-4 < p["bounce"]["std"] < 1e-2
        True
    """
    sc = ConstantSpeed() if scenario is None else scenario
    road = RoadSpec() if road is None else road
    if road.track_width is not None:
        raise NotImplementedError("the spectral check assumes independent left and right tracks")
    if road.profile is not None or road.events or road.iso_class is None:
        raise InputError("road: the spectral check is for random ISO 8608 roads, not a measured "
                         "profile, events or a flat road")
    model = build_model(setup)
    k = np.asarray(linear_matrices(model)[2], float)
    veh = setup.vehicle
    wb = float(veh.wheelbase)
    speed, duration = float(sc.speed), float(sc.duration)
    length = speed * duration + road.margin  # exactly the engine's road length
    n, amp = road_spectrum(road.iso_class, length, road.dx, road.band, road.level)
    keep = amp > 0
    n, amp = n[keep], amp[keep]
    omega = 2 * np.pi * n * speed

    kt = np.asarray(model.k_tyre)
    a_mat, bu, bv = (np.asarray(x, float) for x in state_space(model))
    co, du, dv = (np.asarray(x, float) for x in output_matrices(model))
    lam, vec = np.linalg.eig(a_mat)
    vinv = np.linalg.inv(vec)
    cv = co @ vec  # (15, 14)

    # Static part: the aero squat, with a flat road.
    loads = np.asarray(generalized_loads(veh, speed, 0.0, 0.0))
    q_static = np.asarray(static_equilibrium(model, np.zeros(4), loads))
    o_static = co @ np.concatenate([q_static, np.zeros(7)])

    std2 = np.zeros(15)
    ms2 = np.zeros(15)
    stat = np.zeros(15)
    front = np.exp(2j * np.pi * n * wb)  # the front wheels see the road wb further on
    for side in (0, 1):  # left track feeds FL and RL, right feeds FR and RR
        u = np.zeros((n.size, 4), complex)
        u[:, side] = amp * front
        u[:, 2 + side] = amp
        iw = 1j * omega[:, None, None]
        x_ss = np.linalg.solve(iw * np.eye(14)[None] - a_mat[None],
                               (bu[None] + iw * bv[None]) @ u[:, :, None])[..., 0]
        c_out = x_ss @ co.T + u @ du.T + (1j * omega[:, None] * u) @ dv.T  # (F, 15)
        x0 = np.zeros((n.size, 14), complex)
        x0[:, :7] = np.linalg.solve(k, (np.eye(7)[:, 3:] * kt[None, :]) @ u.T).T
        w = (x0 - x_ss) @ vinv.T  # modal weights (F, 14)
        r = w[:, None, :] * cv[None, :, :]  # (F, 15, 14): transient = Σ_k r_k e^{λ_k t}
        t = duration
        i_cc = np.abs(c_out) ** 2 * t
        i_cr = 2 * np.real(np.einsum("fo,fok,fk->fo", np.conj(c_out), r,
                                     _int_exp(lam[None, :] - 1j * omega[:, None], t)))
        e_kl = _int_exp(lam[:, None] + np.conj(lam)[None, :], t)  # (14, 14)
        i_rr = np.real(np.einsum("fok,kl,fol->fo", r, e_kl, np.conj(r)))
        mean_z = (c_out * _int_exp(1j * omega, t)[:, None]
                  + np.einsum("fok,k->fo", r, _int_exp(lam, t))) / t
        msq = (i_cc + i_cr + i_rr) / t
        ms2 += 0.5 * msq.sum(0)
        std2 += 0.5 * (msq - np.abs(mean_z) ** 2).sum(0)
        stat += 0.5 * (np.abs(c_out) ** 2).sum(0)
    out = {}
    for i, name in enumerate(OUTPUTS):
        rms2 = o_static[i] ** 2 + ms2[i]
        out[name] = {
            "std2": float(std2[i]),
            "rms2": float(rms2),
            "std": float(np.sqrt(std2[i])),
            "rms": float(np.sqrt(rms2)),
            "std_stationary": float(np.sqrt(stat[i])),
        }
    return out
