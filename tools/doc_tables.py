"""The docs' tables that the code can produce, rendered from the code.

A generated block in a Markdown file sits between two markers, on lines of their own, or
inline within one line::

    <!-- generated:modes -->
    ...
    <!-- /generated:modes -->

    the <!-- generated:metric-count -->46<!-- /generated:metric-count --> metrics

Everything between the markers is this script's output; edit the renderer below, not the
block. ``tests/test_doc_tables.py`` fails when a block differs from what the code renders.

    python tools/doc_tables.py            # check: name every stale block, exit status 1
    python tools/doc_tables.py --write    # rewrite the stale blocks in place

It uses only the package's public API (``hics_jax.BUILTIN_SETUPS``, ``load_setup``,
``hics_jax.models.modes``, ``hics_jax.engine.METRICS``), so the modes table lists whatever
built-in setups exist: after a built-in is added, ``--write`` adds its rows. The LLTD tables
of docs/laptime.md come from the results file of ``python benchmarks/laptime_lltd.py``
(its laps take a minute): rerun that, then ``--write``.
"""

from __future__ import annotations

import argparse
import re
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the Markdown files scanned for markers (README.md too, should it ever carry one)
DOC_FILES = (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))
COMMAND = "python tools/doc_tables.py --write"

MARKER = re.compile(r"<!-- generated:(?P<name>[a-z0-9-]+) -->(?P<body>.*?)"
                    r"<!-- /generated:(?P=name) -->", re.S)

# The paper's figures for the two cars of Tables A2 and A3, and why each number is read as
# it is (docs/parameters.md), kept beside the rows they annotate so that a regenerated table
# keeps them. Keyed by (setup, mode label): (the paper's frequency in Hz or None, how the
# paper gives it, the note); "{dev}" in a note is the model's deviation from the paper.
PAPER = {
    ("bs19-passive", "pitch"): (None, '1.9 (listed as "roll")',
                                "read as swapped (see above); soft pitch: springs only"),
    ("bs19-passive", "bounce"): (1.76, "1.76", "{dev}: the paper's figure is the 1-DOF "
                                 "reference design value"),
    ("bs19-passive", "roll"): (None, '5.9 (listed as "pitch")', "the ARBs dominate roll "
                               "stiffness and add no damping, hence the small ζ"),
    ("bs19-passive", "wheel_tramp_front"): (None, "–", "Table A2's \"wrap 1.9 Hz\" has no "
                                            "counterpart: warp is not a body mode"),
    ("bs19-his", "bounce"): (2.5, "2.5", "{dev}"),
    ("bs19-his", "roll"): (None, "5.9", "the heavy roll-unit damping locks wheels to body: "
                           "damped frequency above undamped"),
    ("bs19-his", "pitch"): (3.63, "3.63", "{dev}: the paper's pitch figure is not reproduced "
                            "by its own k_p in N/m"),
    ("bs19-his", "wheel_warp"): (14.44, "14.44", "{dev}: warp is free (k_w = 0), the wheels "
                                 "on their tyres alone"),
    ("bs19-his", "wheel_roll"): (None, "–", "overdamped by c_r = 459,740 N s/m (real roots "
                                 "near −3500 1/s)"),
    ("bs19-his", "wheel_pitch"): (None, "–", "overdamped by c_p"),
}


def _x64() -> None:
    import hics_jax

    hics_jax.enable_x64()  # the modes of the float64 model, as `hics modes` prints them


def _zeta(z: float) -> str:
    return f"{z:#.3g}".rstrip(".")


def _deviation(f: float, paper: float) -> str:
    d = 100.0 * (f / paper - 1.0)
    return f"{d:+.0f}%" if abs(d) >= 1 else f"within {abs(d):.1f}%"


def modes_table() -> str:
    """Every built-in setup's modes (`hics modes SETUP`), one row per mode; setups whose
    modes agree to the printed digits (a ``-linear`` car and its smooth-damper twin: the
    modes take the dampers at their low-speed rates) share their rows."""
    import hics_jax
    from hics_jax.models import modes

    _x64()
    groups: dict[tuple, list[str]] = {}
    for name in hics_jax.BUILTIN_SETUPS:
        setup = hics_jax.load_setup(name)
        rows = tuple((m.label, f"{m.frequency_hz:.2f}",
                      f"{m.damped_frequency_hz:.2f}" if m.damped_frequency_hz else "0",
                      _zeta(m.damping_ratio)) for m in modes(setup))
        groups.setdefault((setup.model, rows), []).append(name)
    lines = ["| setup | mode | f_n [Hz] | f_d [Hz] | ζ | paper [Hz] | note |",
             "|---|---|---:|---:|---:|---|---|"]
    for (_, rows), names in groups.items():
        # the paper's column for the group of a car it gives figures for
        paper_car = next((n for n in names if any(k[0] == n for k in PAPER)), None)
        for i, (mode, fn, fd, z) in enumerate(rows):
            paper, note = "", ""
            if paper_car is not None:
                hz, paper, note = PAPER.get((paper_car, mode), (None, "–", ""))
                if hz is not None:
                    note = note.format(dev=_deviation(float(fn), hz))
            setup_cell = ", ".join(f"`{n}`" for n in names) if i == 0 else ""
            lines.append("| " + " | ".join((setup_cell, mode, fn, fd, z, paper, note)) + " |")
    return "\n".join(lines)


