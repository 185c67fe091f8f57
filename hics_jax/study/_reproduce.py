"""``hics reproduce``: the paper's whole Section 3 study, with its figures and claims."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import jax
import numpy as np

from .._config import load_setup
from .._errors import InputError
from .._io import atomic_write, atomic_write_text
from .._stats import mean_interval, summarize
from ..engine import METRICS, OUTPUTS, PILOT_SEEDS, UNITS, RoadSpec, simulate_setups
from ..inputs import (
    ConstantSpeed,
    Lap,
    PointMass,
    iso8608_road,
    plot_ggv,
    plot_lap,
    plot_road,
    simulate_lap,
)
from ..models import corner_matrix, modes
from ._claims import claims_markdown, evaluate_claims
from ._figures import plot_dampers, plot_delay, plot_rms_over_seeds, plot_time_responses

SETUPS = {"passive": "bs19-passive", "his": "bs19-his"}
# The like-for-like pairs (docs/parameters.md): the same study, claims only.
LIKE_FOR_LIKE = {"matched": {"passive": "bs19-passive", "his": "bs19-his-matched"},
                 "targets": {"passive": "bs19-passive-targets", "his": "bs19-his-targets"},
                 # a car that could be built (docs/parameters.md), matched in all its modes
                 "realistic": {"passive": "fs-realistic-passive", "his": "fs-realistic-his"}}
# Paper's Tables A2/A3, with docs/parameters.md's reading of the swapped roll/pitch of Table A2.
PAPER_MODES = {
    "passive": {"bounce": 1.76, "roll": 5.9, "pitch": 1.9, "warp": 1.9},
    "his": {"bounce": 2.5, "roll": 5.9, "pitch": 3.63, "warp": 14.44},
}


def _scenarios():
    return {"constant": ConstantSpeed(), "lap": Lap("fs-paper")}


def _log(msg: str, quiet: bool) -> None:
    if not quiet:
        import sys

        sys.stderr.write(f"[reproduce] {msg}\n")


def _metrics_table(per_seed: dict, scen: str) -> list[dict]:
    rows = []
    for k in METRICS:
        row = {"metric": k, "unit": UNITS[k.rsplit("_", 1)[0]]}
        for model in ("passive", "his"):
            x = np.asarray(per_seed[(scen, model)][k], float)
            m = mean_interval(x)
            row[f"{model}_mean"] = m.estimate
            row[f"{model}_ci95_lo"] = m.lo
            row[f"{model}_ci95_hi"] = m.hi
            row[f"{model}_seed_std"] = float(x.std(ddof=1)) if x.size > 1 else float("nan")
        # a metric that is 0 on the passive car (no bump stop, never lifted) has no ratio
        row["his_over_passive"] = (row["his_mean"] / row["passive_mean"]
                                   if row["passive_mean"] != 0 else float("nan"))
        rows.append(row)
    return rows


def _write_csv(rows: list[dict], path: Path) -> Path:
    with atomic_write(path, newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


def _md_table(rows: list[dict], cols: list[str], fmt: dict | None = None) -> str:
    fmt = fmt or {}
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        out.append("| " + " | ".join(fmt.get(c, "{}").format(r[c]) if not isinstance(r[c], str)
                                     else r[c] for c in cols) + " |")
    return "\n".join(out)


def _contact_text(setup) -> str:
    """How the setup's tyres meet the road, in words, for the report."""
    t = setup.tyre
    damping = float(setup.vehicle.c_tf)
    if t.contact == "linear":
        law = "linear (bilateral, the paper's reading: a tyre may pull)"
    elif t.law == "smooth":
        law = f"unilateral, smooth law (w = {float(t.width):g} N)"
    else:
        law = "unilateral, exact max(0, F)"
    return f"{law}, tyre damping {damping:g} N s/m"


def _modal_rows(setups) -> list[dict]:
    rows = []
    for model, setup in setups.items():
        for m in modes(setup):
            body = m.label if m.label in ("bounce", "pitch", "roll") else (
                "warp" if m.label == "wheel_warp" and model == "his" else None)
            paper = PAPER_MODES[model].get(body) if body else None
            rows.append({
                "model": model, "mode": m.label, "frequency_hz": m.frequency_hz,
                "damped_frequency_hz": m.damped_frequency_hz, "damping_ratio": m.damping_ratio,
                "paper_hz": paper if paper is not None else "",
            })
    return rows


