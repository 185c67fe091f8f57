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
