"""The like-for-like built-ins: recomputed modes and gradients, and the shipped TOML files
equal to what their functions derive (docs/parameters.md, "Like-for-like setups")."""

import tomllib

import numpy as np
import pytest

import hics_jax
from hics_jax import _registry as registry
from hics_jax._config import BUILTIN_SETUPS, config_dir
from hics_jax.models import modes
from hics_jax.optimize._constraints import roll_gradient
from hics_jax.study import _targets as T


def body(setup):
    """Own modal analysis: the first mode of each body label, (f_n, zeta)."""
    out = {}
    for m in modes(setup):
        out.setdefault(m.label, (m.frequency_hz, m.damping_ratio))
    return {k: out[k] for k in ("bounce", "pitch", "roll")}


@pytest.fixture(scope="module")
def derived():
    return {name: fn() for name, (_, fn, _, _) in T.DERIVED.items()}


def test_matched_his_has_the_passive_cars_body_modes():
    p, h = body(hics_jax.load_setup("bs19-passive")), body(hics_jax.load_setup("bs19-his-matched"))
    for k in p:
        for i in (0, 1):  # frequency and damping ratio, within 1%
            # the roll damper also damps the wheels' roll mode: its miss is split, +-10%
            rel = 0.11 if (k, i) == ("roll", 1) else 0.01
            assert h[k][i] == pytest.approx(p[k][i], rel=rel), (k, i)
    assert float(hics_jax.load_setup("bs19-his-matched").suspension.k_w) == 0.0  # warp free


def test_target_cars_meet_the_targets():
    # T.gradients is roll_gradient and pitch_gradient, compiled once for both cars
    his, passive = (hics_jax.load_setup(n) for n in ("bs19-his-targets", "bs19-passive-targets"))
    for s in (his, passive):
        assert T.gradients(s)[0] == pytest.approx(0.5, rel=1e-6)
        assert body(s)["bounce"][0] == pytest.approx(2.0, rel=1e-6)
    assert T.gradients(his)[1] == pytest.approx(0.75, rel=1e-6)
    # The passive car cannot hold pitch too: its springs are fixed by the bounce target.
    assert T.gradients(passive)[1] > 2.0
    # and the compiled pair is the plain functions
    assert float(roll_gradient(his)) == pytest.approx(T.gradients(his)[0], rel=1e-12)


def test_target_dampings_are_eq30_per_mode():
    s = hics_jax.load_setup("bs19-his-targets")
    m_roll = T.unit_modal_mass(s, "roll")
    v = s.vehicle
    # Roll unit stroke per radian of body roll: (b1 + b2) / (2 MR), by hand.
    assert m_roll == pytest.approx(float(v.I_r) * (2 * 2.0 / (float(v.b1) + float(v.b2))) ** 2)
    c_r = float(registry.get_value(s, "c_r"))
    k_r = float(registry.get_value(s, "k_r"))
    assert c_r == pytest.approx(T.ZETA_TARGET * 2 * np.sqrt(k_r * m_roll), rel=1e-12)


@pytest.mark.slow
def test_shipped_tomls_are_what_the_functions_derive(derived):
    for name, (base, _, keys, _) in T.DERIVED.items():
        assert name in BUILTIN_SETUPS
        raw = tomllib.loads((config_dir() / f"{name}.toml").read_text())
        assert raw["extends"] == base and raw["name"] == name
        shipped = hics_jax.load_setup(name)
        assert (shipped.stops is None) == (name not in T.REALISTIC)
        for k in keys:
            assert float(registry.get_value(shipped, k)) == pytest.approx(
                float(registry.get_value(derived[name], k)), rel=1e-6), (name, k)
    vehicle = config_dir() / "vehicles" / f"{T.REALISTIC_VEHICLE}.toml"
    shipped, fresh = (tomllib.loads(t) for t in (
        vehicle.read_text(), T.realistic_vehicle_toml(derived["fs-realistic-passive"])))
    dz = [float(x["geometry"].pop("dz_pitch").split()[0]) for x in (shipped, fresh)]
    assert dz[0] == pytest.approx(dz[1], rel=1e-6) and shipped == fresh