def reproduce(out: str | Path = "reproduce_out", n_seeds: int = 20, quiet: bool = False,
              like_for_like: bool = True, sensitivity: str | Path | None = None) -> dict:
    """Run the paper's study and write figures, tables, claims and results to ``out``.

    The study is described in docs/reproduction.md. Both built-ins (``bs19-passive``,
    ``bs19-his``, smooth dampers) on both scenarios (25 m/s for 24 s; the ``fs-paper`` lap),
    class A roads, seeds ``0 … n_seeds-1``.

    Args:
        out: the output folder.
        n_seeds: road seeds per run.
        quiet: no progress on stderr.
        like_for_like: also judge the claims on the like-for-like pairs (``bs19-passive``
            against ``bs19-his-matched``; ``bs19-passive-targets`` against
            ``bs19-his-targets``) and the realistic pair (``fs-realistic-passive`` against
            ``fs-realistic-his``) on the same seeds, for the claim-by-claim table.
        sensitivity: a ``sensitivity.json`` of ``hics sensitivity`` (or its folder), whose
            factors that flip each verdict the claim-by-claim table then names.

    Returns:
        A summary dict: the output folder, seed count, verdicts and the files written.

    Example:
        The smallest study (2 seeds: a confidence interval needs two) still runs the full
        24 s and the lap for both cars, so it takes tens of seconds (not run as a doctest:
        ``tests/test_study.py`` runs this end to end once and checks the same lines):

        >>> import tempfile
        >>> s = reproduce(tempfile.mkdtemp(), n_seeds=2, quiet=True)  # doctest: +SKIP
        >>> s["seeds"], sorted(s["claims"]) == [f"C{i}" for i in range(1, 8)]  # doctest: +SKIP
        (2, True)
        >>> sorted(s["n_failed"].items())  # doctest: +SKIP
        [('constant_his', 0), ('constant_passive', 0), ('lap_his', 0), ('lap_passive', 0)]
        >>> [f for f in s["files"] if f.endswith(".md")]  # doctest: +SKIP
        ['claims.md', 'modes.md', 'report.md']
    """
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 2:
        raise InputError(f"seeds: the study compares spreads; need >= 2 seeds, got {n_seeds!r}")
    t_start = time.perf_counter()
    out = Path(out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    setups = {m: load_setup(n) for m, n in SETUPS.items()}
    runs = _run_study(setups, n_seeds, quiet)
    # Results file: one netCDF per run, plus a JSON summary of all of them.
    files = [res.save(out / f"results_{scen}_{model}.nc")
             for (scen, model), res in runs.results.items()]
    claims, claims_md = _write_claims(out, runs.paired, n_seeds, files)
    others = _like_for_like(n_seeds, quiet, runs, setups) if like_for_like else {}
    flips = _read_flips(sensitivity)
    contact = {m: _contact_text(s) for m, s in setups.items()}
    md = ["# Reproduction of the paper's Section 3 study", "",
          f"Seeds per run: {n_seeds}; dampers: smooth form of Eq. (29) (ε = 0.005 m/s); "
          "solver: fixed-step RK4 with automatic step (docs/solver.md).", "",
          f"Tyre contact: passive {contact['passive']}; HIS {contact['his']} "
          "(docs/models.md, \"Tyre contact\"). Gravity in roll and pitch: "
          f"{'on' if setups['passive'].body_gravity else 'off'}.", ""]
    md += _write_tables(out, runs.per_seed, setups, files)
    decomposition, dmd = _write_decomposition(out, runs, setups, files)
    md += dmd
    _log("figures", quiet)
    lap = _write_figures(fig_dir, runs, setups, n_seeds, files)
    md += ["## Figures", ""] + [f"![{p.stem}](figures/{p.relative_to(fig_dir)})"
                                 for p in files if p.suffix == ".png"]
    md += ["", "## Claims, claim by claim", "", *_claim_by_claim(claims, others, flips)]
    md += ["", "## Claims", "", claims_md.split("\n", 2)[2]]
    atomic_write_text(out / "report.md", "\n".join(md) + "\n")
    files.append(out / "report.md")
    summary = {
        "out": str(out),
        "seeds": n_seeds,
        "wall_time_s": time.perf_counter() - t_start,
        "claims": {cid: {"holds": c["holds"], "scenario": c["scenario"], "claim": c["claim"]}
                   for cid, c in claims.items()},
        "n_failed": {f"{s}_{m}": r.n_failed for (s, m), r in runs.results.items()},
        "lap_time_s": lap.lap_time,
        "tyre_contact": contact,
        "lap_decomposition": decomposition,
        "claims_like_for_like": {pair: {cid: c["holds"] for cid, c in cl.items()}
                                 for pair, cl in others.items()},
        "flipped_by": flips,
        "files": sorted(str(p.relative_to(out)) for p in files),
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    return summary


@dataclass
class _Runs:
    """The study's simulations: results, per-seed metrics of the successful seeds, and one
    seed's time histories per scenario and model."""

    results: dict = field(default_factory=dict)  # (scenario, model) -> Results
    per_seed: dict = field(default_factory=dict)  # (scenario, model) -> {metric: array}
    # (scenario, model) -> {metric: array over all seeds, NaN where that seed failed}: entry
    # i is road i for both cars, so the claims can pair them.
    paired: dict = field(default_factory=dict)
    histories: dict = field(default_factory=dict)  # scenario -> {model: (n_save, k) array}
    times: dict = field(default_factory=dict)  # scenario -> (n_save,) array
    lap_all: dict = field(default_factory=dict)  # model -> Results with every seed's history
    lap_flat: dict = field(default_factory=dict)  # model -> Results on a flat road


N_SAVE = 2401  # history samples: 120 per second on the 20 s lap, 8 per wheel-hop period
DECOMPOSITION_SEEDS = 50  # seeds whose lap histories are kept (memory: 0.4 MB per seed)


def study_n_save(n_seeds: int) -> int:
    """The saved samples of the study's runs of ``n_seeds``: every run of a small study
    (the lap decomposition keeps every seed's history) saves them, so that the main runs,
    the flat-road laps and the like-for-like cars of one structure and method share one
    compiled program (the samples saved are part of its shape); a large study saves none,
    and its histories come from a run of its first seeds."""
    return N_SAVE if n_seeds <= DECOMPOSITION_SEEDS else 0


def study_layout(n_seeds: int) -> dict:
    """How a small study's runs lay out their seeds on a CPU: in chunks of the step pilot's
    batch on one device, so that each run solves on its pilot's compiled program instead of
    building one of its own width (a build costs seconds; the narrower chunks, a fraction of
    a second here). The setups run side by side, one a core. A large study, or one on an
    accelerator (where a step's cost is its launches, so five chunks cost five times one):
    the engine's default.

    Example:
        >>> import jax
        >>> cpu = jax.default_backend() == "cpu"
        >>> study_layout(20) == ({"chunk_size": 4, "devices": 1} if cpu else {})
        True
        >>> study_layout(200)
        {}
    """
    small = study_n_save(n_seeds) and jax.default_backend() == "cpu"
    return dict(chunk_size=PILOT_SEEDS, devices=1) if small else {}


def _run_study(setups: dict, n_seeds: int, quiet: bool) -> _Runs:
    runs = _Runs()
    n_save = study_n_save(n_seeds)
    for scen_name, scen in _scenarios().items():
        names = ", ".join(s.name for s in setups.values())
        _log(f"{names} on {scen_name}: {n_seeds} seeds", quiet)
        # Both models drive the same seeds: one road generation per chunk serves them.
        # Every seed's lap history (up to DECOMPOSITION_SEEDS) for the decomposition; seed 0
        # is the figures'.
        if n_save:  # one run serves both: its seed check is not paid twice
            hists = simulate_setups(list(setups.values()), scen, n_seeds, n_save=n_save,
                                    progress=not quiet and n_seeds > 64,
                                    **study_layout(n_seeds))
            both = [dataclasses.replace(h, histories=None, history_times=None)
                    for h in hists]
        else:
            both = simulate_setups(list(setups.values()), scen, n_seeds,
                                   progress=not quiet and n_seeds > 64)
            n_hist = DECOMPOSITION_SEEDS if scen_name == "lap" else 1
            hists = simulate_setups(list(setups.values()), scen, np.arange(n_hist),
                                    n_save=N_SAVE)
        if scen_name == "lap":  # and the same lap on a flat road, on the main run's program
            flat = simulate_setups(list(setups.values()), scen,
                                   np.arange(PILOT_SEEDS) if n_save else np.array([0]),
                                   n_save=N_SAVE, road=RoadSpec(iso_class=None),
                                   **study_layout(n_seeds))
        for i, (model, res, h) in enumerate(zip(setups, both, hists, strict=True)):
            runs.results[(scen_name, model)] = res
            runs.per_seed[(scen_name, model)] = {k: np.asarray(v)[res.ok]
                                                 for k, v in res.metrics.items()}
            runs.paired[(scen_name, model)] = {
                k: np.where(np.asarray(res.ok), np.asarray(v, float), np.nan)
                for k, v in res.metrics.items()}
            if scen_name == "lap":
                runs.lap_all[model] = h
                runs.lap_flat[model] = flat[i]
            runs.histories.setdefault(scen_name, {})[model] = np.asarray(h.histories[0])
            runs.times[scen_name] = h.history_times
    return runs


def _like_for_like(n_seeds: int, quiet: bool, done: _Runs | None = None,
                   setups: dict | None = None) -> dict[str, dict]:
    """The claims on each like-for-like pair, on the same seeds (paired rules). A car that
    the main study ran already (``done``, on ``setups``: the matched pair's passive car is
    the paper's) is taken from it, not run again."""
    ran = {} if done is None else {(scen, setups[m].name): paired
                                   for (scen, m), paired in done.paired.items()}
    for scen_name, scen in _scenarios().items():
        names = list(dict.fromkeys(n for pair in LIKE_FOR_LIKE.values() for n in pair.values()
                                   if (scen_name, n) not in ran))
        if not names:
            continue
        _log(f"{', '.join(names)} on {scen_name}: {n_seeds} seeds (like-for-like)", quiet)
        # side by side, one setup a core: each one's numbers are its own run's, bitwise
        results = simulate_setups([load_setup(n) for n in names], scen, n_seeds,
                                  n_save=study_n_save(n_seeds), progress=False,
                                  **study_layout(n_seeds))
        for name, res in zip(names, results, strict=True):
            ran[(scen_name, name)] = {
                k: np.where(np.asarray(res.ok), np.asarray(v, float), np.nan)
                for k, v in res.metrics.items()}
    return {pair: evaluate_claims({(scen_name, model): ran[(scen_name, name)]
                                   for scen_name in _scenarios() for model, name in names.items()})
            for pair, names in LIKE_FOR_LIKE.items()}


def _read_flips(path: str | Path | None) -> dict[str, list[str]] | None:
    """``{claim: [factors that flip it]}`` from a ``hics sensitivity`` result, if given."""
    if path is None:
        return None
    p = Path(path)
    p = p / "sensitivity.json" if p.is_dir() else p
    try:
        return json.loads(p.read_text())["flipped_by"]
    except (OSError, ValueError, KeyError) as err:
        raise InputError(f"sensitivity: cannot read the factors from {p} ({err})") from None


def _claim_by_claim(claims: dict, others: dict, flips: dict | None) -> list[str]:
    """The report's verdict table: the paper's cars, the like-for-like pairs, the flips."""
    def v(c: dict) -> str:
        return "holds" if c["holds"] else "does not hold"

    cols = ["claim", "scenario", "statement", "paper's cars", *(f"{p} pair" for p in others),
            "flipped by (hics sensitivity)"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for cid, c in claims.items():
        row = [cid, c["scenario"], c["claim"], f"**{v(c)}**",
               *(v(o[cid]) for o in others.values()),
               ", ".join(flips.get(cid, [])) or "nothing" if flips is not None else "not run"]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Pairs: matched = bs19-passive against bs19-his-matched (the same bounce, "
              "pitch and roll modes); targets = bs19-passive-targets against bs19-his-targets "
              "(the paper's design targets; docs/parameters.md); realistic = "
              "fs-realistic-passive against fs-realistic-his (a car that could be built: ride "
              "3.0/3.3 Hz, +-25 mm stops; docs/parameters.md). The same seeds and the same "
              "paired rules for every pair."]
    return lines


def _write_claims(out: Path, per_seed: dict, n_seeds: int, files: list) -> tuple[dict, str]:
    """Evaluate the claims on the paired per-seed metrics (NaN where a seed failed) and
    write ``claims.md`` and ``claims.json``."""
    claims = evaluate_claims(per_seed)
    subset = None
    if n_seeds > 20:
        first20 = {k: {m: v[:20] for m, v in d.items()} for k, d in per_seed.items()}
        subset = evaluate_claims(first20)
    text = claims_markdown(claims, n_seeds, subset)
    atomic_write_text(out / "claims.md", text)
    atomic_write_text(out / "claims.json", json.dumps(claims, indent=1))
    files += [out / "claims.md", out / "claims.json"]
    return claims, text


def _write_tables(out: Path, per_seed: dict, setups: dict, files: list) -> list[str]:
    """The metric and modal tables as CSV (and ``modes.md``); their Markdown for the report."""
    md: list[str] = []
    for scen_name in ("constant", "lap"):
        rows = _metrics_table(per_seed, scen_name)
        files.append(_write_csv(rows, out / f"metrics_{scen_name}.csv"))
        md += [f"## Metrics, {scen_name}", "",
               _md_table(rows, ["metric", "unit", "passive_mean", "his_mean", "his_over_passive",
                                "passive_seed_std", "his_seed_std"],
                         {c: "{:.4g}" for c in ("passive_mean", "his_mean", "his_over_passive",
                                                "passive_seed_std", "his_seed_std")}), ""]
    modal = _modal_rows(setups)
    files.append(_write_csv(modal, out / "modes.csv"))
    md += ["## Modes (linearised, dampers at low-speed rates) against Tables A2/A3", "",
           _md_table(modal, ["model", "mode", "frequency_hz", "damped_frequency_hz",
                             "damping_ratio", "paper_hz"],
                     {c: "{:.3f}" for c in ("frequency_hz", "damped_frequency_hz",
                                            "damping_ratio")}), ""]
    # The modal section alone (its heading, blank, table, blank: the last four entries).
    atomic_write_text(out / "modes.md", "\n".join(md[-4:]))
    files.append(out / "modes.md")
    return md


def road_plane(vehicle, road: np.ndarray) -> np.ndarray:
    """``(x, phi, theta)`` of the plane through the four contact patches, least squares.

    ``road`` holds road heights under FL FR RL RR in its last axis; the plane is the body
    pose whose corners (:func:`~hics_jax.models.corner_matrix`) best fit them. Body angles
    less this plane's are the angles relative to the road under the car.

    Example:
        >>> import numpy as np, hics_jax
        >>> veh = hics_jax.load_vehicle("bs19")
        >>> g = np.asarray(corner_matrix(veh))
        >>> p = road_plane(veh, g @ np.array([0.01, 0.002, -0.003]))  # a plane is fitted exactly
        >>> [round(float(x), 12) for x in p]
        [0.01, 0.002, -0.003]
    """
    g = np.asarray(corner_matrix(vehicle), float)
    return np.asarray(road, float) @ np.linalg.pinv(g).T


def _rms(x: np.ndarray, axis: int = -1) -> np.ndarray | float:
    return np.sqrt(np.mean(np.square(x), axis=axis))


def lap_decomposition(all_seeds, flat, vehicle) -> dict:
    """Each lap RMS metric split into the manoeuvre part and the road part.

    - ``manoeuvre``: the metric on a flat road (the same lap, no road): what the weight
      transfer and aero of the manoeuvres alone give.
    - ``road``: the road-induced part, per seed the RMS of the output history less the
      flat-road history (exact: what the road adds, sample by sample); ``road_quadrature``
      is ``sqrt(total² - manoeuvre²)`` from the engine's metrics, which equals it when the
      two parts are uncorrelated.
    - ``roll_rel`` and ``pitch_rel``: body roll and pitch relative to the plane through the
      four contact patches (:func:`road_plane`), the angles that change the ride height
      the aero sees.

    Intervals are Student t over seeds (:func:`hics_jax._stats.summarize`).
    """
    h = np.asarray(all_seeds.histories, float)  # (S, n_save, 19)
    h_flat = np.asarray(flat.histories, float)[0]
    ok = np.asarray(all_seeds.ok)
    n_out = len(OUTPUTS)
    out = {}
    for i, name in enumerate(OUTPUTS):
        key = f"{name}_rms"
        total = np.asarray(all_seeds.metrics[key], float)[ok]
        man = float(np.asarray(flat.metrics[key], float)[0])
        road = _rms(h[ok, :, i] - h_flat[None, :, i])
        quad = np.sqrt(np.maximum(total**2 - man**2, 0.0))
        out[key] = {"total": summarize(total), "manoeuvre": man, "road": summarize(road),
                    "road_quadrature": summarize(quad)}
    plane = road_plane(vehicle, h[ok, :, n_out:n_out + 4])  # (S, n_save, 3)
    for j, name in ((1, "roll"), (2, "pitch")):
        rel = _rms(h[ok, :, j] - plane[..., j])
        out[f"{name}_rel_rms"] = {"total": summarize(rel),
                                  "manoeuvre": float(_rms(h_flat[:, j])),
                                  "road": summarize(_rms(h[ok, :, j] - plane[..., j]
                                                         - h_flat[None, :, j])),
                                  "road_quadrature": None}
    return out


def _write_decomposition(out: Path, runs: "_Runs", setups: dict, files: list):
    """The lap decomposition for both cars: JSON dict, ``lap_decomposition.csv`` and the
    report's section."""
    dec = {m: lap_decomposition(runs.lap_all[m], runs.lap_flat[m], setups[m].vehicle)
           for m in ("passive", "his")}
    rows = []
    for key in dec["passive"]:
        for m in ("passive", "his"):
            d = dec[m][key]
            rows.append({"metric": key, "model": m, "total_mean": d["total"]["mean"],
                         "manoeuvre": d["manoeuvre"], "road_mean": d["road"]["mean"],
                         "road_ci95_lo": d["road"]["ci95"][0],
                         "road_ci95_hi": d["road"]["ci95"][1],
                         "road_quadrature_mean": (d["road_quadrature"] or {}).get("mean",
                                                                                   math.nan)})
    files.append(_write_csv(rows, out / "lap_decomposition.csv"))
    shown = ("bounce_rms", "roll_rms", "pitch_rms", "roll_rel_rms", "pitch_rel_rms",
             "wheel_road_FL_rms", "tyre_load_FL_rms")
    md = ["## Lap: manoeuvres against the road", "",
          "Each lap metric split into the part a flat road already gives (the manoeuvres' "
          "weight transfer and aero) and the part the road adds (per seed, the RMS of the "
          "history less the flat-road history; mean [95% CI] over seeds). `*_rel`: roll and "
          "pitch relative to the plane through the four contact patches. Units: m, rad, N.",
          "",
          "| metric | car | total | flat road (manoeuvres) | road part [95% CI] |",
          "|---|---|---|---|---|"]
    for r in rows:
        if r["metric"] in shown:
            md.append(f"| {r['metric']} | {r['model']} | {r['total_mean']:.4g} | "
                      f"{r['manoeuvre']:.4g} | {r['road_mean']:.4g} "
                      f"[{r['road_ci95_lo']:.4g}, {r['road_ci95_hi']:.4g}] |")
    md.append("")
    return dec, md


def _write_figures(fig_dir: Path, runs: _Runs, setups: dict, n_seeds: int, files: list):
    """Every figure of the study; returns the lap of the passive car (for its lap time)."""
    h, t = runs.histories, runs.times
    files.append(plot_time_responses(h["constant"], t["constant"], fig_dir / "time_constant.png",
                                     "one seed, 25 m/s, class A"))
    files.append(plot_time_responses(h["lap"], t["lap"], fig_dir / "time_lap.png",
                                     "one seed, fs-paper lap, class A"))
    for scen_name in ("constant", "lap"):
        files.append(plot_rms_over_seeds(
            {m: runs.per_seed[(scen_name, m)] for m in ("passive", "his")},
            fig_dir / f"rms_{scen_name}.png", f"RMS over {n_seeds} seeds, {scen_name}"))
    files.append(plot_delay(t["lap"], h["lap"]["passive"], fig_dir / "delay_lap.png"))
    road = iso8608_road(0, length=24 * 25.0 + 10.0)  # the engine's road for seed 0
    files.append(plot_road(road, fig_dir / "road_psd.png"))
    lap = simulate_lap(setups["passive"].vehicle, "fs-paper")
    car = PointMass.from_vehicle(setups["passive"].vehicle)
    files += plot_lap(lap, fig_dir / "lap")
    files.append(plot_ggv(car, lap, fig_dir / "ggv.png"))
    files.append(plot_dampers(setups, fig_dir / "dampers.png"))
    return lap


__all__ = ["reproduce"]
