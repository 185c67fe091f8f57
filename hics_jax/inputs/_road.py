"""ISO 8608 random road profiles (Agostinacchio and Ciampa, Eq. 32) and their interpolant.

The profile of one wheel track is the band-limited random-phase sum

    h(s) = Σ_i sqrt(Δn) 2^k 10^-3 (n0 / n_i) cos(2π n_i s + φ_i),   n_i = i Δn,  Δn = 1/L,

with ``n0 = 0.1`` cycles/m and ``φ_i ~ U[0, 2π)``. A component of amplitude ``A_i`` carries the
variance ``A_i² / 2``, which a one-sided PSD spreads over ``Δn``, so Eq. 32 is the road whose
one-sided displacement PSD is ``Gd(n) = A_i² / (2 Δn) = 2^(2k-1) 10^-6 (n0/n)²`` m³: the
upper bound of the ISO class (amplitude ``sqrt(2 Gd(n_i) Δn)``). The sum is evaluated exactly
on a uniform grid with one inverse real FFT, together with its exact derivative, and a cubic
Hermite interpolant on that grid evaluates height and slope anywhere (C1, pure ``jnp``).

Every seed is a pure function of ``(master_seed, seed_index)``: the phases come from
``fold_in(key(master_seed), seed_index)``, so a seed is bitwise the same alone or in a batch.

The grid has ``N`` = the smallest 5-smooth integer (``2^a 3^b 5^c``) at or above
``ceil(length / dx)``: the road is at most a few percent longer than asked (never shorter),
and the inverse FFTs never meet a large prime factor (N = 12,200, for the paper's 610 m,
has the factor 61 and costs twice N = 12,288).

``amplitudes="fixed"`` (the default) is Eq. 32: every component carries exactly its
amplitude, and only the phases are random. ``amplitudes="rayleigh"`` multiplies each
component by an independent Rayleigh factor ``sqrt(-ln u)`` (``E = 1`` in the square), which
makes every Fourier coefficient a circular complex Gaussian: the road is then a Gaussian
process with the same mean PSD, and seed-to-seed spread of its RMS is that of a real
random road rather than the (much smaller) spread of a random-phase sum.
"""

from __future__ import annotations

import functools
import math
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, UInt32

from .._errors import InputError

N0 = 0.1  # reference spatial frequency of ISO 8608, cycles/m
ISO_BAND = (0.011, 2.83)  # cycles/m: the band ISO 8608 classifies roads over
ISO_CLASSES = "ABCDEFGH"
Level = Literal["upper", "geometric_mean"]
Amplitudes = Literal["fixed", "rayleigh"]
AMPLITUDES = ("fixed", "rayleigh")


def smooth_length(n: int) -> int:
    """The smallest 5-smooth integer (only prime factors 2, 3, 5) that is ``>= n``.

    Example:
        >>> smooth_length(12200), smooth_length(2000), smooth_length(1)
        (12288, 2000, 1)
    """
    n = max(int(n), 1)
    best = None
    p5 = 1
    while p5 < 2 * n:
        p35 = p5
        while p35 < 2 * n:
            p = p35
            while p < n:
                p *= 2
            best = p if best is None else min(best, p)
            p35 *= 3
        p5 *= 5
    return best


def grid_points(length: float, dx: float) -> int:
    """Nodes of a road of ``length`` at step ``dx``: ``ceil(length / dx)`` made 5-smooth.

    Example:
        >>> grid_points(610.0, 0.05), grid_points(100.0, 0.05)
        (12288, 2000)
    """
    return smooth_length(max(math.ceil(float(length) / float(dx) - 1e-9), 2))