def test_the_paper_c_r_is_eq30_with_an_n_per_mm_roll_stiffness():
    rows = {r["unit"]: r for r in T.stiffness_reading_table()}
    assert rows["roll"]["zeta_n_per_mm"] == pytest.approx(0.63, rel=0.004)
    c_at_063 = 0.63 * 2 * np.sqrt(587510e3 * 228.0)
    assert 459740.0 / c_at_063 == pytest.approx(1.0, abs=0.0031)
    # no single rule fits the others: their ratios scatter by two orders of magnitude
    assert rows["bounce"]["zeta_n_per_mm"] < 0.01 and rows["pitch"]["zeta_n_per_m"] > 4


# --- like-for-like in every mode, and a car that could be built ----------------------------


def _wheel_targets_by_hand(passive, his):
    """Own check of the wheel modes: each HIS wheel mode's ζ against the passive wheel
    modes' ζ weighted by the MAC of the four wheel coordinates of their shapes."""
    def wheels(m):
        return np.real(np.asarray(m.shape, complex))[3:]

    pw = [(wheels(m), m.damping_ratio) for m in modes(passive) if m.label.startswith("wheel")]
    out = {}
    for m in modes(his):
        if m.label.startswith("wheel"):
            w = wheels(m)
            mac = np.array([(w @ x) ** 2 / ((w @ w) * (x @ x)) for x, _ in pw])
            out.setdefault(m.label, (m.damping_ratio,
                                     float(mac @ [z for _, z in pw]) / mac.sum()))
    return out


@pytest.mark.parametrize("pair", [("bs19-passive", "bs19-his-matched"),
                                  ("fs-realistic-passive", "fs-realistic-his")])
def test_matched_his_wheel_modes_are_damped_like_the_passive_cars(pair):
    p, h = (hics_jax.load_setup(n) for n in pair)
    got = _wheel_targets_by_hand(p, h)
    assert {"wheel_warp", "wheel_roll"} <= set(got)
    for label, (zeta, target) in got.items():
        assert zeta == pytest.approx(target, rel=0.20), (pair, label, zeta, target)
    assert got["wheel_warp"][0] == pytest.approx(got["wheel_warp"][1], rel=1e-5)
    # the paper's c_w = 500 N s/m leaves the warp mode all but undamped
    paper = T._with(h, {"c_w": 500.0}, "x")
    zeta, target = _wheel_targets_by_hand(p, paper)["wheel_warp"]
    assert zeta < 0.3 * target
    # the report agrees with this check, and names what stays different: the shapes
    r = T.like_for_like(p, h)
    for label, (_, target) in got.items():
        assert r["wheel_modes"][label]["target_zeta"] == pytest.approx(target, rel=1e-9)
    assert r["mode_shape_mac"]["roll"] > 0.99
    assert 0.4 < r["mode_shape_mac"]["bounce"] < 0.7  # interconnection moves the body apart


def test_mode_shape_mac_is_mass_weighted_and_one_for_the_same_car():
    p = hics_jax.load_setup("bs19-passive")
    assert T.body_mode_mac(p, p) == {"pitch": 1.0, "bounce": 1.0, "roll": 1.0}
    mass = np.asarray(T.build_model(p).mass)
    a, b = np.eye(7)[0] + 0.1 * np.eye(7)[3], np.eye(7)[0]
    want = (a @ (mass * b)) ** 2 / ((a @ (mass * a)) * (b @ (mass * b)))
    assert T._shape_mac(a, b, mass) == pytest.approx(want, rel=1e-12) and want < 1


