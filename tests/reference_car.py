"""An independent reference for the contact metrics: the passive car's equations written
out again in numpy (from the potential energy, not from hics_jax.models) and integrated by
scipy's DOP853 with the lift-off and landing times found as events.

Only the road (its grid of heights and slopes, interpolated by scipy's own cubic Hermite)
and the setup's numbers come from hics_jax. Linear dampers (the ``-linear`` setups), no
tyre damping, constant speed; ``contact="linear"`` or ``"unilateral"`` (exact max(0, .)).
"""

import itertools

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline

GRAVITY = 9.80665


def matrices(setup, body_gravity=True):
    """M, K (suspension and gravity terms only, tyres apart), C, D, static loads F0, k_t."""
    v, s = setup.vehicle, setup.suspension
    f = float
    a1, a2, b1, b2 = f(v.a1), f(v.a2), f(v.b1), f(v.b2)
    g = np.array([[1, b1, -a1], [1, -b1, -a1], [1, b2, a2], [1, -b2, a2]])
    d = np.hstack([-g, np.eye(4)])  # compression d = x_w - z
    kd = np.diag([f(s.k_f), f(s.k_f), f(s.k_r), f(s.k_r)])
    pair = np.array([[1.0, -1.0], [-1.0, 1.0]])
    kd[:2, :2] += f(s.arb_f) / (4 * b1**2) * pair
    kd[2:, 2:] += f(s.arb_r) / (4 * b2**2) * pair
    k = d.T @ kd @ d
    m = f(v.m)
    if body_gravity:
        k[1, 1] -= m * GRAVITY * f(v.dz_roll)
        k[2, 2] -= m * GRAVITY * f(v.dz_pitch)
    cw = np.array([f(s.damper_f.rate) / f(s.mr_f) ** 2] * 2
                  + [f(s.damper_r.rate) / f(s.mr_r) ** 2] * 2)
    c = d.T @ np.diag(cw) @ d
    mass = np.array([m, f(v.I_xx) + m * f(v.dz_roll) ** 2, f(v.I_yy) + m * f(v.dz_pitch) ** 2,
                     f(v.m_f), f(v.m_f), f(v.m_r), f(v.m_r)])
    share = a2 / (a1 + a2)
    f0 = GRAVITY * np.array([m * share / 2 + f(v.m_f)] * 2 + [m * (1 - share) / 2 + f(v.m_r)] * 2)
    kt = np.array([f(v.k_tf)] * 2 + [f(v.k_tr)] * 2)
    return mass, k, c, d, f0, kt


def run(setup, road, speed, duration, contact, rtol=1e-10):
    """Integrate; return (lifted fraction per wheel, min total tyre load per wheel)."""
    mass, k, c, _, f0, kt = matrices(setup, setup.body_gravity)
    v = setup.vehicle
    wb = float(v.a1 + v.a2)
    fz = 0.5 * float(v.rho * v.A_f * v.C_L) * speed**2
    ff = float(v.aero_front_share) * fz
    q_load = np.array([-fz, 0.0, float(v.a1) * ff - float(v.a2) * (fz - ff), 0, 0, 0, 0])
    h, sl = np.asarray(road.heights), np.asarray(road.slopes)
    xs = road.s0 + road.dx * np.arange(h.shape[1])
    spl = [CubicHermiteSpline(xs, h[j], sl[j]) for j in range(2)]

    def y_at(t):
        s = speed * t
        yf = [spl[0](s + wb), spl[1](s + wb)]
        yr = [spl[0](s), spl[1](s)]
        return np.array(yf + yr)

    def rhs(t, x):
        q, qd = x[:7], x[7:]
        load = f0 + kt * (y_at(t) - q[3:])
        tyre = load if contact == "linear" else np.maximum(load, 0.0)
        force = -k @ q - c @ qd + q_load
        force[3:] += tyre - f0
        return np.concatenate([qd, force / mass])

    # static equilibrium on the road at t = 0 (all tyres in contact, linear)
    kfull = k.copy()
    kfull[3:, 3:] += np.diag(kt)
    rhs0 = q_load.copy()
    rhs0[3:] += kt * y_at(0.0)
    x0 = np.concatenate([np.linalg.solve(kfull, rhs0), np.zeros(7)])

    def margin(i):
        def ev(t, x):
            return f0[i] + kt[i] * (y_at(t)[i] - x[3 + i])
        return ev

    events = [margin(i) for i in range(4)]
    sol = solve_ivp(rhs, (0.0, duration), x0, method="DOP853", rtol=rtol, atol=1e-12,
                    events=events, dense_output=True, max_step=1e-3)
    lifted = np.zeros(4)
    for i in range(4):
        cross = np.sort(sol.t_events[i])
        bounds = np.concatenate([[0.0], cross, [duration]])
        for a, b in itertools.pairwise(bounds):
            mid = 0.5 * (a + b)
            if events[i](mid, sol.sol(mid)) < 0:
                lifted[i] += b - a
    # minimum total load on a fine grid of the dense output
    tt = np.linspace(0.0, duration, int(duration / 2e-4) + 1)
    xx = sol.sol(tt)
    y = np.stack([y_at(t) for t in tt], axis=1)
    load = f0[:, None] + kt[:, None] * (y - xx[3:7])
    if contact != "linear":
        load = np.maximum(load, 0.0)
    return lifted / duration, load.min(axis=1)