def iso_class_k(iso_class: str) -> int:
    """The exponent ``k`` of Eq. 32 for an ISO class: A → 3, B → 4, …, G → 9, H → 10.

    The paper (after Agostinacchio and Ciampa) says k runs "from 3 to 9" for A–H, but that is
    seven values for eight classes. ``k = 3 … 9`` puts the class upper bounds of A … G exactly
    on ISO 8608's table; H, which ISO leaves open above, continues the doubling (``k = 10``),
    which puts its geometric mean on ISO's 262144e-6 m³.

    Example:
        >>> iso_class_k("A"), iso_class_k("C"), iso_class_k("H")
        (3, 5, 10)
    """
    c = str(iso_class).strip().upper()
    if len(c) != 1 or c not in ISO_CLASSES:
        raise InputError(f"iso_class: expected one of A-H, got {iso_class!r}")
    return 3 + ISO_CLASSES.index(c)


def iso_level(iso_class: str, level: str = "upper") -> float:
    """``Gd(n0)`` of an ISO 8608 class in m³ (one-sided displacement PSD at ``n0 = 0.1``).

    ISO 8608 Table 1 gives, in 10⁻⁶ m³, the class limits 32, 128, 512, 2048, 8192, 32768,
    131072 (A/B, B/C, …) and geometric means 16, 64, 256, … 262144 for A … H. Eq. 32 puts
    ``Gd(n0) = 2^(2k-1) 10^-6``, the class upper bound; the geometric mean is half of it.

    Example:
        >>> iso_level("A"), iso_level("A", "geometric_mean"), iso_level("C") / iso_level("A")
        (3.2e-05, 1.6e-05, 16.0)
    """
    k = iso_class_k(iso_class)
    upper = 2.0 ** (2 * k - 1) * 1e-6
    if level == "upper":
        return upper
    if level == "geometric_mean":
        return upper / 2.0
    raise InputError(f"level: expected 'upper' or 'geometric_mean', got {level!r}")


def iso_psd(n: ArrayLike, iso_class: str = "A", level: str = "upper") -> np.ndarray | float:
    """The ISO 8608 target PSD ``Gd(n) = Gd(n0) (n/n0)^-2`` in m³ (waviness w = 2).

    Example:
        >>> round(float(iso_psd(0.1, "A")) * 1e6, 3)  # Gd(n0) of class A, 1e-6 m³
        32.0
        >>> round(float(iso_psd(0.2, "A") / iso_psd(0.1, "A")), 3)  # falls as n^-2
        0.25
    """
    n = np.asarray(n, dtype=float)
    return iso_level(iso_class, level) * (n / N0) ** -2


def iso_rms(iso_class: str = "A", band: tuple[float, float] = ISO_BAND, level: str = "upper"):
    """Closed-form RMS height of the band: ``sqrt(∫ Gd dn) = sqrt(Gd(n0) n0² (1/n_lo - 1/n_hi))``.

    Example:
        >>> round(iso_rms("A") * 1e3, 3)  # mm
        5.383
    """
    lo, hi = band
    return math.sqrt(iso_level(iso_class, level) * N0**2 * (1.0 / lo - 1.0 / hi))


def isotropic_coherence(n: ArrayLike | list[float], track_width: float) -> np.ndarray | float:
    """Coherence ``γ(n)`` between parallel tracks of an isotropic ``n^-2`` surface.

    For a homogeneous isotropic surface whose track PSD is ``c n^-2`` the 2-D spectrum is
    ``(c/2) |κ|^-3``; integrating it across the track with the phase ``exp(2πi m B)`` gives the
    cross-spectrum ``c n^-2 x K1(x)``, ``x = 2π n B``, so ``γ(n) = x K1(x)`` (real, 1 at n → 0,
    0.74 at 0.1 cycles/m for B = 1.1 m), with ``K1`` the modified Bessel function of the
    second kind (:func:`scipy.special.k1`).

    Example:
        >>> g = isotropic_coherence([1e-4, 0.1, 1.0], track_width=1.1)
        >>> [round(float(x), 3) for x in g]
        [1.0, 0.739, 0.003]
    """
    from scipy.special import k1

    n = np.atleast_1d(np.asarray(n, dtype=float))
    x = 2.0 * math.pi * n * float(track_width)
    out = np.ones_like(x)  # the limit of x K1(x) at x -> 0
    pos = x > 0
    out[pos] = x[pos] * k1(x[pos])
    return np.clip(out, 0.0, 1.0)  # x K1(x) <= 1; keep rounding from going past it


