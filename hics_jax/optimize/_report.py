"""Reports of an optimisation run: a history plot (PNG) and a before/after table (Markdown)."""

from __future__ import annotations

from pathlib import Path


def history_plot(payload: dict, path: str | Path) -> Path:
    """Plot the training objective, the penalty and the held-out objective against the step."""
    from matplotlib.figure import Figure  # no pyplot state, no backend switch

    hist = payload["history"]
    fig = Figure(figsize=(6.4, 4.0), dpi=120)
    ax = fig.subplots()
    tr = [(h["step"], h["objective"]) for h in hist if "objective" in h]
    va = [(h["step"], h["val_objective"]) for h in hist if "val_objective" in h]
    pen = [(h["step"], h["penalty"]) for h in hist if h.get("penalty")]
    label = "train objective" if payload.get("method", "adam") == "adam" else "sample objective"
    if tr:
        ax.plot(*zip(*tr, strict=True), ".-", label=label, lw=1)
    if va:
        ax.plot(*zip(*va, strict=True), "o-", label="held-out objective", lw=1.5)
    if pen:
        ax.plot(*zip(*pen, strict=True), "x", label="constraint penalty", ms=4)
    if payload.get("method") == "random":
        best = [(h["step"], h["best"]) for h in hist if "best" in h]
        ax.plot(*zip(*best, strict=True), "-", label="best so far (train)", lw=1.5)
    ax.axhline(1.0, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("step" if payload.get("method", "adam") == "adam" else "sample")
    ax.set_ylabel("objective (baseline = 1)")
    ax.set_title(f"{payload['setup']}: {payload.get('method', 'adam')} on {payload['scenario']}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def _fmt(x: float) -> str:
    return f"{x:.5g}"


def before_after_table(payload: dict) -> str:
    """Markdown: objective and terms (train and held-out), constraints, parameters."""
    lines = [f"## {payload['setup']} ({payload['model']}): before and after", "",
             "| quantity | seeds | before | after | change |", "|---|---|---|---|---|"]
    for which in ("train", "val"):
        ini, fin = payload["initial"][which], payload["final"][which]
        rows = [("objective", ini["objective"], fin["objective"])]
        for sc, t in ini["scenarios"].items():
            f = fin["scenarios"][sc]
            if "lap_time_s" in t:  # the lap-time objective
                rows.append((f"{sc}: mean lap time, s", t["lap_time_s"], f["lap_time_s"]))
                continue
            rows.append((f"{sc}: grip (std Fz / static Fz)", t["grip"], f["grip"]))
            rows.append((f"{sc}: pitch std, mrad", 1e3 * t["pitch_std_rad"],
                         1e3 * f["pitch_std_rad"]))
        for name, a, b in rows:
            ch = f"{100 * (b / a - 1):+.1f}%" if a else "-"
            lines.append(f"| {name} | {which} | {_fmt(a)} | {_fmt(b)} | {ch} |")
    lines += ["", "| constraint | limit | before | after | satisfied after |",
              "|---|---|---|---|---|"]
    for k, c in payload["constraints"]["final"].items():
        c0 = payload["constraints"]["initial"][k]
        lines.append(f"| {k} | {_fmt(c['limit'])} | {_fmt(c0['value'])} | {_fmt(c['value'])} "
                     f"| {'yes' if c['satisfied'] else '**NO**'} |")
    lines += ["", "| parameter | unit | before | after | ratio |", "|---|---|---|---|---|"]
    for n, p in payload["parameters"].items():
        a, b = p["initial"], p["final"]
        if isinstance(a, list):  # area ratios: report the mean
            import numpy as np

            a, b = float(np.mean(a)), float(np.mean(b))
            n = f"{n} (mean)"
        lines.append(f"| {n} | {p['unit']} | {_fmt(a)} | {_fmt(b)} | {b / a:.3f} |")
    return "\n".join(lines) + "\n"


def write_report(payload: dict, folder: str | Path) -> dict[str, str]:
    """Write ``history.png`` and ``before_after.md`` into ``folder``; return their paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    png = history_plot(payload, folder / "history.png")
    md = folder / "before_after.md"
    md.write_text(before_after_table(payload))
    return {"history_png": str(png), "table_md": str(md)}