def test_realistic_cars_are_buildable():
    p, h = (hics_jax.load_setup(n) for n in T.REALISTIC)
    v = p.vehicle
    assert float(v.h_pc) > 0.05 and float(h.vehicle.h_pc) == float(v.h_pc)  # above ground
    # corner ride frequencies by hand: the wheel rate in series with the tyre
    share = float(v.a2) / (float(v.a1) + float(v.a2))
    for k, kt, m in ((float(p.suspension.k_f), float(v.k_tf), float(v.m) * share / 2),
                     (float(p.suspension.k_r), float(v.k_tr), float(v.m) * (1 - share) / 2)):
        f = np.sqrt(k * kt / (k + kt) / m) / (2 * np.pi)
        assert 3.0 - 1e-9 <= f <= 5.0
    for s in (p, h):
        b = body(s)
        assert 3.0 <= b["bounce"][0] <= 5.0 and 3.0 <= b["pitch"][0] <= 5.0
        assert float(s.suspension.mr_f) == float(s.suspension.mr_r) == 1.0
        st = s.stops
        gaps = [float(getattr(st, f"gap_{k}_{a}")) for k in ("bump", "droop") for a in "fr"]
        assert all(0.025 <= g + float(st.ramp) <= 0.030 + 1e-12 for g in gaps)  # 25-30 mm
        assert float(st.rate_bump_f) > 5 * float(p.suspension.k_r)
    roll, pitch = T.gradients(p)
    assert roll == pytest.approx(0.5, rel=1e-6) and pitch == pytest.approx(0.75, rel=1e-6)
    roll, pitch = T.gradients(h)
    assert roll == pytest.approx(0.5, rel=0.01) and pitch == pytest.approx(0.75, rel=0.06)


@pytest.mark.slow
def test_realistic_cars_stay_within_their_stops_on_the_lap():
    """No wheel passes a bump or droop stop by more than the stop's ramp on the fs-paper
    lap (the suspension travel ``D q`` from the saved histories, checked against the
    engine's own largest compression)."""
    from hics_jax.engine import simulate_setups
    from hics_jax.models import build_model

    cars = [hics_jax.load_setup(n) for n in T.REALISTIC]
    runs = simulate_setups(cars, hics_jax.Lap("fs-paper"), 1, n_save=3000, progress=False)
    for s, r in zip(cars, runs, strict=True):
        assert r.n_failed == 0
        q = np.asarray(r.histories)[:, :, [0, 1, 2, 7, 8, 9, 10]]  # body, then wheels
        d = np.einsum("ij,stj->sti", np.asarray(build_model(s).D), q)
        top = np.array([float(r.metrics[f"travel_{w}_max"][0]) for w in ("FL", "FR", "RL",
                                                                          "RR")])
        np.testing.assert_allclose(d[0].max(axis=0), top, atol=2e-4)
        gb, _, gd, _ = (np.asarray(x) for x in s.stops.per_wheel())
        ramp = float(s.stops.ramp)
        assert np.all(d.max(axis=1) - gb < ramp), s.name
        assert np.all(-d.min(axis=1) - gd < ramp), s.name
        assert d.max() > 0.015  # the lap does load the suspension: braking and downforce


@pytest.mark.parametrize("key, value", [("gap_bump_f", "-0.025 m"), ("gap_droop_r", "0 m"),
                                        ("gap_bump_r", "-0.03 m")])
def test_realistic_car_with_inverted_or_touching_stops_is_refused(tmp_path, capsys, key,
                                                                    value):
    """A bump stop below the droop stop (a negative gap) or one touching the static ride
    height is refused naming the key, in Python and on the command line."""
    from hics_jax.cli import main

    cfg = tmp_path / "bad.toml"
    lines = ['name = "bad"', 'extends = "fs-realistic-passive"', "", "[stops]",
             f'{key} = "{value}"']
    cfg.write_text("\n".join(lines) + "\n")
    with pytest.raises(hics_jax.InputError, match=key):
        hics_jax.load_setup(cfg)
    assert main(["modes", str(cfg)]) == 2
    err = capsys.readouterr().err.strip()
    assert key in err and len(err.splitlines()) == 1