class Road(eqx.Module):
    """A two-track road profile on a uniform, periodic grid: left and right wheel tracks.

    Attributes:
        heights: road height ``y`` (up positive), m; row 0 is the left track, row 1 the right.
            Node ``j`` sits at ``s = s0 + j dx``.
        slopes: the exact derivative ``dy/ds`` at the nodes (from the same FFT).
        dx: grid spacing, m (static).
        s0: distance of node 0, m (static).

    The profile repeats with period ``n_points * dx`` (it is a finite Fourier series), so it
    can be evaluated at any ``s``; choose the length so that a run never wraps. Only the two
    arrays are leaves, so a ``jax.vmap`` over seeds gives ``heights`` of shape ``(B, 2, N)``.

    Example:
        >>> road = iso8608_road(0, length=100.0, dx=0.05)
        >>> road.heights.shape, road.n_points, road.length
        ((2, 2000), 2000, 100.0)
    """

    heights: Float[Array, "2 N"]
    slopes: Float[Array, "2 N"]
    dx: float = eqx.field(static=True)
    s0: float = eqx.field(static=True, default=0.0)

    @property
    def n_points(self) -> int:
        return self.heights.shape[-1]

    @property
    def length(self) -> float:
        """Period of the profile, ``n_points * dx``, m."""
        return self.n_points * self.dx

    @property
    def s(self) -> np.ndarray:
        """Distances of the grid nodes, m."""
        return self.s0 + self.dx * np.arange(self.n_points)


def _validate(length: float, dx: float, band: tuple[float, float]) -> tuple[int, float, float]:
    try:
        lo, hi = (float(b) for b in band)
    except (TypeError, ValueError):
        raise InputError(
            f"band: expected two frequencies (lo, hi) in cycles/m, got {band!r}"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise InputError(f"band: need 0 < lo < hi (cycles/m), got {band!r}")
    if not (math.isfinite(float(dx)) and dx > 0):
        raise InputError(f"dx: must be > 0 m, got {dx!r}")
    if not dx < 0.5 / hi:
        raise InputError(
            f"dx: {dx} m cannot carry the band's top {hi} cycles/m (need dx < {0.5 / hi:.4g} m)"
        )
    if not (math.isfinite(float(length)) and length > 0):
        raise InputError(f"length: must be > 0 m, got {length!r}")
    n_points = grid_points(length, dx)
    dn = 1.0 / (n_points * float(dx))
    if math.floor(hi / dn + 1e-9) < math.ceil(lo / dn - 1e-9):
        raise InputError(
            f"length: {length} m is too short to hold any frequency of the band {lo}-{hi} "
            f"cycles/m (Δn = 1/L = {dn:.4g})"
        )
    return n_points, lo, hi


# Taylor coefficients of sin and cos to x^17 and x^16: on |x| <= π/4 the first omitted terms
# are below 1e-17, so the polynomials are exact to float64 rounding.
_SIN_TAYLOR = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(9))
_COS_TAYLOR = tuple((-1) ** k / math.factorial(2 * k) for k in range(9))


