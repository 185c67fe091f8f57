"""ISO 8608 classification of a road profile: Welch PSD, a power-law fit, the class.

The method, stated once (docs/inputs.md):

1. **PSD.** Each track's one-sided displacement PSD ``Gd(n)`` (m³) is estimated with
   ``scipy.signal.welch``: Hann window, segments of ``nperseg`` samples with 50% overlap,
   each segment's mean removed, ``density`` scaling (so ``∫ Gd dn`` is the variance).
   ``nperseg`` is the largest power of two no longer than a quarter of the profile, so that
   at least seven half-overlapping segments are averaged.
2. **Octave bands.** The ISO band 0.011–2.83 cycles/m is cut into octaves
   ``[n_lo 2^j, n_lo 2^(j+1))`` (eight of them). Each band's value is the mean of the Welch
   bins inside it. A band with fewer than two bins (a short profile's lowest octaves) is
   left out, and the bands used are reported; at least five must remain (down to
   0.088–0.176 cycles/m, so that the fit brackets ``n0`` instead of extrapolating to it).
3. **Fit.** Least squares in log10 over the octave-band means (one point per octave, equal
   weights) of the model ``Gd(n) = Gd(n0) (n / n0)^-w``, ``n0 = 0.1`` cycles/m, where the
   model's value for a band is its mean over the *same Welch bins* (not its value at the
   band's geometric centre, which for a band of 5 to 20 bins is off by up to 6%, and for
   ``w ≠ 2`` by another 2.5%). The bands are drawn at their effective centres, where the
   power law equals its band mean.
4. **Class.** ``Gd(n0)`` against ISO 8608's class limits ``2^(2k-1) 10^-6`` m³
   (A < 32e-6 ≤ B < 128e-6 ≤ … ≤ H). Per track and for the mean PSD of both tracks (the
   "overall" class). The limits are at the ISO fitted waviness ``w = 2``; a profile whose
   fitted ``w`` is far from 2 is classified by its ``Gd(n0)`` all the same.

A road made by :func:`iso8608_road` with ``level="upper"`` (the paper's Eq. 32, the
default) has its ``Gd(n0)`` *on* the upper limit of its class, so an estimate is as likely to
land in the next class up; ``level="geometric_mean"`` makes a road in the middle of its
class. ``class_margin`` reports the distance from the estimate to the nearest limit in
octaves of ``Gd`` (0.5 at a class's geometric mean).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._errors import InputError
from ._road import ISO_BAND, ISO_CLASSES, N0

MIN_BANDS = 5  # octaves with >= 2 Welch bins: the fit must bracket n0, not extrapolate to it
# The class limits between A/B, B/C, ..., G/H, m³ (ISO 8608 Table 1).
CLASS_LIMITS = tuple(2.0 ** (2 * k - 1) * 1e-6 for k in range(3, 10))


def iso_class_of(gd_n0: float) -> str:
    """The ISO 8608 class whose range holds ``Gd(n0)`` (a limit belongs to the class above).

    Example:
        >>> iso_class_of(16e-6), iso_class_of(32e-6), iso_class_of(1e-3), iso_class_of(1.0)
        ('A', 'B', 'D', 'H')
    """
    return ISO_CLASSES[int(np.searchsorted(CLASS_LIMITS, float(gd_n0), side="right"))]


def eq32_class_of(gd_n0: float) -> str:
    """The class whose Eq. 32 road (``Gd(n0)`` at the class *upper* limit) is nearest in log.

    ``hics road`` and the paper generate class k at ``2^(2k-1) 10^-6`` m³, on the boundary
    with the next class; this names the class such a road was generated as.

    Example:
        >>> eq32_class_of(32e-6), eq32_class_of(30e-6), eq32_class_of(36e-6), eq32_class_of(512e-6)
        ('A', 'A', 'A', 'C')
    """
    k = round((math.log2(float(gd_n0) * 1e6) + 1.0) / 2.0)
    return ISO_CLASSES[int(min(max(k - 3, 0), len(ISO_CLASSES) - 1))]


def class_margin(gd_n0: float) -> float:
    """Distance of ``Gd(n0)`` to the nearest class limit, in octaves of ``Gd`` (``log2``).

    Classes are two octaves wide, so 1.0 is a class's geometric mean; 0 is on a limit. A
    and H are open on one side and measured to their one limit.

    Example:
        >>> class_margin(64e-6), class_margin(128e-6), round(class_margin(1e-9), 2)
        (1.0, 0.0, 14.97)
    """
    return float(np.min(np.abs(np.log2(float(gd_n0) / np.asarray(CLASS_LIMITS)))))


def welch_road_psd(h, dx: float, nperseg: int | None = None):
    """One-sided displacement PSD of one track by Welch (Hann, 50% overlap): ``(n, Gd)``.

    Example:
        >>> from hics_jax.inputs import iso8608_road
        >>> road = iso8608_road(0, length=2000.0, iso_class="C", level="geometric_mean")
        >>> n, gd = welch_road_psd(np.asarray(road.heights[0]), road.dx)
        >>> i = int(np.argmin(abs(n - 0.1)))
        >>> bool(0.5 < gd[i] / 256e-6 < 2.0)  # class C geometric mean at n0 = 0.1 cycles/m
        True
    """
    from scipy.signal import welch

    h = np.asarray(h, float)
    if nperseg is None:
        nperseg = default_nperseg(h.size)
    return welch(h, fs=1.0 / dx, window="hann", nperseg=nperseg, noverlap=nperseg // 2,
                 detrend="constant", scaling="density")


def default_nperseg(n_points: int) -> int:
    """The largest power of two no longer than a quarter of the profile (at least 16).

    Example:
        >>> default_nperseg(40000), default_nperseg(100)
        (8192, 16)
    """
    return max(16, 2 ** math.floor(math.log2(max(n_points // 4, 1))))


def octave_bands(n, gd, band=ISO_BAND, min_bins: int = 2):
    """Octave-band means of a PSD over ``band``: ``(bin masks, means, bins per band)``.

    Bands with fewer than ``min_bins`` PSD bins are dropped.

    Example:
        >>> n = np.linspace(0.0, 10.0, 10001)
        >>> masks, m, k = octave_bands(n, 1e-6 * np.ones_like(n))
        >>> len(m), k[:3].tolist(), bool(np.allclose(m, 1e-6))
        (8, [11, 22, 44], True)
    """
    lo, hi = (float(b) for b in band)
    n = np.asarray(n, float)
    n_oct = math.floor(math.log2(hi / lo) + 1e-9)
    masks, means, counts = [], [], []
    for j in range(max(n_oct, 1)):
        a, b = lo * 2.0**j, min(lo * 2.0 ** (j + 1), hi)
        sel = (n >= a) & (n < b) & (n > 0)
        if sel.sum() >= min_bins:
            masks.append(sel)
            means.append(float(np.mean(np.asarray(gd)[sel])))
            counts.append(int(sel.sum()))
    return masks, np.asarray(means), np.asarray(counts)


def _band_model(n, masks, w: float) -> np.ndarray:
    """Mean of ``(n/n0)^-w`` over each band's bins: what a unit ``Gd(n0)`` gives there."""
    return np.asarray([np.mean((n[m] / N0) ** -w) for m in masks])