def metric_count() -> str:
    """How many metrics every run reports (``hics_jax.engine.METRICS``)."""
    from hics_jax.engine import METRICS

    return str(len(METRICS))


def metric_list() -> str:
    """Every metric's name, in ``hics_jax.engine.METRICS`` order."""
    from hics_jax.engine import METRICS

    text = (f"The {len(METRICS)} metrics, in `hics_jax.engine.METRICS` order: "
            + ", ".join(f"`{m}`" for m in METRICS) + ".")
    return "\n".join(textwrap.wrap(text, 96, break_on_hyphens=False))


LLTD_RESULTS = ROOT / "benchmarks" / "results" / "laptime_lltd_bs19.json"


def _lltd_table(key: str, car: str, scales: tuple[float, ...], best: float) -> str:
    """One ARB split's LLTD table (docs/laptime.md), from the results file that
    ``python benchmarks/laptime_lltd.py`` writes (its laps take a minute: not rerun here)."""
    import json

    rows = {round(r["scale"], 6): r for r in json.loads(LLTD_RESULTS.read_text())[key]}
    cols = [rows[round(x, 6)] for x in scales]

    def cell(r, text):
        return f"**{text}**" if abs(r["scale"] - best) < 1e-9 else text

    lines = ["| " + " | ".join([f"{car} `arb_f` scale",
                                *(cell(r, f"{r['scale']:.2f}") for r in cols)]) + " |",
             "|" + "---|" * (len(cols) + 1)]
    for label, fmt in (("LLTD front", lambda r: f"{r['lltd_front']:.3f}"),
                       ("base lap, s", lambda r: f"{r['lap_time_s']:.3f}"),
                       ("corners front-limited",
                        lambda r: f"{100 * r['front_limited_share']:.0f}%")):
        lines.append("| " + " | ".join([label, *(cell(r, fmt(r)) for r in cols)]) + " |")
    return "\n".join(lines)


def lltd_paper() -> str:
    """bs19-passive's ARB split against its base lap (the car as built is the optimum)."""
    return _lltd_table("passive_arb_f_split", "bs19-passive",
                       (0.05, 0.35, 0.65, 0.8, 0.95, 1.0, 1.1, 1.25, 1.55), best=1.0)


def lltd_realistic() -> str:
    """fs-realistic-passive's ARB split against its base lap (the optimum at x 1.25)."""
    return _lltd_table("realistic_passive_arb_f_split", "fs-realistic-passive",
                       (0.05, 0.35, 0.65, 0.95, 1.0, 1.1, 1.25, 1.4, 1.55), best=1.25)


def lltd_warp() -> str:
    """Each HIS's LLTD and base lap against its warp stiffness and its roll unit's
    front/rear area split."""
    import json

    data = json.loads(LLTD_RESULTS.read_text())
    lines = None
    for key, car in (("his_warp_roll_split", "bs19-his"),
                     ("realistic_his_warp_roll_split", "fs-realistic-his")):
        for share, rows in data[key].items():
            if lines is None:
                lines = ["| HIS | `k_w` / `k_r` | " + " | ".join(
                    f"roll areas front × {r['scale']:g}, rear × {2 - r['scale']:g}"
                    for r in rows) + " |", "|---|---|" + "---|" * len(rows)]
            lines.append(f"| {car} | {float(share):g} | " + " | ".join(
                f"{r['lltd_front']:.3f}, {r['lap_time_s']:.3f} s" for r in rows) + " |")
    return "\n".join(lines)


COMPARE_RESULTS = ROOT / "benchmarks" / "results" / "laptime_compare_axle.json"
COMPARE_PAIRS = {"paper": "the paper's cars", "matched": "like-for-like body modes",
                 "targets": "both at the paper's targets", "realistic": "the buildable car"}


def _compare_rows():
    import json

    pairs = json.loads(COMPARE_RESULTS.read_text())["pairs"]
    return [(key, note, pairs[key]["payload"]) for key, note in COMPARE_PAIRS.items()
            if key in pairs]


def _signed(x: float) -> str:
    return f"{x:+.3f}".replace("-", "−")


def _ci(lo: float, hi: float) -> str:
    return f"[{_signed(lo)}, {_signed(hi)}]"


