"""The corner-by-corner figure: where the lap time goes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._coupling import LapTimeResult


def plot_time_loss(res: LapTimeResult, path: str | Path) -> Path:
    """Speed of the base and coupled laps over distance, and the time lost per segment.

    Returns:
        The path written (PNG), atomically.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._io import atomic_write_bytes

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True,
                                   gridspec_kw={"height_ratios": [2, 1]})
    ax1.plot(res.s_m, res.v_base, label=f"base lap {res.base_lap_time_s:.3f} s", lw=1.2)
    ax1.plot(res.s_m, res.v_lap, label=f"ride fed back {res.expected_lap_time_s:.3f} s", lw=1.2)
    ax1.set_ylabel("speed, m/s")
    ax1.legend(loc="lower right")
    ax1.set_title(f"{res.setup} on {res.track}: where the time goes")
    ends = np.array([s["end_m"] for s in res.segments])
    starts = np.concatenate([[0.0], ends[:-1]])
    loss = np.array([s["loss_s"] for s in res.segments])
    ax2.bar(0.5 * (starts + ends), 1e3 * loss, width=0.9 * (ends - starts), color="tab:red")
    for x in ends:
        ax1.axvline(x, color="0.85", lw=0.6)
    ax2.set_ylabel("time lost, ms")
    ax2.set_xlabel("distance, m")
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def plot_lltd(curves: dict[str, list[dict]], path: str | Path) -> Path:
    """Base lap time against the front share of the lateral load transfer (LLTD), one line
    per curve of :func:`~hics_jax.laptime.lltd_curve`, with each curve's fastest point.

    Returns:
        The path written (PNG), atomically.
    """
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._io import atomic_write_bytes

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for label, rows in curves.items():
        x = np.array([r["lltd_front"] for r in rows])
        y = np.array([r["lap_time_s"] for r in rows])
        ax.plot(x, y, "o-", label=label, lw=1.2, ms=4)
        i = int(np.argmin(y))
        ax.annotate(f"{y[i]:.3f} s", (x[i], y[i]), textcoords="offset points", xytext=(0, -14),
                    ha="center", fontsize=8)
    ax.set_xlabel("front share of the lateral load transfer (LLTD)")
    ax.set_ylabel("axle-limited base lap, s")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path