def effective_centres(n, masks, w: float) -> np.ndarray:
    """Frequencies where ``(n/n0)^-w`` equals its band mean over the band's bins.

    Example:
        >>> n = np.linspace(0.0, 10.0, 100001)
        >>> masks, _, _ = octave_bands(n, np.ones_like(n))
        >>> c = effective_centres(n, masks, 2.0)  # the geometric centre, for w = 2
        >>> round(float(c[0] / (0.011 * 2 ** 0.5)), 2)
        1.0
    """
    return N0 * _band_model(n, masks, w) ** (-1.0 / w)


@dataclass(frozen=True)
class TrackClass:
    """The classification of one track (or of the mean PSD of both).

    Attributes:
        iso_class: ``"A"`` … ``"H"``, by ISO 8608's class limits.
        eq32_class: the class of the nearest Eq. 32 road (:func:`eq32_class_of`).
        gd_n0_m3: fitted ``Gd(n0)``, m³.
        waviness: fitted ``w``.
        gd_n0_ci95: 95% interval of ``Gd(n0)`` from the fit's residuals (t distribution).
        waviness_ci95: 95% interval of ``w``.
        class_margin: octaves of ``Gd`` from the estimate to the nearest class limit.
        band_centres, band_means: the octave-band points the fit used.
    """

    iso_class: str
    eq32_class: str
    gd_n0_m3: float
    waviness: float
    gd_n0_ci95: tuple[float, float]
    waviness_ci95: tuple[float, float]
    class_margin: float
    band_centres: tuple[float, ...]
    band_means: tuple[float, ...]

    def as_json(self) -> dict:
        return {
            "iso_class": self.iso_class,
            "eq32_class": self.eq32_class,
            "gd_n0_m3": self.gd_n0_m3,
            "waviness": self.waviness,
            "gd_n0_ci95": list(self.gd_n0_ci95),
            "waviness_ci95": list(self.waviness_ci95),
            "class_margin_octaves": self.class_margin,
            "bands_used_cpm": list(self.band_centres),
        }


