"""Linearisation, modal analysis and frequency response of the 7-DOF models.

The linear model is ``M q'' + C q' + K q = B_y y + B_v y' + Q`` with dampers at their
low-speed rates (:func:`~hics_jax.models.low_speed_rate`).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import permutations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Complex, Float

from .._setup import Setup
from ._car import CarModel, build_model
from ._geometry import COORDINATES, wheel_selector

BODY_LABELS = ("bounce", "roll", "pitch")


def linear_matrices(model: CarModel) -> tuple[Array, Array, Array]:
    """``(M, C, K)`` of the linearised model, each 7×7.

    ``C = Dᵀ Pᵀ diag(c_e) P D + Eᵀ diag(c_t) E``, symmetric positive semi-definite.

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import build_model, linear_matrices
        >>> m, c, k = linear_matrices(build_model(hics_jax.load_setup("bs19-his")))
        >>> bool((c == c.T).all()), bool((k == k.T).all()), bool((jnp.linalg.eigvalsh(k) > 0).all())
        (True, True, True)
    """
    m = jnp.diag(model.mass)
    pd = model.PD
    e = wheel_selector(pd.dtype)
    c = pd.T @ (model.element_rates[:, None] * pd) + e.T @ (model.c_tyre[:, None] * e)
    return m, 0.5 * (c + c.T), model.K


def state_space(
    model: CarModel, damping: Float[Array, "7 7"] | None = None
) -> tuple[Float[Array, "14 14"], Float[Array, "14 4"], Float[Array, "14 4"]]:
    """First-order form ``x' = A x + B_y y + B_v y'`` of the linearised model, ``x = [q, q']``.

    The one builder of the state-space matrices (spectral prediction, stability bound and
    frequency analysis all use it).

    Args:
        model: the car.
        damping: a 7×7 damping matrix to use instead of the low-speed one (the stability
            bound passes the dampers' steepest slopes).

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import build_model, state_space
        >>> a, b_y, b_v = state_space(build_model(hics_jax.load_setup("bs19-passive")))
        >>> a.shape, b_y.shape, bool(jnp.all(jnp.linalg.eigvals(a).real < 0))  # stable
        ((14, 14), (14, 4), True)
    """
    m, c, k = linear_matrices(model)
    c = c if damping is None else damping
    minv = (1.0 / jnp.diag(m))[:, None]
    a = jnp.block([[jnp.zeros_like(k), jnp.eye(7, dtype=k.dtype)], [-minv * k, -minv * c]])
    e = wheel_selector(k.dtype)
    zeros = jnp.zeros((7, 4), k.dtype)
    b_y = jnp.concatenate([zeros, minv * (e.T * model.k_tyre[None, :])])
    b_v = jnp.concatenate([zeros, minv * (e.T * model.c_tyre[None, :])])
    return a, b_y, b_v


def frequency_response(
    model: CarModel, omega: Float[Array, " F"]
) -> Complex[Array, "F 7 4"]:
    """Complex receptance from road heights to coordinates, ``H(ω)`` of shape (F, 7, 4).

    ``q̂ = H(ω) ŷ`` with ``H = (K - ω² M + iω C)^{-1} Eᵀ (k_t + iω c_t)``.

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import build_model, frequency_response
        >>> model = build_model(hics_jax.load_setup("bs19-passive"))
        >>> h = frequency_response(model, jnp.array([1e-6]))
        >>> q = h[0] @ jnp.ones(4, h.dtype)  # all four wheels lifted 1 m, quasi-statically
        >>> bool(jnp.allclose(q.real, jnp.array([1.0, 0, 0, 1, 1, 1, 1]), atol=1e-6))  # as one
        True
    """
    m, c, k = linear_matrices(model)
    e = wheel_selector(k.dtype)
    # Real and imaginary parts built in the real dtype and joined with lax.complex, so the
    # function also runs under jax_numpy_dtype_promotion="strict".
    w = jnp.asarray(omega, k.dtype)[:, None, None]
    a = jax.lax.complex(k[None] - w**2 * m[None], w * c[None])
    wt = w[..., 0] * model.c_tyre[None, :]  # (F, 4)
    tyre = jax.lax.complex(jnp.broadcast_to(model.k_tyre[None, :], wt.shape), wt)
    b = e.T[None].astype(tyre.dtype) * tyre[:, None, :]
    return jnp.linalg.solve(a, b)


@dataclass(frozen=True)
class Mode:
    """One mode of the linearised model (``hics modes``, docs/conventions.md).

    Example:
        >>> import hics_jax
        >>> from hics_jax.models import modes
        >>> all_modes = modes(hics_jax.load_setup("bs19-passive"))
        >>> bounce = next(m for m in all_modes if m.label == "bounce")
        >>> round(bounce.frequency_hz, 2), sorted(bounce.as_json())
        (1.85, ['damped_frequency_hz', 'damping_ratio', 'frequency_hz', 'label'])
    """

    label: str
    frequency_hz: float
    damped_frequency_hz: float
    damping_ratio: float
    shape: tuple[float, ...]
    energy_share: tuple[float, ...]

    def as_json(self) -> dict:
        return {
            "label": self.label,
            "frequency_hz": self.frequency_hz,
            "damped_frequency_hz": self.damped_frequency_hz,
            "damping_ratio": self.damping_ratio,
        }


def _wheel_label(shape: np.ndarray, mass: np.ndarray) -> str:
    w = shape[3:]
    ke = mass[3:] * w**2
    front, rear = ke[:2].sum(), ke[2:].sum()
    tot = front + rear
    if front > 0.75 * tot or rear > 0.75 * tot:
        axle = slice(0, 2) if front > rear else slice(2, 4)
        pair = w[axle]
        kind = "hop" if pair[0] * pair[1] > 0 else "tramp"
        return f"wheel_{kind}_{'front' if front > rear else 'rear'}"
    patterns = {
        "bounce": [1, 1, 1, 1],
        "pitch": [1, 1, -1, -1],
        "roll": [1, -1, 1, -1],
        "warp": [1, -1, -1, 1],
    }
    proj = {k: abs(np.dot(w, p)) for k, p in patterns.items()}
    return f"wheel_{max(proj, key=proj.get)}"


def _mac(a: np.ndarray, b: np.ndarray) -> float:
    return float(abs(np.vdot(a, b)) ** 2 / (np.vdot(a, a).real * np.vdot(b, b).real))


def modes(setup_or_model: Setup | CarModel) -> list[Mode]:
    """Undamped and damped modes of the linearised model, sorted by natural frequency.

    Undamped frequencies and shapes come from ``K φ = ω² M φ``. Each of the 14 state-space
    roots of ``M s² + C s + K`` is matched to an undamped mode by its shape (MAC): a complex
    pair gives ``ω_n = |s|``, ``ζ = -Re s / |s|``, ``ω_d = |Im s|``; an overdamped mode's two
    real roots give ``ω_n = sqrt(s1 s2)``, ``ζ = -(s1 + s2) / (2 ω_n) >= 1``, ``ω_d = 0``. A
    mode is labelled by the coordinate with the largest kinetic-energy share (``bounce``,
    ``roll``, ``pitch``), or as a wheel mode (``wheel_hop_front``, ``wheel_tramp_rear``, ...).

    Example:
        >>> import hics_jax
        >>> ms = modes(hics_jax.load_setup("bs19-passive"))
        >>> [m.label for m in ms][:3]
        ['pitch', 'bounce', 'roll']
    """
    model = setup_or_model if isinstance(setup_or_model, CarModel) else build_model(setup_or_model)
    m, _, k = (np.asarray(a, dtype=float) for a in linear_matrices(model))
    mass = np.diag(m)
    # Mass-normalised undamped problem: L^-1 K L^-T with M = L Lᵀ diagonal.
    s = 1.0 / np.sqrt(mass)
    w2, v = np.linalg.eigh(s[:, None] * k * s[None, :])
    phi = s[:, None] * v
    omega = np.sqrt(np.clip(w2, 0.0, None))

    # State-space roots and their displacement shapes.
    n = len(mass)
    lam, vec = np.linalg.eig(np.asarray(state_space(model)[0], dtype=float))
    roots: list[tuple[list[complex], np.ndarray]] = []
    used = np.zeros(len(lam), bool)
    for i in np.argsort(-np.abs(lam.imag)):
        if used[i]:
            continue
        if abs(lam[i].imag) > 1e-9 * max(1.0, abs(lam[i])):
            j = int(np.argmin(np.abs(lam - np.conj(lam[i])) + used * 1e300))
            used[[i, j]] = True
            roots.append(([lam[i], lam[j]], vec[:n, i]))
    real_idx = [i for i in range(len(lam)) if not used[i]]
    real_shapes = [np.real(vec[:n, i]) for i in real_idx]

    # Assign complex pairs first by best shape match, then pair the real roots per mode.
    n_modes = len(omega)
    free = list(range(n_modes))
    assigned: dict[int, list[complex]] = {}
    for pair, shape in roots:
        if not free:
            break
        best = max(free, key=lambda j: _mac(shape, phi[:, j]))
        assigned[best] = pair
        free.remove(best)
    if free:
        # Choose the pairing of real roots to the remaining modes that best matches shapes.
        scores = np.array([[_mac(rs, phi[:, j]) for j in free] for rs in real_shapes])
        best_cost, best_perm = -1.0, None
        idx = list(range(len(real_idx)))
        for perm in permutations(idx):
            # perm[2k], perm[2k+1] go to free[k]
            sc = sum(
                scores[perm[2 * kk], kk] + scores[perm[2 * kk + 1], kk] for kk in range(len(free))
            )
            if sc > best_cost:
                best_cost, best_perm = sc, perm
            if len(idx) > 8:  # keep it cheap for pathological setups
                break
        for kk, j in enumerate(free):
            assigned[j] = [lam[real_idx[best_perm[2 * kk]]], lam[real_idx[best_perm[2 * kk + 1]]]]

    out = []
    for j in range(n_modes):
        shape = phi[:, j] / np.max(np.abs(phi[:, j]))
        ke = mass * shape**2
        share = ke / ke.sum()
        top = int(np.argmax(share))
        label = BODY_LABELS[top] if top < 3 else _wheel_label(shape, mass)
        r = assigned[j]
        if abs(r[0].imag) > 0:
            wn = abs(r[0])
            zeta = -r[0].real / wn
            wd = abs(r[0].imag)
        else:
            s1, s2 = r[0].real, r[1].real
            wn = float(np.sqrt(s1 * s2))
            zeta = -(s1 + s2) / (2 * wn)
            wd = 0.0
        out.append(
            Mode(
                label=label,
                frequency_hz=float(omega[j] / (2 * np.pi)),
                damped_frequency_hz=float(wd / (2 * np.pi)),
                damping_ratio=float(zeta),
                shape=tuple(float(x) for x in shape),
                energy_share=tuple(float(x) for x in share),
            )
        )
    return sorted(out, key=lambda md: md.frequency_hz)


__all__ = ["COORDINATES", "Mode", "frequency_response", "linear_matrices", "modes"]