# Jitted on its own: called eagerly (iso8608_road outside a jit), the polynomial is then
# compiled as one program, as inside the engine's, not run op by op, whose separately rounded
# multiplies and adds differ by ulps from the fused multiply-adds of a compiled program.
@functools.partial(jax.jit, static_argnums=1)
def unit_phasors(
    bits: UInt32[Array, "*shape"], dtype=None
) -> tuple[Float[Array, "*shape"], Float[Array, "*shape"]]:
    """``cos φ`` and ``sin φ`` of the phases ``φ = 2π bits / 2^32`` (uint32 fractions of a turn).

    The phase is a fixed-point fraction of a turn, so the reduction to the nearest quarter
    turn is exact integer arithmetic, and what is left, within ±π/4, takes a Taylor
    polynomial: within 1.5e-16 of the exact cosine and sine of the phase (``jnp.cos`` of the
    float64 angle is off by up to 6.9e-16, the angle's own rounding), at about a seventh of
    ``jnp.cos`` + ``jnp.sin``'s cost on a CPU, where they were a quarter of a road's
    generation.

    Args:
        bits: uint32 phases, in units of ``2^-32`` turns.
        dtype: float dtype of the result; the default float.

    Returns:
        ``(cos φ, sin φ)``, each of the shape of ``bits``.

    Example:
        >>> c, s = unit_phasors(jnp.asarray([0, 2**30, 2**31, 3 * 2**30, 123456789], jnp.uint32))
        >>> c[:4] + 0.0, s[:4] + 0.0  # exact at the quarter turns (+ 0.0: no signed zeros)
        (Array([ 1.,  0., -1.,  0.], dtype=float64), Array([ 0.,  1.,  0., -1.], dtype=float64))
        >>> phi = 123456789 * 2 * math.pi / 2**32
        >>> bool(abs(c[4] - math.cos(phi)) < 1e-15 and abs(s[4] - math.sin(phi)) < 1e-15)
        True
    """
    dtype = jax.dtypes.canonicalize_dtype(jnp.float64 if dtype is None else dtype)
    bits = jnp.asarray(bits, jnp.uint32)
    quarter = (bits + jnp.uint32(1 << 29)) >> 30  # the nearest quarter turn, 0..4
    rest = jax.lax.bitcast_convert_type(bits - (quarter << 30), jnp.int32)  # in [-2^29, 2^29)
    x = rest.astype(dtype) * (2.0 * math.pi / 2.0**32)
    x2 = x * x
    sin, cos = jnp.full_like(x, _SIN_TAYLOR[-1]), jnp.full_like(x, _COS_TAYLOR[-1])
    for a, b in zip(_SIN_TAYLOR[-2::-1], _COS_TAYLOR[-2::-1], strict=True):
        sin, cos = sin * x2 + a, cos * x2 + b
    sin = sin * x
    # rotated by the quarter turns (mod 4: the uint32 sum wraps at a whole turn)
    odd, back = (quarter & 1) == 1, (quarter & 2) == 2
    c, s = jnp.where(odd, -sin, cos), jnp.where(odd, cos, sin)
    return jnp.where(back, -c, c), jnp.where(back, -s, s)