def fit_power_law(n, masks, means) -> TrackClass:
    """Least squares of ``log10 Gd`` on the model's octave-band means (module docstring).

    The residual of band ``j`` is ``log10 P_j - log10(Gd(n0) M_j(w))``, with ``P_j`` the
    PSD's band mean and ``M_j(w)`` the mean of ``(n/n0)^-w`` over the same bins, so the fit
    is unbiased for any ``w`` and any bin layout. For a given ``w`` the best ``log10 Gd(n0)``
    is the mean residual; ``w`` is found by a bounded 1-D search over [0.5, 5]. The 95%
    intervals are those of the straight-line fit through the bands' effective centres.

    Example:
        >>> n = np.linspace(0.0, 5.0, 20001)
        >>> gd = np.where(n > 0, 5e-4 * (np.maximum(n, 1e-9) / 0.1) ** -2.5, 0.0)
        >>> masks, m, _ = octave_bands(n, gd)
        >>> tc = fit_power_law(n, masks, m)
        >>> round(tc.gd_n0_m3, 9), round(tc.waviness, 6), tc.iso_class
        (0.0005, 2.5, 'C')
    """
    from scipy.optimize import minimize_scalar

    n = np.asarray(n, float)
    m = np.asarray(means, float)
    if len(masks) < MIN_BANDS:
        raise InputError(
            f"profile: only {len(masks)} octave band(s) of the band fitted hold two Welch bins, "
            f"need {MIN_BANDS} so that the fit reaches below n0 = 0.1 cycles/m; the profile is "
            "too short to classify (about 100 m is the least, 1 km is better)"
        )
    if not np.all(np.isfinite(m)):
        raise InputError("profile: its PSD is not finite (heights too large to square); "
                         "check the file's values")
    if np.any(m <= 0):
        raise InputError(f"profile: {int(np.sum(m <= 0))} of {len(masks)} octave bands hold no "
                         "content (a flat or constant profile cannot be classified)")
    y = np.log10(m)

    def cost(w):
        r = y - np.log10(_band_model(n, masks, w))
        return float(np.sum((r - r.mean()) ** 2))

    w = float(minimize_scalar(cost, bounds=(0.5, 5.0), method="bounded",
                              options={"xatol": 1e-8}).x)
    log_gd = float(np.mean(y - np.log10(_band_model(n, masks, w))))
    c = effective_centres(n, masks, w)
    x = np.log10(c / N0)
    a = np.column_stack([np.ones_like(x), -x])
    dof = c.size - 2
    resid = y - a @ np.array([log_gd, w])
    if dof > 0:
        from scipy.stats import t as student

        s2 = float(resid @ resid) / dof
        se = np.sqrt(np.diag(s2 * np.linalg.inv(a.T @ a)))
        q = float(student.ppf(0.975, dof))
    else:
        q, se = 0.0, np.zeros(2)
    gd = 10.0**log_gd
    return TrackClass(
        iso_class=iso_class_of(gd),
        eq32_class=eq32_class_of(gd),
        gd_n0_m3=float(gd),
        waviness=w,
        gd_n0_ci95=(float(10 ** (log_gd - q * se[0])), float(10 ** (log_gd + q * se[0]))),
        waviness_ci95=(w - q * float(se[1]), w + q * float(se[1])),
        class_margin=class_margin(gd),
        band_centres=tuple(float(v) for v in c),
        band_means=tuple(float(v) for v in m),
    )


# A band whose PSD lies below this share of the power law fitted to the others has lost its
# content (a profiler's high-pass filter below, its footprint or sampling above): left out.
CONTENT_SHARE = 0.7
_THIRD_OCTAVE = 2.0 ** (1.0 / 3.0)