def lap_compare_axle() -> str:
    """``hics compare A B --metric lap_time --model axle --segment-mean`` for the four pairs,
    from the results file of ``python benchmarks/laptime_compare.py`` (not rerun here)."""
    lines = ["| pair (A → B) | base lap A / B, s | lap A, s | lap B, s | B − A, s | 95% CI, s "
             "| the ride costs A / B, s | Monte Carlos A / B |",
             "|---|---|---|---|---|---|---|---|"]
    for _, note, p in _compare_rows():
        m, base, it = p["metrics"]["lap_time"], p["base_lap_time_s"], p["iterations"]
        cost = (m["a_mean"] - base["a"], m["b_mean"] - base["b"])
        lines.append(
            f"| {p['a']} → {p['b']} ({note}) | {base['a']:.3f} / {base['b']:.3f} "
            f"| {m['a_mean']:.3f} | {m['b_mean']:.3f} | {_signed(m['diff_mean'])} "
            f"| {_ci(*m['diff_ci95'])} | {cost[0]:.3f} / {cost[1]:.3f} | {it['a']} / {it['b']} |")
    return "\n".join(lines)


def lap_compare_axle_losses() -> str:
    """Where each pair's time goes on the axle-limited lap (the same results file)."""
    terms = ("load_transfer", "load_variation", "contact_loss", "aero")
    lines = ["| pair (A / B) | " + " | ".join(t.replace("_", " ") for t in terms) + " |",
             "|---|" + "---|" * len(terms)]
    for _, _, p in _compare_rows():
        b = p["breakdown_s"]
        lines.append(f"| {p['a']} / {p['b']} | " + " | ".join(
            f"{b['a'][t]:.3f} / {b['b'][t]:.3f}" for t in terms) + " |")
    return "\n".join(lines)


ANDERSON_RESULTS = ROOT / "benchmarks" / "results" / "laptime_axle_anderson_mixing.json"


def lap_anderson() -> str:
    """Ride Monte Carlos to the axle lap's fixed point per car, coupling and Anderson
    setting, from the results file of ``python benchmarks/laptime_anderson.py``."""
    import json

    rows = json.loads(ANDERSON_RESULTS.read_text())["rows"]
    settings = sorted({(r["memory"], r["relaxation"]) for r in rows},
                      key=lambda mb: (mb[1], -mb[0]))
    cars = list(dict.fromkeys(r["car"] for r in rows))
    by = {(r["car"], r["coupling"], r["memory"], r["relaxation"]): r for r in rows}

    def cell(r):
        if r is None:
            return "–"
        return f"{r['iterations']}" if r["converged"] else "not in 20"

    head = [f"{c}, m {m}, β {b:g}" for c in ("segment", "interval") for m, b in settings]
    lines = ["| car | " + " | ".join(head).replace("segment,", "per segment,")
             .replace("interval,", "per interval,") + " |",
             "|---|" + "---|" * len(head)]
    for car in cars:
        lines.append(f"| {car} | " + " | ".join(
            cell(by.get((car, c, m, b))) for c in ("segment", "interval")
            for m, b in settings) + " |")
    return "\n".join(lines)


RENDERERS: dict[str, Callable[[], str]] = {
    "lap-anderson": lap_anderson,
    "lap-compare-axle": lap_compare_axle,
    "lap-compare-axle-losses": lap_compare_axle_losses,
    "modes": modes_table,
    "metric-count": metric_count,
    "metrics": metric_list,
    "lltd-paper": lltd_paper,
    "lltd-realistic": lltd_realistic,
    "lltd-warp": lltd_warp,
}


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def rendered(text: str, path: Path, cache: dict[str, str]) -> str:
    """``text`` with every generated block replaced by what its renderer gives now."""

    def fill(m: re.Match) -> str:
        name = m["name"]
        if name not in RENDERERS:
            raise SystemExit(f"{_rel(path)}: unknown generated block {name!r} "
                             f"(known: {', '.join(RENDERERS)})")
        if name not in cache:
            cache[name] = RENDERERS[name]()
        body = cache[name]
        inline = "\n" not in m["body"]
        body = body if inline else f"\n{body}\n"
        return f"<!-- generated:{name} -->{body}<!-- /generated:{name} -->"

    return MARKER.sub(fill, text)


def blocks(text: str) -> list[str]:
    return [m["name"] for m in MARKER.finditer(text)]


def stale(files=DOC_FILES) -> list[tuple[Path, list[str]]]:
    """The files whose generated blocks differ from the code's rendering, with the stale
    blocks' names."""
    cache: dict[str, str] = {}
    out = []
    for path in files:
        text = path.read_text()
        old = list(MARKER.finditer(text))
        if not old:
            continue
        new = list(MARKER.finditer(rendered(text, path, cache)))
        names = [o["name"] for o, n in zip(old, new, strict=True) if o[0] != n[0]]
        if names:
            out.append((path, list(dict.fromkeys(names))))
    return out


def write(files=DOC_FILES) -> list[Path]:
    cache: dict[str, str] = {}
    changed = []
    for path in files:
        text = path.read_text()
        new = rendered(text, path, cache)
        if new != text:
            path.write_text(new)
            changed.append(path)
    return changed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="rewrite the stale blocks in place")
    args = ap.parse_args(argv)
    if args.write:
        for path in write():
            print(f"wrote {_rel(path)}")
        return 0
    bad = stale()
    for path, names in bad:
        print(f"{_rel(path)}: stale generated block(s) {', '.join(names)}; "
              f"run `{COMMAND}`", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