def road_spectrum(
    iso_class: str, length: float, dx: float, band=ISO_BAND, level: str = "upper"
) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies ``n_i = i Δn`` (i = 0 … N/2) and Eq. 32 amplitudes (zero outside the band).

    ``N`` is :func:`grid_points` (``ceil(length / dx)`` rounded up to a 5-smooth number); the
    road's period, hence ``1/Δn``, is ``N dx``. Amplitudes are ``sqrt(2 Gd(n_i) Δn)`` in m, which is
    exactly Eq. 32's ``sqrt(Δn) 2^k 10^-3 n0/n_i`` for the upper level.

    Example:
        >>> n, a = road_spectrum("A", length=100.0, dx=0.05)
        >>> n.shape, float(n[1]), bool(a[1] == 0.0), round(float(a[2] / a[4]), 12)
        ((1001,), 0.01, True, 2.0)
        >>> road_spectrum("A", length=610.0, dx=0.05)[0].shape  # N = 12288, not 12200
        (6145,)
    """
    n_points, lo, hi = _validate(length, dx, band)
    dn = 1.0 / (n_points * dx)
    n = dn * np.arange(n_points // 2 + 1)
    idx = np.arange(n.size)
    # Bins by index, so that a band edge that is a multiple of Δn is kept despite rounding.
    inband = (idx >= math.ceil(lo / dn - 1e-9)) & (idx <= math.floor(hi / dn + 1e-9))
    inband &= (idx > 0) & (2 * idx < n_points)  # never the mean or the Nyquist bin
    amp = np.zeros_like(n)
    amp[inband] = np.sqrt(2.0 * iso_psd(n[inband], iso_class, level) * dn)
    return n, amp


def iso8608_road(
    seed_index: int | Int[ArrayLike, ""],
    *,
    length: float,
    iso_class: str = "A",
    dx: float = 0.05,
    master_seed: int | Int[ArrayLike, ""] = 0,
    band: tuple[float, float] = ISO_BAND,
    level: str = "upper",  # a Level, checked with a message that names the key
    track_width: float | None = None,
    s0: float = 0.0,
    dtype=None,
    amplitudes: str = "fixed",  # an Amplitudes, checked likewise
) -> Road:
    """Generate one seed of an ISO 8608 two-track road (Eq. 32) on a uniform grid.

    Pure and jittable in ``seed_index`` and ``master_seed`` (all other arguments are static),
    so ``jax.vmap(lambda i: iso8608_road(i, length=L))(indices)`` builds a batch of roads.

    Args:
        seed_index: which seed; with ``master_seed`` it fully determines the phases.
        length: the road length ``L``, m, rounded up to :func:`grid_points` steps of ``dx``
            (``Δn = 1/L``). Make it the distance travelled plus the wheelbase plus a margin.
        iso_class: ``"A"`` … ``"H"``.
        dx: grid step, m; must be below ``1 / (2 band[1])``. At 0.05 m the interpolant's
            error at 2.83 cycles/m is 0.16% of the amplitude in height, 0.56% in slope.
        master_seed: the study's master seed.
        band: ``(lo, hi)`` in cycles/m; components ``n_i`` outside it are left out.
        level: ``"upper"`` (Eq. 32: the class upper bound) or ``"geometric_mean"`` (half).
        track_width: None for independent left and right tracks (the paper). A width ``B`` in
            m makes them coherent with the isotropic model ``γ(n) = x K1(x)``, ``x = 2π n B``:
            right = ``γ`` left + ``sqrt(1 - γ²)`` independent, per frequency.
        s0: distance of the first node, m.
        dtype: float dtype of the result; the default float (float64 under x64).
        amplitudes: ``"fixed"`` (Eq. 32: random phases only) or ``"rayleigh"`` (circular
            Gaussian coefficients: Rayleigh amplitudes on the same phases).

    Returns:
        A :class:`Road` with ``heights`` and ``slopes`` of shape ``(2, N)``.

    Example:
        >>> road = iso8608_road(0, length=200.0)
        >>> road.heights.shape, road.dx
        ((2, 4000), 0.05)
        >>> bool(jnp.all(iso8608_road(0, length=200.0).heights == road.heights))
        True
    """
    if amplitudes not in AMPLITUDES:
        raise InputError(f"amplitudes: expected 'fixed' or 'rayleigh', got {amplitudes!r}")
    n, amp = road_spectrum(iso_class, length, dx, band, level)
    n_points = grid_points(length, dx)
    dtype = jax.dtypes.canonicalize_dtype(jnp.float64 if dtype is None else dtype)
    key = jax.random.fold_in(jax.random.key(master_seed), seed_index)
    # One 32-bit phase per FFT bin and track, for the bins up to the band's top: narrowing
    # the band from below keeps the other components' phases. Drawing only these (28% of
    # the bins at dx = 0.05 m) and 32 bits (a phase resolution of 1.5e-9 rad), rather than
    # 64-bit floats for every bin, is what makes the draws cheap; the phasors are evaluated
    # on the band's bins only (a static slice).
    live = np.flatnonzero(amp)
    lo, hi = int(live[0]), int(live[-1]) + 1
    bits = jax.random.bits(key, (2, hi), jnp.uint32)
    re, im = unit_phasors(bits[:, lo:], dtype)  # e^{iφ}, kept real (strict dtypes)
    if amplitudes == "rayleigh":
        # |z|² ~ Exp(1) from a second, independent stream: z = sqrt(-ln u) e^{iφ} is a
        # circular complex Gaussian of unit mean power; u in (0, 1) never reaches 0.
        ubits = jax.random.bits(jax.random.fold_in(key, 1), (2, hi), jnp.uint32)
        u = (ubits[:, lo:].astype(dtype) + 0.5) * (1.0 / 2.0**32)
        r = jnp.sqrt(-jnp.log(u))
        re, im = r * re, r * im
    if track_width is not None:
        if not (math.isfinite(float(track_width)) and track_width >= 0):
            raise InputError(f"track_width: must be >= 0 m, got {track_width!r}")
        gamma = jnp.asarray(isotropic_coherence(n[lo:hi], track_width), dtype)
        other = jnp.sqrt(jnp.clip(1.0 - gamma**2, 0.0, 1.0))
        re = jnp.stack([re[0], gamma * re[0] + other * re[1]])
        im = jnp.stack([im[0], gamma * im[0] + other * im[1]])
    pad = ((0, 0), (lo, n.size - hi))
    re, im = jnp.pad(re, pad), jnp.pad(im, pad)
    # irfft(X)[j] = Σ_k a_k cos(2π k j/N + φ_k) when X_k = (N/2) a_k e^{iφ_k}; the slope is
    # the same sum differentiated term by term, i.e. X_k times i 2π n_k.
    scale = jnp.asarray(0.5 * n_points * amp, dtype)[None, :]
    omega = jnp.asarray(2.0 * math.pi * n, dtype)[None, :]
    coeff = jax.lax.complex(scale * re, scale * im)
    dcoeff = jax.lax.complex(-omega * scale * im, omega * scale * re)
    heights = jnp.fft.irfft(coeff, n=n_points, axis=-1)
    slopes = jnp.fft.irfft(dcoeff, n=n_points, axis=-1)
    return Road(heights=heights, slopes=slopes, dx=float(dx), s0=float(s0))


def road_eval(road: Road, s: Float[ArrayLike, ""]) -> tuple[Float[Array, "2"], Float[Array, "2"]]:
    """Height and slope ``dy/ds`` of both tracks at distance ``s`` (cubic Hermite, C1).

    The cell is found by direct indexing, ``floor((s - s0) / dx)``, wrapped on the road's
    period, and the cubic matches the height and the exact slope at both nodes; the returned
    slope is the derivative of that same cubic, so it is continuous and consistent with the
    height (``d/dt y = v · slope``). Pure ``jnp`` with static shapes: use it inside a diffrax
    vector field, under ``jit``, ``vmap`` and ``grad`` (with respect to ``s``).

    Example:
        >>> road = iso8608_road(3, length=50.0)
        >>> h, dh = road_eval(road, jnp.asarray(road.dx * 7))
        >>> bool(jnp.allclose(h, road.heights[:, 7])), bool(jnp.allclose(dh, road.slopes[:, 7]))
        (True, True)
    """
    s = jnp.asarray(s, road.heights.dtype)
    i0, tau = _cell(s, road.s0, road.dx, road.n_points)
    i1 = jnp.mod(i0 + 1, road.n_points)
    h0, h1 = road.heights[:, i0], road.heights[:, i1]
    m0, m1 = road.slopes[:, i0] * road.dx, road.slopes[:, i1] * road.dx  # per unit tau
    return _hermite(tau, h0, m0, h1, m1, road.dx)


def _cell(s: Array, s0: float, dx: float, n_points: int) -> tuple[Array, Array]:
    """Index of the grid cell holding ``s`` (wrapped on the period) and the offset in it.

    The offset is taken from the index itself, not from a second ``floor(u)``: XLA may
    recompute ``s`` in the fusion that slices the nodes and again in the one that forms
    ``tau``, each contracted into FMAs its own way, and for ``s`` within an ulp of a node two
    ``floor`` s can then differ by one, reading the road a whole cell away. From the index,
    ``tau`` is at worst an ulp outside ``[0, 1]``, where the Hermite cubic is still right.
    """
    u = (s - s0) / dx
    i0 = jnp.mod(jnp.floor(u).astype(jnp.int32), n_points)
    tau = u - i0.astype(u.dtype)
    return i0, tau - n_points * jnp.round(tau / n_points)  # undo the wrap: tau in [0, 1)


def _hermite(tau, h0, m0, h1, m1, dx):
    """Cubic Hermite height and its ``d/ds`` from node heights and slopes·dx."""
    t2 = tau * tau
    t3 = t2 * tau
    height = (
        (2.0 * t3 - 3.0 * t2 + 1.0) * h0
        + (t3 - 2.0 * t2 + tau) * m0
        + (3.0 * t2 - 2.0 * t3) * h1
        + (t3 - t2) * m1
    )
    dheight = (6.0 * t2 - 6.0 * tau) * (h0 - h1) + (3.0 * t2 - 4.0 * tau + 1.0) * m0 + (
        3.0 * t2 - 2.0 * tau
    ) * m1
    return height, dheight / dx


class RoadBatch(eqx.Module):
    """B roads on one grid, stored node-major for a batch that drives them all at one ``s``.

    In a Monte Carlo batch every seed follows the same manoeuvre, so all wheels of all seeds
    are at the same distance: the cell and the Hermite basis are computed once per
    evaluation, and the two nodes of every seed come out of one contiguous
    ``dynamic_slice`` instead of a gather per seed and node.

    Attributes:
        nodes: ``(N + 1, 4, B)``: left and right heights, then left and right slopes·dx, with
            node 0 repeated at the end so that a cell's two nodes never wrap; float32 (see
            :func:`road_batch`), read back at the precision of the distance asked for.
        dx, s0: the grid, as in :class:`Road`.

    Example:
        >>> roads = jax.vmap(lambda i: iso8608_road(i, length=50.0))(jnp.arange(8))
        >>> batch = road_batch(roads)
        >>> batch.n_points, batch.nodes.shape[-1]
        (1000, 8)
    """

    nodes: Float[Array, "N1 4 B"]
    dx: float = eqx.field(static=True)
    s0: float = eqx.field(static=True, default=0.0)

    @property
    def n_points(self) -> int:
        return self.nodes.shape[0] - 1


def _periodic_index(n: int, n_points: int | None) -> np.ndarray:
    """Node indices that continue a period of ``n`` nodes to ``n_points`` (default ``n``)
    nodes, plus the repeat of node 0 that closes the last cell."""
    return np.arange((n if n_points is None else max(int(n_points), n)) + 1) % n


def pad_road(road: Road, n_points: int) -> Road:
    """The road continued periodically to ``n_points`` nodes (``heights`` of any batch
    shape ``(..., 2, N)``): a run that never wraps its road reads the same numbers, and a
    compiled solve takes roads of many lengths at one padded shape.

    Example:
        >>> road = iso8608_road(0, length=50.0)
        >>> long = pad_road(road, 1100)
        >>> long.n_points, bool(jnp.all(road_eval(long, 31.7)[0] == road_eval(road, 31.7)[0]))
        (1100, True)
    """
    n = road.n_points
    if n_points <= n:
        return road
    idx = _periodic_index(n, n_points)[:-1]
    # tree_map: a vmapped road's arrays carry a batch axis its constructor does not expect
    return jax.tree_util.tree_map(lambda a: a[..., idx], road)


def road_batch(roads: Road, n_points: int | None = None) -> RoadBatch:
    """Stack vmapped roads (``heights`` of shape ``(B, 2, N)``) into a :class:`RoadBatch`,
    continued periodically to ``n_points`` nodes where that is given (see :func:`pad_road`).

    The nodes are stored in float32 whatever the roads' dtype. A node then carries a relative
    rounding of at most 2⁻²⁴ (6e-8: 0.3 nm on a class-A road's 5 mm RMS), four orders of
    magnitude below the cubic interpolant's own error at the band's top (0.16% in height at
    dx = 0.05 m), while the table, which a Monte Carlo chunk writes once and reads at every
    step, takes half the memory and memory traffic (the paper's passive-linear car: 6–12% more
    seeds/s on a 2-core CPU). The
    evaluation stays in the run's precision (:func:`road_batch_eval`), and
    :func:`stored_road` gives the same rounded road in the per-seed layout.

    Example:
        >>> roads = jax.vmap(lambda i: iso8608_road(i, length=50.0))(jnp.arange(3))
        >>> table = road_batch(roads)
        >>> table.nodes.shape, table.nodes.dtype
        ((1001, 4, 3), dtype('float32'))
    """
    # Rounded before the transpose, which then moves half the bytes (the same numbers: a
    # third less time for the layout of the paper's road on a CPU).
    f32 = jnp.float32
    tab = jnp.concatenate([roads.heights.astype(f32), (roads.slopes * roads.dx).astype(f32)],
                          axis=1)  # (B, 4, N)
    n = tab.shape[-1]
    if n_points is None or n_points <= n:
        tab = jnp.concatenate([tab, tab[..., :1]], axis=-1)
    else:  # continued periodically to the padded length (see pad_road)
        tab = tab[..., _periodic_index(n, n_points)]
    return RoadBatch(jnp.transpose(tab, (2, 1, 0)), roads.dx, roads.s0)


def stored_road(road: Road) -> Road:
    """``road`` rounded as a :class:`RoadBatch` stores it: heights and slopes·dx in float32,
    back in ``road``'s dtype (slopes·dx divided by dx again, within a rounding of the run's
    precision). Evaluated with :func:`road_eval`, it gives :func:`road_batch_eval`'s numbers
    to rounding: the per-seed layout of the engine's fixed-step roads, for a peer that is to
    drive the same road.

    Example:
        >>> road = iso8608_road(1, length=50.0)
        >>> one = jax.tree_util.tree_map(lambda a: a[None], road)  # a batch of one
        >>> h, _ = road_batch_eval(road_batch(one), 12.34)
        >>> h1, _ = road_eval(stored_road(road), 12.34)
        >>> bool(jnp.allclose(h[:, 0], h1, rtol=1e-14, atol=0))
        True
    """
    dtype = road.heights.dtype
    heights = road.heights.astype(jnp.float32).astype(dtype)
    slopes = (road.slopes * road.dx).astype(jnp.float32).astype(dtype) / road.dx
    return Road(heights=heights, slopes=slopes, dx=road.dx, s0=road.s0)


def road_batch_eval(
    batch: RoadBatch, s: Float[ArrayLike, ""]
) -> tuple[Float[Array, "2 ..."], Float[Array, "2 ..."]]:  # B last, or none under vmap
    """Height and slope of both tracks of every road at one distance ``s``.

    The numbers of :func:`road_eval` on each road, batch last, up to the float32 nodes (see
    :func:`road_batch`): within 1e-7 of the road's largest height, in the precision of ``s``.

    Example:
        >>> roads = jax.vmap(lambda i: iso8608_road(i, length=50.0))(jnp.arange(3))
        >>> h, dh = road_batch_eval(road_batch(roads), 12.34)
        >>> h1, dh1 = road_eval(iso8608_road(1, length=50.0), 12.34)
        >>> top = float(jnp.abs(roads.heights).max())
        >>> h.shape, h.dtype, bool(jnp.allclose(h[:, 1], h1, rtol=0, atol=1e-7 * top))
        ((2, 3), dtype('float64'), True)
    """
    s = jnp.asarray(s)
    if not jnp.issubdtype(s.dtype, jnp.floating):
        s = s.astype(jax.dtypes.canonicalize_dtype(jnp.float64))
    i0, tau = _cell(s, batch.s0, batch.dx, batch.n_points)
    # the float32 nodes, read back in the run's precision
    both = jax.lax.dynamic_slice_in_dim(batch.nodes, i0, 2, axis=0).astype(s.dtype)  # (2, 4, B)
    return _hermite(tau, both[0, :2], both[0, 2:], both[1, :2], both[1, 2:], batch.dx)