def detect_band(n, gd, band=ISO_BAND) -> tuple[float, float]:
    """The part of ``band`` in which a PSD follows a power law: the band to fit over.

    A measured profile is usually high-pass filtered by its profiler (and its smallest
    wavelengths may be smoothed away), so the PSD falls below the road's power law at the
    ends of the ISO band; a fit over the whole band then reads ``Gd(n0)`` and ``w`` low. The
    band's lower end is raised a third of an octave at a time while the PSD's mean over its
    lowest third-octave lies below :data:`CONTENT_SHARE` of the power law fitted to the
    octaves above it; then the upper end is lowered likewise (below that share of the law
    fitted to the octaves below it, or above its inverse: a noise floor). At least
    :data:`MIN_BANDS` octaves are kept, so that the fit still brackets ``n0``.

    Example:
        >>> n = np.linspace(0.0, 5.0, 20001)
        >>> gd = np.where(n > 0.03, 1e-4 * (np.maximum(n, 1e-9) / 0.1) ** -2.0, 1e-12)
        >>> lo, hi = detect_band(n, gd)
        >>> bool(0.03 <= lo < 0.03 * 2 ** (1 / 3) * 1.01), hi
        (True, 2.83)
    """
    lo, hi = (float(b) for b in band)
    n = np.asarray(n, float)
    gd = np.asarray(gd, float)

    live = n > 0

    def ratio(sel, ref: tuple[float, float]) -> float:
        """The PSD's mean over the bins ``sel`` against the power law fitted over ``ref``."""
        masks, means, _ = octave_bands(n, gd, ref)
        if len(masks) < 2 or not sel.any() or np.any(means <= 0) \
                or not np.all(np.isfinite(means)):
            return 1.0  # too little to judge by: keep the band
        g0, w = _power_law(n, masks, means)
        return float(np.mean(gd[sel]) / np.mean(g0 * (n[sel] / N0) ** -w))

    def lowest(a: float) -> np.ndarray:  # the bins of [a, a 2^(1/3)), or the first above a
        sel = live & (n >= a) & (n < a * _THIRD_OCTAVE)
        return sel if sel.any() else live & (n == n[live & (n >= a)].min(initial=np.inf))

    def highest(b: float) -> np.ndarray:  # the bins of [b 2^(-1/3), b), or the last below b
        sel = live & (n >= b / _THIRD_OCTAVE) & (n < b)
        return sel if sel.any() else live & (n == n[live & (n < b)].max(initial=-np.inf))

    while True:
        sel = lowest(lo)
        new = max(lo * _THIRD_OCTAVE, float(n[sel].max(initial=lo)) * (1 + 1e-9))
        if (_octaves(n, new, hi) < MIN_BANDS
                or ratio(sel, (2.0 * new, hi)) >= CONTENT_SHARE):
            break
        lo = new
    while True:
        top = lo * 2.0 ** math.floor(math.log2(hi / lo) + 1e-9)  # the top octave's end
        sel = highest(top)
        new = min(top / _THIRD_OCTAVE, float(n[sel].min(initial=top)))
        if _octaves(n, lo, new) < MIN_BANDS:
            break
        if CONTENT_SHARE <= ratio(sel, (lo, new / 2.0)) <= 1.0 / CONTENT_SHARE:
            break
        hi = new
    return lo, hi


def _power_law(n, masks, means) -> tuple[float, float]:
    """``(Gd(n0), w)`` of the least-squares fit of :func:`fit_power_law`, any band count."""
    from scipy.optimize import minimize_scalar

    y = np.log10(np.asarray(means, float))

    def cost(w):
        r = y - np.log10(_band_model(n, masks, w))
        return float(np.sum((r - r.mean()) ** 2))

    w = float(minimize_scalar(cost, bounds=(0.5, 5.0), method="bounded",
                              options={"xatol": 1e-8}).x)
    return 10.0 ** float(np.mean(y - np.log10(_band_model(n, masks, w)))), w


def _octaves(n, lo: float, hi: float) -> int:
    """Octaves of ``[lo, hi)`` that hold at least two PSD bins (those a fit can use)."""
    return len(octave_bands(n, np.ones_like(n), (lo, hi))[0])


