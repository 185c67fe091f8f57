"""Frequency-response and mode-shape figures of the linearised models.

Both are drawn from the existing linear analysis, :func:`hics_jax.models.frequency_response`
and :func:`hics_jax.models.modes` (dampers at their low-speed rates), so the figures and the
``hics modes`` table are of one model.

Transmissibilities, from a road height ``ŷ_j`` under wheel ``j`` alone (the others still):

- body: bounce ``x̂ / ŷ_j`` (m/m), roll and pitch ``φ̂ / ŷ_j``, ``θ̂ / ŷ_j`` (rad/m);
- wheel-road: ``(x̂_j - ŷ_j) / ŷ_j``, the tyre deflection at the same wheel (m/m);
- tyre load: ``(k_t + iω c_t)(ŷ_j - x̂_j) / ŷ_j`` at the same wheel (N/m).

They are the moduli of the receptance ``H(ω)`` (``q̂ = H ŷ``) over 0.5–30 Hz.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..models import WHEELS

FRF_OUTPUTS = ("bounce", "roll", "pitch", "wheel_road", "tyre_load")
FRF_UNITS = {"bounce": "m/m", "roll": "rad/m", "pitch": "rad/m", "wheel_road": "m/m",
             "tyre_load": "N/m"}
BAND_HZ = (0.5, 30.0)


@dataclass(frozen=True)
class Transmissibility:
    """``|output / road height|`` per output and input wheel.

    Attributes:
        setup: the setup's name.
        f: ``(F,)`` frequencies, Hz.
        gains: ``{output: (F, 4)}`` moduli; column ``j`` is the input under wheel ``j``
            (for ``wheel_road`` and ``tyre_load``, the response at that same wheel).
        modes: the setup's :class:`~hics_jax.models.Mode` list.
    """

    setup: str
    f: np.ndarray
    gains: dict
    modes: tuple

    def peaks(self) -> dict:
        """Frequency of the largest gain of each output and wheel, Hz.

        Example:
            >>> import hics_jax
            >>> tr = transmissibility(hics_jax.load_setup("bs19-passive"))
            >>> pk = tr.peaks()
            >>> 1.0 < pk["bounce"]["FL"] < 3.0, 5.5 < pk["roll"]["FL"] < 6.5  # roll mode 6.05 Hz
            (True, True)
        """
        return {
            name: {w: float(self.f[int(np.argmax(g[:, j]))]) for j, w in enumerate(WHEELS)}
            for name, g in self.gains.items()
        }


def transmissibility(setup, f=None) -> Transmissibility:
    """Road-to-output transmissibilities of ``setup`` (module docstring).

    Args:
        setup: a Setup.
        f: frequencies, Hz (default 400 log-spaced points over 0.5–30 Hz).

    Example:
        >>> import hics_jax
        >>> tr = transmissibility(hics_jax.load_setup("bs19-passive"), f=np.array([0.01, 1.0]))
        >>> round(float(tr.gains["bounce"][0].sum()), 3)  # quasi-static: 4 wheels lift it 1 m
        1.0
    """
    import jax.numpy as jnp

    from ..models import build_model, frequency_response, modes

    f = np.geomspace(*BAND_HZ, 400) if f is None else np.asarray(f, float)
    model = build_model(setup)
    omega = 2.0 * np.pi * f
    h = np.asarray(frequency_response(model, jnp.asarray(omega)))  # (F, 7, 4)
    kt, ct = np.asarray(model.k_tyre), np.asarray(model.c_tyre)
    diag = np.stack([h[:, 3 + j, j] for j in range(4)], axis=1)  # x̂_j / ŷ_j
    gains = {
        "bounce": np.abs(h[:, 0, :]),
        "roll": np.abs(h[:, 1, :]),
        "pitch": np.abs(h[:, 2, :]),
        "wheel_road": np.abs(diag - 1.0),
        "tyre_load": np.abs((kt[None, :] + 1j * omega[:, None] * ct[None, :]) * (1.0 - diag)),
    }
    return Transmissibility(setup=setup.name, f=f, gains=gains, modes=tuple(modes(setup)))


_YLABEL = {
    "bounce": "bounce / road [m/m]",
    "roll": "roll / road [deg/m]",
    "pitch": "pitch / road [deg/m]",
    "wheel_road": "tyre deflection / road [m/m]",
    "tyre_load": "tyre load / road [kN/m]",
}
_SCALE = {"roll": np.degrees(1.0), "pitch": np.degrees(1.0), "tyre_load": 1e-3}


def plot_frf(results, path, outputs=FRF_OUTPUTS):
    """One row per output, one column per input wheel; every setup overlaid; modes marked.

    Each setup's modal frequencies (undamped, :func:`~hics_jax.models.modes`) are vertical
    lines in its colour: solid for body modes, dotted for wheel modes.

    Example:
        >>> import tempfile, pathlib, hics_jax
        >>> tr = transmissibility(hics_jax.load_setup("bs19-his"), f=np.geomspace(0.5, 30, 50))
        >>> p = plot_frf([tr], pathlib.Path(tempfile.mkdtemp()) / "frf.png", ("bounce",))
        >>> p.suffix, p.stat().st_size > 0
        ('.png', True)
    """
    from .._plotting import new_figure as _figure
    from .._plotting import save_figure as _save

    results = list(results)
    fig = _figure(12, 2.1 * len(outputs) + 0.8)
    axes = np.atleast_2d(fig.subplots(len(outputs), 4, sharex=True, squeeze=False))
    for k, tr in enumerate(results):
        col = f"C{k}"
        for r, name in enumerate(outputs):
            for j, w in enumerate(WHEELS):
                ax = axes[r, j]
                ax.loglog(tr.f, _SCALE.get(name, 1.0) * tr.gains[name][:, j], color=col, lw=1.2,
                          label=tr.setup if (r == 0 and j == 0) else None)
                for m in tr.modes:
                    body = not m.label.startswith("wheel")
                    ax.axvline(m.frequency_hz, color=col, lw=0.6 if body else 0.5,
                               ls="-" if body else ":", alpha=0.45)
                if k == 0:
                    ax.grid(True, which="both", alpha=0.25)
                    if r == 0:
                        ax.set_title(f"road under {w}", fontsize=10)
                    if j == 0:
                        ax.set_ylabel(_YLABEL[name], fontsize=8)
                    if r == len(outputs) - 1:
                        ax.set_xlabel("f [Hz]")
    # Name each body mode once, on the top-left panel, for the first setup.
    ax0 = axes[0, 0]
    for m in results[0].modes:
        if not m.label.startswith("wheel"):
            ax0.text(m.frequency_hz, 0.98, m.label, transform=ax0.get_xaxis_transform(),
                     rotation=90, va="top", ha="right", fontsize=7, color="C0")
    axes[0, 0].set_xlim(results[0].f[0], results[0].f[-1])
    ax0.legend(loc="lower left", fontsize=8)
    fig.suptitle("Road-to-response transmissibility of the linearised model (dampers at "
                 "low-speed rates); lines: modal frequencies (solid body, dotted wheel)",
                 fontsize=10)
    return _save(fig, path, dpi=80)


def _mode_geometry(setup, mode):
    """Corner and wheel displacements (m, unscaled) of a mode shape: z (4,), x_wheel (4,)."""
    from ..models import corner_matrix

    g = np.asarray(corner_matrix(setup.vehicle), float)
    shape = np.asarray(mode.shape, float)
    return g @ shape[:3], shape[3:]


def plot_modes(setup, path, amplitude: float = 0.12):
    """Each mode drawn on a side view and a front view of the car, frequency and ζ in titles.

    The mode shape (body bounce, roll, pitch and the four wheel heights) is turned into
    vertical displacements of the body's four corners and of the wheels, scaled so that the
    largest is ``amplitude`` m on the drawing; the grey outline is the car at rest. The side
    view shows the left side (front to the right); the front view is seen from ahead, so the
    car's left is on the right of the panel (labelled).

    Example:
        >>> import tempfile, pathlib, hics_jax
        >>> p = plot_modes(hics_jax.load_setup("bs19-passive"),
        ...                pathlib.Path(tempfile.mkdtemp()) / "modes.png")
        >>> p.suffix, p.stat().st_size > 0
        ('.png', True)
    """
    from .._plotting import new_figure as _figure
    from .._plotting import save_figure as _save
    from ..models import modes

    veh = setup.vehicle
    a1, a2 = float(veh.a1), float(veh.a2)
    b1, b2 = float(veh.b1), float(veh.b2)
    r_wheel, h_body = 0.23, 0.45  # drawing sizes, m (not model parameters)
    ms = modes(setup)
    fig = _figure(10, 1.9 * len(ms) + 0.6)
    axes = fig.subplots(len(ms), 2, squeeze=False,
                        gridspec_kw={"width_ratios": [a1 + a2 + 1.0, 2 * max(b1, b2) + 1.0]})
    for i, m in enumerate(ms):
        z, xw = _mode_geometry(setup, m)
        scale = amplitude / max(np.max(np.abs(z)), np.max(np.abs(xw)), 1e-12)
        z, xw = scale * z, scale * xw
        title = (f"{i + 1}. {m.label}: f = {m.frequency_hz:.2f} Hz, "
                 f"ζ = {m.damping_ratio:.3g}")
        # Side view: longitudinal position (front +a1, rear -a2), left side solid.
        ax = axes[i, 0]
        xs = np.array([-a2, a1])
        ax.plot(xs, [h_body, h_body], color="0.75", lw=3)
        for j, xp in ((2, -a2), (0, a1)):  # RL, FL
            ax.add_patch(_circle((xp, r_wheel), r_wheel, "0.8", ls="-"))
            ax.add_patch(_circle((xp, r_wheel + xw[j]), r_wheel, "C0", ls="-"))
        for j, xp in ((3, -a2), (1, a1)):  # RR, FR behind, dashed
            ax.add_patch(_circle((xp, r_wheel + xw[j]), r_wheel, "C1", ls="--"))
        ax.plot(xs, h_body + np.array([z[2], z[0]]), color="C0", lw=3, label="left")
        ax.plot(xs, h_body + np.array([z[3], z[1]]), color="C1", lw=1.5, ls="--", label="right")
        ax.text(a1, h_body + 0.2, "front", ha="center", fontsize=7, color="0.4")
        ax.set_title(f"side view: {title}", fontsize=9)
        _frame(ax, (-a2 - 0.5, a1 + 0.5))
        if i == 0:
            ax.legend(loc="lower center", fontsize=7, ncol=2)
        # Front view from ahead: the car's left (+b) drawn on the right.
        ax = axes[i, 1]
        b = max(b1, b2)
        ax.plot([-b, b], [h_body, h_body], color="0.75", lw=3)
        ax.plot([-b1, b1], h_body + np.array([z[1], z[0]]), color="C0", lw=3, label="front axle")
        ax.plot([-b2, b2], h_body + np.array([z[3], z[2]]), color="C2", lw=1.5, ls="--",
                label="rear axle")
        for j, yp in ((0, b1), (1, -b1)):
            ax.add_patch(_circle((yp, r_wheel), r_wheel, "0.8", ls="-"))
            ax.add_patch(_circle((yp, r_wheel + xw[j]), r_wheel, "C0", ls="-"))
        for j, yp in ((2, b2), (3, -b2)):
            ax.add_patch(_circle((yp, r_wheel + xw[j]), r_wheel, "C2", ls="--"))
        ax.text(b, h_body + 0.2, "L", ha="center", fontsize=8, color="0.4")
        ax.text(-b, h_body + 0.2, "R", ha="center", fontsize=8, color="0.4")
        ax.set_title(f"front view: {title}", fontsize=9)
        _frame(ax, (-b - 0.5, b + 0.5))
        if i == 0:
            ax.legend(loc="lower center", fontsize=7, ncol=2)
    fig.suptitle(f"{setup.name}: mode shapes of the linearised model (largest displacement "
                 f"drawn {1e3 * amplitude:g} mm; grey: at rest)", fontsize=10)
    return _save(fig, path, dpi=72)


def _circle(xy, r, colour, ls):
    from matplotlib.patches import Circle

    return Circle(xy, r, fill=False, ec=colour, lw=1.2, ls=ls)


def _frame(ax, xlim):
    ax.set_xlim(*xlim)
    ax.set_ylim(-0.15, 0.85)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.axhline(0.0, color="0.6", lw=0.8)
