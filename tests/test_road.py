"""ISO 8608 road generator (docs/inputs.md): spectrum, level, RMS, independence, seeds,
interpolant."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import signal

from hics_jax import InputError
from hics_jax.cli import main
from hics_jax.inputs import (
    ISO_BAND,
    iso8608_road,
    iso_level,
    iso_psd,
    iso_rms,
    isotropic_coherence,
    road_batch,
    road_batch_eval,
    road_eval,
    road_spectrum,
    stored_road,
)

LONG = 20_000.0  # m: 400k points at dx = 0.05, ~96 Welch segments of 8192 samples
DX = 0.05


@pytest.fixture(scope="module")
def long_road():
    return iso8608_road(7, length=LONG, dx=DX)


@pytest.fixture(scope="module")
def batch_fn():
    return jax.jit(jax.vmap(lambda i: iso8608_road(i, length=300.0, dx=DX)))


@pytest.fixture(scope="module")
def eval_fn():
    return jax.jit(jax.vmap(road_eval, in_axes=(None, 0)))


def test_iso_table():
    # ISO 8608 Table 1, Gd(n0) in 1e-6 m^3: geometric means 16, 64, 256 ... 262144 (A..H),
    # class limits 32, 128, ... (upper bounds of A..G).
    means = [16, 64, 256, 1024, 4096, 16384, 65536, 262144]
    for cls, mean in zip("ABCDEFGH", means, strict=True):
        assert iso_level(cls, "geometric_mean") == pytest.approx(mean * 1e-6, rel=1e-12)
        assert iso_level(cls) == pytest.approx(2 * mean * 1e-6, rel=1e-12)
    # Eq. 32's amplitude is sqrt(2 Gd(n_i) Δn): Gd(n0) = 2^(2k-1) 1e-6 with k = 3 for A.
    n, amp = road_spectrum("A", 1000.0, DX)
    dn = n[1]
    i = np.flatnonzero(amp)[10]
    eq32 = math.sqrt(dn) * 2**3 * 1e-3 * (0.1 / n[i])
    assert amp[i] == pytest.approx(eq32, rel=1e-12)


def test_psd_matches_iso_line_welch(long_road):
    """Welch (Hann, 50% overlap) PSD of a 20 km road against Gd(n0) (n/n0)^-2.

    Tolerance from the estimator's variance: each Welch bin averages K periodograms; for
    Hann with 50% overlap Var/E² = (1 + 2 c²)/K with c = 1/6 the window's overlap
    correlation (Welch 1967), i.e. 1.056/K, for a Gaussian road (chi-square bins). Eq. 32 fixes
    the amplitudes and randomises only the phases, which lowers that variance (the measured
    spread is about a third of it), so the Gaussian figure is a conservative bound.
    Averaging M adjacent bins divides the variance by at most
    M / (1 + 2(4/9) + 2(1/36)) = M / 1.944 (Hann's adjacent-bin periodogram correlations), and
    the two independent tracks halve it again. We test 4.5 sigma per group of 16 bins, and the
    mean over the whole band at 4.5 sigma. Bins within 0.05 of the lower edge and above 2.7
    cycles/m are left out: there the window's leakage across the band edges biases the estimate
    (the curvature bias elsewhere is < 0.5%, well inside the tolerance).
    """
    h = np.asarray(long_road.heights)
    nseg = 8192
    n, p = signal.welch(h, fs=1.0 / DX, window="hann", nperseg=nseg, noverlap=nseg // 2, axis=-1)
    k = (h.shape[1] - nseg) // (nseg // 2) + 1
    keep = (n >= 0.05) & (n <= 2.7)
    ratio = (p[:, keep] / iso_psd(n[keep])[None, :]).mean(axis=0)  # both tracks
    var_bin = 1.056 / k / 2.0
    m = 16
    groups = ratio[: ratio.size // m * m].reshape(-1, m).mean(axis=1)
    sigma_group = math.sqrt(var_bin * 1.944 / m)
    assert np.max(np.abs(groups - 1.0)) < 4.5 * sigma_group, (groups.min(), groups.max())
    sigma_all = math.sqrt(var_bin * 1.944 / ratio.size)
    assert abs(ratio.mean() - 1.0) < 4.5 * sigma_all + 0.005
    # The slope of the log-log line is the ISO waviness, -2.
    slope = np.polyfit(np.log(n[keep]), np.log(p[:, keep].mean(axis=0)), 1)[0]
    assert slope == pytest.approx(-2.0, abs=0.03)


def test_band_limited_and_zero_mean():
    road = iso8608_road(1, length=500.0, dx=DX, band=(0.05, 1.0))
    spec = np.abs(np.fft.rfft(np.asarray(road.heights), axis=-1))
    n = np.fft.rfftfreq(road.n_points, DX)
    inside = (n >= 0.05 - 1e-12) & (n <= 1.0 + 1e-12)
    assert spec[:, ~inside].max() < 1e-12 * spec[:, inside].max()
    assert np.all(spec[:, inside] > 0)


def test_class_c_is_16_times_class_a():
    a = iso8608_road(3, length=400.0, iso_class="A")
    c = iso8608_road(3, length=400.0, iso_class="C")
    g = iso8608_road(3, length=400.0, iso_class="A", level="geometric_mean")
    # Same phases, amplitude 2^(k_C - k_A) = 4, so the PSD is 16 times the level.
    tol = 1e-12 * float(jnp.std(c.heights))
    np.testing.assert_allclose(np.asarray(c.heights), 4.0 * np.asarray(a.heights), atol=tol)
    np.testing.assert_allclose(
        np.asarray(a.heights), math.sqrt(2.0) * np.asarray(g.heights), atol=tol
    )
    n = np.fft.rfftfreq(a.n_points, DX)
    pa = signal.periodogram(np.asarray(a.heights), fs=1 / DX)[1]
    pc = signal.periodogram(np.asarray(c.heights), fs=1 / DX)[1]
    band = (n > 0.02) & (n < 2.5)
    np.testing.assert_allclose(pc[:, band], 16.0 * pa[:, band], rtol=1e-9)


def test_rms_matches_closed_form(long_road):
    h = np.asarray(long_road.heights)
    rms = np.sqrt(np.mean(h**2, axis=1))
    # Over a whole period the random-phase sum's mean square is Σ A_i²/2 exactly (Parseval).
    _, amp = road_spectrum("A", LONG, DX)
    np.testing.assert_allclose(rms, math.sqrt(np.sum(amp**2) / 2), rtol=1e-10)
    # The closed form sqrt(∫ Gd dn) over the band: the sum is a midpoint rule on the 1/n²
    # integrand, whose edge bins shift the limits by up to Δn/2; the variance error is then
    # below Δn / lo, and the RMS error below half of that.
    dn = 1.0 / (long_road.n_points * DX)
    closed = iso_rms("A", ISO_BAND)
    assert closed == pytest.approx(math.sqrt(32e-6 * 0.01 * (1 / 0.011 - 1 / 2.83)))
    np.testing.assert_allclose(rms, closed, rtol=0.5 * dn / ISO_BAND[0])


def _corr_sigma(amp):
    # r = Σ w_i cos(Δφ_i) with w_i = A_i² / Σ A²: Var r = Σ w_i² / 2 for independent phases.
    w = amp**2 / np.sum(amp**2)
    return math.sqrt(np.sum(w**2) / 2)


def test_left_right_uncorrelated_and_seeds_independent(long_road):
    h = np.asarray(long_road.heights)
    _, amp = road_spectrum("A", LONG, DX)
    sigma = _corr_sigma(amp)
    assert abs(np.corrcoef(h)[0, 1]) < 4 * sigma
    other = np.asarray(iso8608_road(8, length=LONG, dx=DX).heights)
    assert abs(np.corrcoef(h[0], other[0])[0, 1]) < 4 * sigma
    # The slopes weight high frequencies: a far sharper test of phase independence.
    sl = np.asarray(long_road.slopes)
    assert abs(np.corrcoef(sl)[0, 1]) < 4 * _corr_sigma(amp * np.arange(amp.size))


def test_seeds_reproducible_whatever_the_batch(batch_fn):
    alone = iso8608_road(5, length=300.0, dx=DX)
    again = iso8608_road(5, length=300.0, dx=DX)
    assert np.array_equal(np.asarray(alone.heights), np.asarray(again.heights))
    batch = batch_fn(jnp.arange(8))
    assert batch.heights.shape == (8, 2, 6000)
    assert np.array_equal(np.asarray(batch.heights[5]), np.asarray(alone.heights))
    assert np.array_equal(np.asarray(batch.slopes[5]), np.asarray(alone.slopes))
    shifted = batch_fn(jnp.arange(5, 13))
    assert np.array_equal(np.asarray(shifted.heights[0]), np.asarray(alone.heights))
    # Different seeds and master seeds give different roads.
    assert not np.allclose(np.asarray(batch.heights[4]), np.asarray(batch.heights[5]))
    other_master = iso8608_road(5, length=300.0, dx=DX, master_seed=1)
    assert not np.allclose(np.asarray(other_master.heights), np.asarray(alone.heights))


def test_unit_phasors_are_cos_and_sin_of_the_phase_to_rounding():
    # The phases are 32-bit fractions of a turn: reduced to the nearest quarter turn exactly,
    # in integers, so cos and sin are right to rounding over the whole turn (the float64
    # angle 2π bits / 2^32 that jnp.cos took before was itself off by up to 4e-16), exact at
    # the quarter turns and across the wrap at a whole turn, in float32 too, and bitwise the
    # same eagerly, jitted and vmapped.
    from hics_jax.inputs._road import unit_phasors

    rng = np.random.default_rng(0)
    edges = [0, 1, 2**29 - 1, 2**29, 2**29 + 1, 2**30, 2**31, 3 * 2**30, 2**32 - 1]
    bits = np.concatenate([rng.integers(0, 2**32, 100_000, dtype=np.uint64), edges])
    bits = bits.astype(np.uint32)
    c, s = unit_phasors(jnp.asarray(bits))
    ld = np.longdouble
    phi = bits.astype(ld) * (np.arctan(ld(1)) * 8) / ld(2**32)
    exact = np.finfo(ld).eps < 1e-18  # an 80-bit long double: a reference finer than float64
    tol = 2.5e-16 if exact else 8e-16
    assert np.max(np.abs(np.asarray(c, ld) - np.cos(phi))) < tol
    assert np.max(np.abs(np.asarray(s, ld) - np.sin(phi))) < tol
    # one step short of a whole turn: just below angle 0, not 2π's neighbourhood mistaken
    assert float(c[-1]) == 1.0 and float(s[-1]) == -2 * math.pi / 2**32
    quarter = jnp.asarray([0, 2**30, 2**31, 3 * 2**30], jnp.uint32)
    cq, sq = unit_phasors(quarter)
    assert (np.asarray(cq) + 0.0).tolist() == [1.0, 0.0, -1.0, 0.0]
    assert (np.asarray(sq) + 0.0).tolist() == [0.0, 1.0, 0.0, -1.0]
    c32, s32 = unit_phasors(jnp.asarray(bits), jnp.float32)
    assert c32.dtype == jnp.float32
    assert np.max(np.abs(np.asarray(c32, ld) - np.cos(phi))) < 2e-7
    assert np.max(np.abs(np.asarray(s32, ld) - np.sin(phi))) < 2e-7
    block = jnp.asarray(bits[:4000].reshape(8, 500))
    batched = jax.jit(jax.vmap(unit_phasors))(block)
    assert np.array_equal(np.asarray(batched[0]).ravel(), np.asarray(c[:4000]))
    assert np.array_equal(np.asarray(batched[1]).ravel(), np.asarray(s[:4000]))


def _exact(road, s):
    """The band-limited Fourier series through the grid values, and its derivative."""
    h = np.asarray(road.heights)
    x = np.fft.rfft(h, axis=-1) * 2.0 / road.n_points
    n = np.fft.rfftfreq(road.n_points, road.dx)
    ph = np.exp(2j * np.pi * n[None, :] * s[:, None])  # (S, K)
    height = np.real(ph @ x.T)  # (S, 2), zero mean and no Nyquist term
    slope = np.real((ph * (2j * np.pi * n)[None, :]) @ x.T)
    return height, slope, np.abs(x), 2 * np.pi * n


def test_interpolant_accuracy_and_c1(eval_fn):
    road = iso8608_road(2, length=100.0, dx=DX)
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, 100.0, 400)
    h, dh = eval_fn(road, jnp.asarray(s))
    he, se, amp, w = _exact(road, s)
    # Cubic Hermite bounds per component: |f - H| <= h^4/384 max|f''''| and
    # |f' - H'| <= sqrt(3)/216 h^3 max|f''''|; summed over components.
    bound_h = np.sum(amp * w**4, axis=1) * DX**4 / 384
    bound_s = np.sum(amp * w**4, axis=1) * math.sqrt(3) / 216 * DX**3
    assert np.all(np.abs(np.asarray(h) - he) <= bound_h[None, :] * 1.0001)
    assert np.all(np.abs(np.asarray(dh) - se) <= bound_s[None, :] * 1.0001)
    # ... and the errors are small against the signal.
    assert bound_h.max() < 0.01 * np.std(he)
    assert np.max(np.abs(np.asarray(dh) - se)) < 0.01 * np.std(se)
    # C1 at the nodes: both sides agree, and equal the stored values.
    nodes = DX * np.arange(100, 140)
    eps = 1e-9
    lo, dlo = eval_fn(road, jnp.asarray(nodes - eps))
    hi, dhi = eval_fn(road, jnp.asarray(nodes + eps))
    np.testing.assert_allclose(np.asarray(hi), np.asarray(lo), atol=1e-9 * 0.2)
    np.testing.assert_allclose(np.asarray(dhi), np.asarray(dlo), atol=1e-6)
    np.testing.assert_allclose(np.asarray(dhi).T, np.asarray(road.slopes[:, 100:140]), atol=1e-6)
    # The slope is the derivative of the height (central difference of the cubic).
    d = 1e-5
    hp, _ = eval_fn(road, jnp.asarray(s + d))
    hm, _ = eval_fn(road, jnp.asarray(s - d))
    np.testing.assert_allclose((np.asarray(hp) - np.asarray(hm)) / (2 * d), np.asarray(dh),
                               atol=1e-6)
    # Periodic: one period later is the same road.
    hw, _ = eval_fn(road, jnp.asarray(s + road.length))
    np.testing.assert_allclose(np.asarray(hw), np.asarray(h), atol=1e-12)


def test_interpolant_grad_and_vmap_over_seeds():
    roads = jax.vmap(lambda i: iso8608_road(i, length=50.0))(jnp.arange(3))
    f = jax.vmap(road_eval, in_axes=(0, None))
    h, dh = f(roads, jnp.asarray(12.34))
    assert h.shape == (3, 2)
    one = jax.tree.map(lambda x: x[1], roads)  # seed 1 of the batch
    g = jax.grad(lambda s: road_eval(one, s)[0][0])(jnp.asarray(12.34))
    np.testing.assert_allclose(float(g), float(dh[1, 0]), rtol=1e-10)


def test_road_batch_is_road_eval_per_seed(batch_fn):
    # The engine's batch lookup (one slice for all seeds at a shared s) must give each seed
    # the numbers of its own road_eval on the road as the table stores it (float32 nodes),
    # including on the last cell, where road_eval wraps to node 0 and the batch reads the
    # repeated node instead; and stay within the float32 rounding of the exact road.
    roads = batch_fn(jnp.arange(5))
    table = road_batch(roads)
    assert table.nodes.dtype == jnp.float32
    stored = jax.vmap(stored_road)(roads)
    n = roads.heights.shape[-1]
    s_all = np.concatenate([np.random.default_rng(3).uniform(0.0, 300.0, 40),
                            [0.0, DX * (n - 1), DX * (n - 0.5), DX * n - 1e-9, 150.0 + DX]])
    look = jax.jit(road_batch_eval)
    per_seed = jax.jit(jax.vmap(road_eval, in_axes=(0, None)))
    top_h = float(jnp.abs(roads.heights).max())
    top_s = float(jnp.abs(roads.slopes).max())
    worst_h = worst_s = 0.0
    for s in s_all:
        h, dh = look(table, jnp.asarray(s))
        assert h.dtype == jnp.float64
        h1, dh1 = per_seed(stored, jnp.asarray(s))
        np.testing.assert_allclose(np.asarray(h), np.asarray(h1).T, rtol=1e-13, atol=1e-18)
        np.testing.assert_allclose(np.asarray(dh), np.asarray(dh1).T, rtol=1e-13, atol=1e-16)
        h2, dh2 = per_seed(roads, jnp.asarray(s))
        worst_h = max(worst_h, float(np.abs(np.asarray(h) - np.asarray(h2).T).max()))
        worst_s = max(worst_s, float(np.abs(np.asarray(dh) - np.asarray(dh2).T).max()))
    # a node's float32 rounding is 2^-24 of its value; a cell mixes four of them
    assert 0 < worst_h <= 2.0**-22 * top_h, worst_h / top_h
    assert 0 < worst_s <= 2.0**-20 * top_s, worst_s / top_s


def test_coherence_option():
    same = iso8608_road(4, length=2000.0, track_width=1e-9)
    np.testing.assert_allclose(np.asarray(same.heights[1]), np.asarray(same.heights[0]), rtol=0,
                               atol=1e-9)  # 1e-7 of the RMS
    road = iso8608_road(4, length=2000.0, track_width=1.1)
    n, amp = road_spectrum("A", 2000.0, DX)
    gamma = isotropic_coherence(n, 1.1)
    w = amp**2 / np.sum(amp**2)
    expected = np.sum(w * gamma)
    sigma = math.sqrt(np.sum(w**2 * (1 - gamma**2)) / 2) + 0.02
    r = np.corrcoef(np.asarray(road.heights))[0, 1]
    assert abs(r - expected) < 4 * sigma
    assert expected > 0.3  # a real coupling at the long wavelengths


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"iso_class": "J"}, "iso_class"),
        ({"dx": 0.2}, "dx"),
        ({"dx": -1.0}, "dx"),
        ({"band": (2.0, 1.0)}, "band"),
        ({"length": 0.0}, "length"),
        ({"length": 5.0, "band": (0.011, 0.1)}, "length"),  # too short for any of the band
        ({"level": "mean"}, "level"),
    ],
)
def test_bad_arguments_refused(kwargs, key):
    args = {"length": 100.0, **kwargs}
    with pytest.raises(InputError, match=f"^{key}:"):
        iso8608_road(0, **args)


def test_cli_road(tmp_path, capsys):
    import json

    out = tmp_path / "road.csv"
    png = tmp_path / "road.png"
    rc = main(["road", "--iso-class", "B", "--length", "120", "--seed", "4", "--out", str(out),
               "--plot", str(png), "--json"])
    assert rc == 0
    payload = json.loads(capsys.readouterr().out)
    with open(out) as fh:
        assert fh.readline().strip() == "s,left,right"
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (2400, 3) == (payload["n_points"], 3)
    road = iso8608_road(4, length=120.0, iso_class="B")
    np.testing.assert_array_equal(data[:, 1:].T, np.asarray(road.heights))
    np.testing.assert_allclose(data[:, 0], road.s)
    assert payload["iso_class"] == "B" and payload["seed"] == 4
    assert payload["rms_left_m"] == pytest.approx(np.sqrt(np.mean(data[:, 1] ** 2)))
    assert png.stat().st_size > 10_000
    for argv, opt in [
        (["road", "--iso-class", "Q", "--length", "10"], "--iso-class"),
        (["road", "--length", "-3"], "--length"),
        (["road", "--length", "3 s"], "--length"),
        (["road", "--length", "100", "--dx", "0.5"], "--dx"),
        (["road", "--length", "100", "--seed", "-1"], "--seed"),
    ]:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and opt in err, err


def test_coherence_is_x_k1_of_x():
    """γ = x K1(x), x = 2π n B, against tabulated K1 (Abramowitz & Stegun, Table 9.8)."""
    b = 1.1
    x = np.array([0.0, 1.0, 2.0, 5.0])
    k1 = np.array([np.nan, 0.6019072302, 0.1398658818, 0.004044613445])
    g = isotropic_coherence(x / (2 * math.pi * b), b)
    assert g[0] == 1.0  # x K1(x) -> 1 as x -> 0: the tracks coincide at long wavelengths
    np.testing.assert_allclose(g[1:], x[1:] * k1[1:], rtol=1e-9)
    assert np.all(np.diff(isotropic_coherence(np.linspace(0, 3, 50), b)) < 0)


@pytest.fixture(scope="module")
def rayleigh_batch():
    make = jax.jit(jax.vmap(lambda i, a: iso8608_road(i, length=300.0, dx=DX, amplitudes=a),
                            in_axes=(0, None)), static_argnums=1)
    return make(jnp.arange(64), "rayleigh"), make(jnp.arange(64), "fixed")


def test_rayleigh_amplitudes_psd_on_average_and_wider_spread(rayleigh_batch):
    ray, fixed = rayleigh_batch
    n, amp = road_spectrum("A", 300.0, DX)
    live = amp > 0
    # The coefficients |X_k| / A_k: 1 for Eq. 32; for Rayleigh |X_k|² ~ Exp(1), mean 1.
    power = np.abs(np.fft.rfft(np.asarray(ray.heights), axis=-1) * 2.0 / ray.n_points) ** 2
    ratio = power[..., live] / amp[live] ** 2  # (64, 2, K)
    fixed_power = np.abs(np.fft.rfft(np.asarray(fixed.heights), axis=-1) * 2.0 / ray.n_points)
    np.testing.assert_allclose(fixed_power[..., live] ** 2 / amp[live] ** 2, 1.0, rtol=1e-9)
    # Mean over 128 tracks and ~1700 bins: the ISO level within 2% (sd of the mean 0.2%),
    # and in each octave band within 10% (the sparsest octave has 128 x 3 draws: sd 5%).
    assert abs(ratio.mean() - 1.0) < 0.02
    nk = n[live]
    for lo in 2.0 ** np.arange(np.floor(np.log2(nk[0])), np.log2(nk[-1])):
        sel = (nk >= lo) & (nk < 2 * lo)
        if sel.sum() >= 3:
            assert abs(ratio[..., sel].mean() - 1.0) < 0.1, lo
    # It is a Gaussian process: |X|² exponential (its variance equals its mean squared).
    assert ratio.var() == pytest.approx(1.0, abs=0.05)
    # The RMS over the part a run drives varies from seed to seed far more than Eq. 32's.
    part = slice(0, int(0.8 * ray.n_points))
    spread_ray = np.std(np.sqrt(np.mean(np.asarray(ray.heights)[..., part] ** 2, -1)))
    spread_fix = np.std(np.sqrt(np.mean(np.asarray(fixed.heights)[..., part] ** 2, -1)))
    assert spread_ray > 3 * spread_fix
    # The phases are those of the fixed road: the same seed, only the amplitudes differ.
    ph = np.angle(np.fft.rfft(np.asarray(ray.heights[3]))[..., live])
    ph_fixed = np.angle(np.fft.rfft(np.asarray(fixed.heights[3]))[..., live])
    np.testing.assert_allclose(np.cos(ph - ph_fixed), 1.0, atol=1e-9)


def _smooth(k):
    for p in (2, 3, 5):
        while k % p == 0:
            k //= p
    return k == 1


def test_grid_length_is_five_smooth():
    from hics_jax.inputs._road import grid_points, smooth_length

    for n in (1, 7, 61, 12200, 12289, 99991):
        m = smooth_length(n)
        assert m >= n and _smooth(m) and not any(_smooth(k) for k in range(n, m))
    assert grid_points(610.0, DX) == 12288  # the paper's run: 12200 has the factor 61
    assert iso8608_road(0, length=610.0).n_points == 12288


def test_bad_amplitudes_refused():
    with pytest.raises(InputError, match="amplitudes"):
        iso8608_road(0, length=50.0, amplitudes="gaussian")