@dataclass(frozen=True)
class Classification:
    """ISO 8608 classification of a two-track profile.

    Attributes:
        overall: the fit to the mean PSD of both tracks.
        left, right: the fit to each track.
        n: Welch frequencies, cycles/m; psd: ``(2, F)`` left and right Welch PSDs, m³.
        nperseg, dx: the Welch segment length (samples) and the grid step, m.
        band: the band fitted over, cycles/m.
        band_detected: whether ``band`` was found from the profile's content
            (:func:`detect_band`) rather than given.
    """

    overall: TrackClass
    left: TrackClass
    right: TrackClass
    n: np.ndarray
    psd: np.ndarray
    nperseg: int
    dx: float
    band: tuple[float, float]
    band_detected: bool = False

    def method(self) -> dict:
        return {
            "psd": "scipy.signal.welch, one-sided density, per track",
            "window": "hann",
            "nperseg": self.nperseg,
            "segment_length_m": self.nperseg * self.dx,
            "overlap": 0.5,
            "fit": "ordinary least squares of log10 Gd on log10(n/n0) over octave-band means",
            "n0_cpm": N0,
            "band_cpm": list(self.band),
            "band_from": "detected from the profile's content" if self.band_detected
                         else "given",
        }


def classify_profile(profile, band=None, nperseg: int | None = None) -> Classification:
    """Estimate the ISO 8608 class, ``Gd(n0)`` and waviness of a profile (module docstring).

    Args:
        profile: a :class:`~hics_jax.inputs.RoadProfile` or :class:`~hics_jax.inputs.Road`.
        band: the band to fit over, cycles/m; by default the part of ISO 8608's 0.011–2.83
            in which the profile has content (:func:`detect_band`, from the mean PSD of
            both tracks).
        nperseg: Welch segment length in samples (default :func:`default_nperseg`).

    Example:
        >>> from hics_jax.inputs import iso8608_road
        >>> road = iso8608_road(1, length=2000.0, iso_class="D", level="geometric_mean")
        >>> c = classify_profile(road)
        >>> c.overall.iso_class, 0.75 < c.overall.gd_n0_m3 / 1024e-6 < 1.25
        ('D', True)
    """
    h = np.asarray(profile.heights, float)
    dx = float(profile.dx)
    detected = band is None
    try:
        lo, hi = (float(b) for b in (ISO_BAND if detected else band))
    except (TypeError, ValueError):
        raise InputError(f"band: expected two frequencies (lo, hi) in cycles/m, got {band!r}"
                         ) from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise InputError(f"band: need 0 < lo < hi (cycles/m), got {band!r}")
    if detected:  # the ISO band, up to the profile's Nyquist frequency
        hi = min(hi, 0.5 / dx)
    if hi > 0.5 / dx:
        raise InputError(f"band: its top {hi} cycles/m is above the profile's Nyquist "
                         f"frequency {0.5 / dx:.4g} cycles/m (dx = {dx} m)")
    if nperseg is None and h.shape[-1] < 4 * 16:  # four of the shortest Welch segments
        raise InputError(f"profile: only {h.shape[-1]} samples, too few to classify (at least "
                         "64; about 100 m of profile is the least, 1 km is better)")
    nperseg = default_nperseg(h.shape[-1]) if nperseg is None else int(nperseg)
    if not 16 <= nperseg <= h.shape[-1]:
        raise InputError(f"nperseg: must be between 16 and the {h.shape[-1]} samples, "
                         f"got {nperseg}")
    n, psd_l = welch_road_psd(h[0], dx, nperseg)
    _, psd_r = welch_road_psd(h[1], dx, nperseg)
    if detected:
        lo, hi = detect_band(n, 0.5 * (psd_l + psd_r), (lo, hi))
    fits = [fit_power_law(n, *octave_bands(n, p, (lo, hi))[:2])
            for p in (0.5 * (psd_l + psd_r), psd_l, psd_r)]
    return Classification(
        overall=fits[0], left=fits[1], right=fits[2], n=n, psd=np.stack([psd_l, psd_r]),
        nperseg=nperseg, dx=dx, band=(lo, hi), band_detected=detected,
    )


