"""Figures of the reproduction (the paper's Figs 4–29 and A1–A5).

Built on ``matplotlib.figure.Figure`` (no pyplot state, no backend switch), so importing the
study never changes how a user's own plots display.
"""

from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import numpy as np
from matplotlib.figure import Figure

from .._stats import mean_interval
from ..engine import OUTPUTS
from ..models import damper_force, damper_force_exact

COLORS = {"passive": "tab:blue", "his": "tab:red"}
LABELS = {"passive": "passive + ARBs", "his": "HIS (Smith–Walker)"}
_IDX = {name: i for i, name in enumerate(OUTPUTS)}


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path


def _subplots(nrows: int, ncols: int, figsize, **kw):
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kw)


def plot_time_responses(histories: dict, times: np.ndarray, path: Path, title: str) -> Path:
    """Bounce, roll, pitch, FL wheel relative to the road and absolute, one seed, both models
    (Figs 11–15 at constant speed, 21–25 on the lap)."""
    panels = [
        ("bounce", 1e3, "bounce [mm]"),
        ("roll", 180 / np.pi, "roll [deg]"),
        ("pitch", 180 / np.pi, "pitch [deg]"),
        ("wheel_road_FL", 1e3, "FL wheel − road [mm]"),
        ("wheel_abs_FL", 1e3, "FL wheel [mm]"),
    ]
    fig, axes = _subplots(len(panels), 1, figsize=(10, 11), sharex=True)
    for ax, (name, scale, label) in zip(axes, panels, strict=True):
        for model, h in histories.items():
            ax.plot(times, scale * h[:, _IDX[name]], lw=0.7, color=COLORS[model],
                    label=LABELS[model])
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def plot_rms_over_seeds(per_seed: dict, path: Path, title: str) -> Path:
    """Per-seed RMS of bounce, roll, pitch and FL wheel − road, both models (Figs 16–19,
    26–29), with the seed means and their 95% CIs."""
    panels = [("bounce_rms", 1e3, "bounce RMS [mm]"), ("roll_rms", 180 / np.pi, "roll RMS [deg]"),
              ("pitch_rms", 180 / np.pi, "pitch RMS [deg]"),
              ("wheel_road_FL_rms", 1e3, "FL wheel − road RMS [mm]")]
    fig, axes = _subplots(2, 2, figsize=(11, 7))
    for ax, (name, scale, label) in zip(axes.ravel(), panels, strict=True):
        for model, m in per_seed.items():
            x = scale * np.asarray(m[name])
            seeds = np.arange(x.size)
            ax.plot(seeds, x, ".", ms=3 if x.size > 50 else 6, color=COLORS[model],
                    label=LABELS[model], alpha=0.6)
            m = mean_interval(x)
            ax.axhline(m.estimate, color=COLORS[model], lw=1)
            ax.axhspan(m.lo, m.hi, color=COLORS[model], alpha=0.15)
        ax.set_title(label)
        ax.set_xlabel("seed")
        ax.grid(alpha=0.3)
    axes[0, 0].legend()
    fig.suptitle(title)
    return _save(fig, path)


def plot_delay(times: np.ndarray, history: np.ndarray, path: Path) -> Path:
    """Road height under the front-left and rear-left wheels in the lap (Fig 20): the rear
    sees the same road one wheelbase later, so its delay is wheelbase / v(t)."""
    fig, ax = _subplots(1, 1, figsize=(10, 3.5))
    ax.plot(times, 1e3 * history[:, 15], lw=0.8, label="road under FL")
    ax.plot(times, 1e3 * history[:, 17], lw=0.8, label="road under RL")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("road height [mm]")
    ax.legend()
    ax.grid(alpha=0.3)
    ax.set_title("front/rear delay on the lap (varying speed)")
    return _save(fig, path)


def plot_dampers(setups: dict, path: Path) -> Path:
    """Force–velocity curves of every damper, exact and smooth (Figs A1–A5)."""
    passive, his = setups["passive"].suspension, setups["his"].suspension
    items = [("passive front (piston)", passive.damper_f),
             ("passive rear (piston)", passive.damper_r),
             ("HIS bounce unit", his.damper_b), ("HIS roll unit", his.damper_r),
             ("HIS pitch unit", his.damper_p), ("HIS warp unit", his.damper_w)]
    fig, axes = _subplots(2, 3, figsize=(13, 7))
    for ax, (label, d) in zip(axes.ravel(), items, strict=True):
        v = jnp.linspace(-3 * float(d.knee), 3 * float(d.knee), 601)
        ax.plot(v, damper_force_exact(d, v), "k-", lw=1.2, label="Eq. 29 exact")
        if d.law == "smooth":
            ax.plot(v, damper_force(d, v), "r--", lw=1, label=f"smooth, ε = {float(d.smoothing):g}")
        ax.axvline(float(d.knee), color="0.6", lw=0.6)
        ax.axvline(-float(d.knee), color="0.6", lw=0.6)
        ax.set_title(label)
        ax.set_xlabel("piston / unit velocity [m/s] (compression +)")
        ax.set_ylabel("force [N]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend()
    return _save(fig, path)