def power_law_profile(gd_n0: float, waviness: float, *, length: float, dx: float = 0.05,
                      seed: int = 0, band=ISO_BAND):
    """A two-track random profile with ``Gd(n) = Gd(n0) (n/n0)^-w`` over ``band`` (numpy).

    The same construction as Eq. 32 (random phases, amplitude ``sqrt(2 Gd(n_i) Δn)``, one
    inverse real FFT) for any waviness: the reference to check a classifier on.

    Returns:
        ``(s, heights)`` with ``heights`` of shape ``(2, N)``, m.

    Example:
        >>> s, h = power_law_profile(1e-4, 1.5, length=1000.0, seed=3)
        >>> h.shape, round(float(s[1]), 3)
        ((2, 20000), 0.05)
    """
    for name, val in (("gd_n0", gd_n0), ("length", length), ("dx", dx)):
        if not (math.isfinite(float(val)) and val > 0):
            raise InputError(f"{name}: must be > 0, got {val!r}")
    n_points = math.ceil(length / dx - 1e-9)
    dn = 1.0 / (n_points * dx)
    n = dn * np.arange(n_points // 2 + 1)
    keep = (n >= band[0]) & (n <= band[1]) & (n > 0)
    amp = np.zeros_like(n)
    amp[keep] = np.sqrt(2.0 * gd_n0 * (n[keep] / N0) ** (-float(waviness)) * dn)
    rng = np.random.default_rng(seed)
    phi = rng.uniform(0.0, 2.0 * math.pi, (2, n.size))
    coeff = 0.5 * n_points * amp[None, :] * np.exp(1j * phi)
    return dx * np.arange(n_points), np.fft.irfft(coeff, n=n_points, axis=-1)


def plot_classification(result: Classification, path, title: str = "") -> object:
    """The two tracks' Welch PSDs, octave means and fit, over the ISO 8608 class bands.

    Example:
        >>> import tempfile, pathlib
        >>> from hics_jax.inputs import iso8608_road
        >>> c = classify_profile(iso8608_road(0, length=1000.0, iso_class="B"))
        >>> p = plot_classification(c, pathlib.Path(tempfile.mkdtemp()) / "psd.png")
        >>> p.suffix, p.stat().st_size > 0
        ('.png', True)
    """
    from ._plots import _figure, _save

    fig = _figure(8, 5.5)
    ax = fig.subplots()
    lo, hi = result.band
    nb = np.geomspace(lo / 2, hi * 2, 60)
    shape = (nb / N0) ** -2.0
    edges = [1e-12, *CLASS_LIMITS, 1e3]
    shades = ("#f2f2f2", "#dddddd")
    for i, cls in enumerate(ISO_CLASSES):
        ax.fill_between(nb, edges[i] * shape, edges[i + 1] * shape, color=shades[i % 2], lw=0,
                        zorder=0)
        gm = math.sqrt(edges[i] * edges[i + 1]) if 0 < i < 7 else (
            CLASS_LIMITS[0] / 2 if i == 0 else CLASS_LIMITS[-1] * 2)
        ax.text(hi * 1.25, gm * (hi * 1.25 / N0) ** -2.0, cls, ha="center", va="center",
                fontsize=9, color="0.35")
    keep = result.n > 0
    colours = ("C0", "C1")
    for row, name, col in zip(result.psd, ("left", "right"), colours, strict=True):
        fit: TrackClass = getattr(result, name)
        ax.loglog(result.n[keep], row[keep], lw=0.6, color=col, alpha=0.6,
                  label=f"{name} (Welch)")
        ax.loglog(fit.band_centres, fit.band_means, "o", color=col, ms=4)
        ax.loglog(nb, fit.gd_n0_m3 * (nb / N0) ** -fit.waviness, "--", color=col, lw=1.0,
                  label=(f"{name} fit: class {fit.iso_class}, Gd(n0) = "
                         f"{fit.gd_n0_m3 * 1e6:.3g}e-6 m³, w = {fit.waviness:.2f}"))
    ov = result.overall
    ax.axvspan(lo, hi, color="C2", alpha=0.04, lw=0)
    ax.set_xlim(lo / 2, hi * 2)
    ymax = float(np.max(result.psd[:, keep]))
    ymin = float(np.min(result.psd[:, (result.n >= lo) & (result.n <= hi)]))
    ax.set_ylim(max(ymin / 10, 1e-14), ymax * 10)
    ax.set_xlabel("spatial frequency n [cycles/m]")
    ax.set_ylabel("Gd(n) [m³]")
    ax.set_title(title or f"ISO 8608: class {ov.iso_class} (Gd(n0) = "
                 f"{ov.gd_n0_m3 * 1e6:.3g}e-6 m³, w = {ov.waviness:.2f}); "
                 "grey bands: classes A-H at w = 2", fontsize=9)
    ax.legend(loc="lower left", fontsize=8)
    ax.grid(True, which="both", alpha=0.25)
    return _save(fig, path)
