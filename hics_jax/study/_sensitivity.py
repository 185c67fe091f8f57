"""``hics sensitivity``: every claim's verdict under one-factor-at-a-time changes.

The baseline is the paper's study (``bs19-passive`` against ``bs19-his``, 25 m/s for 24 s
and the ``fs-paper`` lap, ISO 8608 class A, independent tracks). Each factor changes one
thing and keeps the rest; each level is a full re-run of the four simulations the claims
need, on the same seeds, judged by :func:`~hics_jax.study.evaluate_claims` (paired rules).

Built on the sweep machinery's guarantees (docs/sweeps.md): one **unit** is one
``simulate`` call (a car, a scenario, a road, the seeds), named by the digest of everything
it computes from, and written whole or not at all (:mod:`hics_jax._io`). So a killed run
resumes by computing only the missing units, two levels that need the same run (the
passive car under a change of an HIS unit) share it, a changed input can never reuse a
stale unit, and ``num_processes`` processes can share one output folder (unit ``i`` is
process ``i mod num_processes``'s; process 0 assembles).

Factors (:func:`default_factors`; names of registry parameters may be added):

- ``his.c_r``, ``his.c_p``, ``his.c_b``, ``his.c_w``: the HIS unit dampings × 0.03 … × 3;
- ``his_reading``: Table A3's stiffnesses read as N/mm, the dampings scaled to keep each
  unit's Eq. (30) ratio (:func:`~hics_jax.study._targets.his_reading`);
- ``his_area_split``: the HIS area ratios of the front and rear circuits (front × s, rear
  × (2 − s));
- ``c_t``: tyre damping 0 (baseline) to 500 N s/m, both cars;
- ``tyre_contact``: bilateral linear tyres (the paper's reading) against unilateral;
- ``tracks``: coherent left and right tracks (the vehicle's track width) against
  independent ones;
- ``road_class``: ISO 8608 class A (baseline), B, C;
- ``lap_smoothing``: the lap's accelerations smoothed over a window (the lap only);
- ``cars``: the like-for-like pairs, ``matched`` (``bs19-passive`` against
  ``bs19-his-matched``) and ``targets`` (``bs19-passive-targets`` against
  ``bs19-his-targets``).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import _registry as registry
from .._config import load_setup
from .._errors import InputError
from .._io import atomic_write, atomic_write_bytes, atomic_write_text, json_finite
from ..engine import METRICS, RoadSpec, simulate
from ..inputs._scenario import ConstantSpeed, Lap
from ..sweep._digest import digest_of, file_sha256, flat_fields
from ._claims import CLAIMS, evaluate_claim
from ._targets import his_reading

BASE_SETUPS = {"passive": "bs19-passive", "his": "bs19-his"}
SCALES = (0.03, 0.1, 0.3, 3.0)
# What each claim's tornado bar shows: its first check's metric and scenario.
CLAIM_METRIC = {cid: ("bounce_rms" if cid in ("C1", "C6") else
                      "roll_rms" if cid == "C2" else
                      "pitch_rms" if cid in ("C4", "C7") else "wheel_road_FL_rms")
                for cid in CLAIMS}


@dataclass
class Variant:
    """One point of the study: the two cars, the two scenarios and the road."""

    setups: dict  # "passive" / "his" -> Setup
    scenarios: dict  # "constant" / "lap" -> scenario
    road: RoadSpec


@dataclass(frozen=True)
class Factor:
    """One factor: its name, level labels and how each level changes the baseline."""

    name: str
    levels: tuple[str, ...]
    apply: Callable[[Variant, int], Variant] = field(compare=False, repr=False)


def _baseline(scenarios: dict | None = None) -> Variant:
    return Variant(setups={m: load_setup(n) for m, n in BASE_SETUPS.items()},
                   scenarios=scenarios or {"constant": ConstantSpeed(), "lap": Lap("fs-paper")},
                   road=RoadSpec())


def _scaled(v: Variant, name: str, m: float) -> Variant:
    found = registry.lookup(name, [s.model for s in v.setups.values()])
    out = {k: found[s.model].set(s, found[s.model].get(s) * m) if s.model in found else s
           for k, s in v.setups.items()}
    return dataclasses.replace(v, setups=out)


def scale_factor(name: str, scales: tuple[float, ...] = SCALES) -> Factor:
    """A factor that multiplies one registry parameter (``his.c_r``, ``c_t`` …) by each scale.

    Raises:
        InputError: the name is not a parameter of either model (one line naming it).

    Example:
        >>> scale_factor("his.c_r").levels
        ('×0.03', '×0.1', '×0.3', '×3')
        >>> scale_factor("his.c_q")
        Traceback (most recent call last):
        ...
        hics_jax._errors.InputError: sensitivity factor 'his.c_q': parameter 'his.c_q': unknown ...
    """
    try:  # a short name must mean one thing in both cars; else write his.c_r, passive.c_f
        registry.lookup(name, list(registry.MODELS))
    except InputError as err:
        raise InputError(f"sensitivity factor {name!r}: {err}") from None
    return Factor(name, tuple(f"×{m:g}" for m in scales),
                  lambda v, i: _scaled(v, name, scales[i]))


def _values_factor(name: str, param: str, values: tuple[float, ...], unit: str) -> Factor:
    def apply(v: Variant, i: int) -> Variant:
        out = {}
        for key, s in v.setups.items():
            out[key] = registry.lookup(param, s.model)[s.model].set(
                s, np.asarray(values[i], float))
        return dataclasses.replace(v, setups=out)

    return Factor(name, tuple(f"{x:g} {unit}" for x in values), apply)


def _reading() -> Factor:
    def apply(v: Variant, i: int) -> Variant:
        return dataclasses.replace(v, setups={**v.setups, "his": his_reading(v.setups["his"],
                                                                              "N/mm")})

    return Factor("his_reading", ("N/mm, dampings at Eq. (30) ratios",), apply)


def _area_split(shares: tuple[float, ...] = (0.8, 1.2)) -> Factor:
    def apply(v: Variant, i: int) -> Variant:
        h = v.setups["his"]
        s = shares[i]
        a = np.asarray(h.suspension.area_ratios, float)
        a = a * np.array([s, s, 2 - s, 2 - s])[:, None]
        p = registry.lookup("area_ratios", "his")["his"]
        return dataclasses.replace(v, setups={**v.setups, "his": p.set(h, a)})

    return Factor("his_area_split", tuple(f"front ×{s:g}, rear ×{2 - s:g}" for s in shares),
                  apply)


def _tyre_contact() -> Factor:
    def apply(v: Variant, i: int) -> Variant:
        out = {k: dataclasses.replace(s, tyre=dataclasses.replace(s.tyre, contact="linear"))
               for k, s in v.setups.items()}
        return dataclasses.replace(v, setups=out)

    return Factor("tyre_contact", ("linear (bilateral)",), apply)


def _tracks() -> Factor:
    def apply(v: Variant, i: int) -> Variant:
        veh = v.setups["passive"].vehicle
        width = float(veh.b1) + float(veh.b2)  # the mean track, 2 (b1 + b2) / 2
        return dataclasses.replace(v, road=dataclasses.replace(v.road, track_width=width))

    return Factor("tracks", ("coherent",), apply)


def _road_class(classes: tuple[str, ...] = ("B", "C")) -> Factor:
    def apply(v: Variant, i: int) -> Variant:
        return dataclasses.replace(v, road=dataclasses.replace(v.road, iso_class=classes[i]))

    return Factor("road_class", classes, apply)


def _lap_smoothing(out: Path, windows: tuple[float, ...] = (0.0, 0.2, 0.5)) -> Factor:
    """The lap's trace smoothed over each window; 0 s is the trace through the same CSV
    round trip unsmoothed, a control that must reproduce the baseline."""

    def apply(v: Variant, i: int) -> Variant:
        from ..inputs._trace import smooth_trace, write_trace_csv

        base = v.scenarios["lap"]
        trace = smooth_trace(base.trace(v.setups["passive"].vehicle), windows[i])
        path = write_trace_csv(trace, out / "traces" / f"lap_smoothed_{windows[i]:g}s.csv")
        return dataclasses.replace(v, scenarios={**v.scenarios, "lap": Lap(track=str(path))})

    return Factor("lap_smoothing", tuple(f"{w:g} s" for w in windows), apply)


def road_factor(spec: str) -> Factor:
    """A factor that sets one field of the road spec: ``"road.FIELD=V1,V2"``.

    Values are read as numbers where they parse as numbers, else kept as text, so a road
    option added to :class:`~hics_jax.engine.RoadSpec` needs no code here (e.g. a random
    amplitude option, ``road.amplitudes=rayleigh``, once the road has one).

    Example:
        >>> road_factor("road.level=geometric_mean").levels
        ('level=geometric_mean',)
        >>> road_factor("road.colour=red")
        Traceback (most recent call last):
        ...
        hics_jax._errors.InputError: sensitivity factor 'road.colour': the road has no field ...
    """
    name, _, values = spec.partition("=")
    fld = name.removeprefix("road.")
    known = [f.name for f in dataclasses.fields(RoadSpec)]
    if fld not in known:
        raise InputError(f"sensitivity factor {name!r}: the road has no field {fld!r} "
                         f"(fields: {', '.join(known)})")
    if not values:
        raise InputError(f"sensitivity factor {name!r}: give its levels as {name}=V1,V2")

    def parse(x: str):
        try:
            return float(x)
        except ValueError:
            return x

    vals = tuple(parse(x.strip()) for x in values.split(","))

    def apply(v: Variant, i: int) -> Variant:
        try:
            road = dataclasses.replace(v.road, **{fld: vals[i]})
        except (TypeError, ValueError) as err:
            raise InputError(f"sensitivity factor {name!r}: {err}") from None
        return dataclasses.replace(v, road=road)

    return Factor(name, tuple(f"{fld}={x:g}" if isinstance(x, float) else f"{fld}={x}"
                              for x in vals), apply)


def _cars() -> Factor:
    pairs = (("bs19-passive", "bs19-his-matched"), ("bs19-passive-targets", "bs19-his-targets"))

    def apply(v: Variant, i: int) -> Variant:
        p, h = pairs[i]
        return dataclasses.replace(v, setups={"passive": load_setup(p), "his": load_setup(h)})

    return Factor("cars", ("matched", "targets"), apply)


BUILTIN_FACTORS = ("his.c_r", "his.c_p", "his.c_b", "his.c_w", "his_reading", "his_area_split",
                   "c_t", "tyre_contact", "tracks", "road_class", "lap_smoothing", "cars")


def default_factors(out: Path, names: tuple[str, ...] | None = None) -> list[Factor]:
    """The factors by name (default :data:`BUILTIN_FACTORS`); a registry parameter name
    not among them is a :func:`scale_factor`, and ``road.FIELD=V1,V2`` a
    :func:`road_factor`.

    Example:
        >>> import tempfile
        >>> fs = default_factors(Path(tempfile.mkdtemp()))
        >>> [f.name for f in fs][:5]
        ['his.c_r', 'his.c_p', 'his.c_b', 'his.c_w', 'his_reading']
        >>> fs[6].name, fs[6].levels
        ('c_t', ('100 N*s/m', '250 N*s/m', '500 N*s/m'))
    """
    make = {
        "his_reading": _reading, "his_area_split": _area_split,
        "c_t": lambda: _values_factor("c_t", "c_t", (100.0, 250.0, 500.0), "N*s/m"),
        "tyre_contact": _tyre_contact, "tracks": _tracks, "road_class": _road_class,
        "lap_smoothing": lambda: _lap_smoothing(out), "cars": _cars,
    }
    out_list = []
    for n in names or BUILTIN_FACTORS:
        if n in make:
            out_list.append(make[n]())
        elif n.startswith("road."):
            out_list.append(road_factor(n))
        else:
            out_list.append(scale_factor(n))
    return out_list


# --- units of work ------------------------------------------------------------------------


def _scenario_parts(sc) -> dict:
    d = flat_fields(sc)
    if isinstance(sc, Lap) and str(sc.track).endswith(".csv"):
        d["track"] = "trace"  # the file's content names it, not where it was written
        d["track_sha256"] = file_sha256(Path(sc.track))
    return d


def _unit_key(setup, scenario, road: RoadSpec, seeds: int, master_seed: int) -> str:
    parts = {"setup": {k: v for k, v in flat_fields(setup).items() if k != "name"},
             "scenario": _scenario_parts(scenario), "road": flat_fields(road),
             "seeds": seeds, "master_seed": master_seed}
    return digest_of(parts)


def _run_unit(setup, scenario, road, seeds: int, master_seed: int) -> bytes:
    res = simulate(setup, scenario, seeds, master_seed=master_seed, road=road, progress=False)
    buf = io.BytesIO()
    np.savez(buf, metrics=np.stack([np.asarray(res.metrics[k], np.float64) for k in METRICS]),
             status=np.asarray(res.status, np.int32))
    return buf.getvalue()


def _load_unit(path: Path) -> tuple[dict[str, np.ndarray], int]:
    """A unit's metrics, NaN on failed seeds, and how many seeds went unstable unflagged.

    A seed whose bounce RMS exceeds :data:`IMPLAUSIBLE_BOUNCE` diverged although the solver
    reported success; it is counted as failed (NaN), not as data, and reported.
    """
    with np.load(path) as z:
        bounce = z["metrics"][METRICS.index("bounce_rms")]
        unstable = (z["status"] == 0) & ~(bounce <= IMPLAUSIBLE_BOUNCE)
        ok = (z["status"] == 0) & ~unstable
        return ({k: np.where(ok, z["metrics"][i], np.nan) for i, k in enumerate(METRICS)},
                int(unstable.sum()))


def _log(msg: str, quiet: bool) -> None:
    if not quiet:
        sys.stderr.write(f"[sensitivity] {msg}\n")


def sensitivity(
    out: str | Path = "sensitivity_out",
    seeds: int = 12,
    *,
    factors: tuple[str, ...] | None = None,
    scenarios: dict | None = None,
    master_seed: int = 0,
    process_id: int = 0,
    num_processes: int = 1,
    quiet: bool = False,
    figures: bool = True,
    wait_timeout: float = 3600.0,
) -> dict:
    """Run the one-factor-at-a-time study and write its table and figures to ``out``.

    Args:
        out: the output folder (reused: finished units are kept and skipped).
        seeds: road seeds per run, ``0 … seeds-1``, the same for every level and car.
        factors: factor names (default :data:`BUILTIN_FACTORS`); registry parameters
            (``his.c_r``, ``passive.c_f`` …) become × 0.03 … × 3 factors.
        scenarios: ``{"constant": …, "lap": …}`` instead of the paper's two (short ones for
            a quick look or a test).
        master_seed: the roads' master seed.
        process_id, num_processes: this process's share of the units; process 0 waits for
            the rest and assembles.
        quiet: no progress on stderr.
        figures: write the tornado figures.

    Returns:
        ``{"baseline": {claim: verdict}, "factors": [{"name", "levels"}], "verdicts":
        {claim: {factor: [verdict per level]}}, ...}`` with the files written.

    Raises:
        InputError: an unknown factor (one line, naming it), or fewer than 3 seeds.

    Example:
        The full study takes minutes (``tests/test_sensitivity.py`` runs a short one):

        >>> s = sensitivity("sens_out", seeds=12)  # doctest: +SKIP
        >>> s["verdicts"]["C2"]["his.c_r"]  # doctest: +SKIP
        ['holds', 'holds', 'holds', 'holds']
    """
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 3:
        raise InputError(f"seeds: a spread interval needs >= 3 seeds, got {seeds!r}")
    t0 = time.perf_counter()
    out = Path(out)
    (out / "units").mkdir(parents=True, exist_ok=True)
    fs = default_factors(out, factors)
    base = _baseline(scenarios)
    # Every variant of the study: the baseline, then each factor's levels.
    variants: list[tuple[str, int, Variant]] = [("baseline", 0, base)]
    for f in fs:
        variants += [(f.name, i, f.apply(base, i)) for i in range(len(f.levels))]
    # Its units, deduplicated by content.
    keys: dict[tuple[str, int, str, str], str] = {}
    units: dict[str, tuple] = {}
    for fname, i, v in variants:
        for scen, sc in v.scenarios.items():
            for model, s in v.setups.items():
                k = _unit_key(s, sc, v.road, seeds, master_seed)
                keys[(fname, i, scen, model)] = k
                units.setdefault(k, (s, sc, v.road))
    order = sorted(units)
    mine = [k for j, k in enumerate(order) if j % num_processes == process_id]
    todo = [k for k in mine if not (out / "units" / f"{k}.npz").exists()]
    _log(f"{len(variants)} variants, {len(units)} distinct runs ({len(todo)} to compute, "
         f"{seeds} seeds each)", quiet)
    for j, k in enumerate(todo):
        s, sc, road = units[k]
        t1 = time.perf_counter()
        atomic_write_bytes(out / "units" / f"{k}.npz", _run_unit(s, sc, road, seeds,
                                                                 master_seed))
        _log(f"run {j + 1}/{len(todo)}: {s.name} on {sc.name}, class {road.iso_class}"
             f"{', coherent' if road.track_width else ''} "
             f"({time.perf_counter() - t1:.1f} s)", quiet)
    summary = {"out": str(out), "seeds": seeds, "runs_total": len(units),
               "runs_computed": len(todo), "process_id": process_id,
               "num_processes": num_processes}
    if process_id != 0:
        summary["wall_time_s"] = time.perf_counter() - t0
        return summary
    deadline = time.monotonic() + wait_timeout
    while not all((out / "units" / f"{k}.npz").exists() for k in order):
        if time.monotonic() > deadline:
            raise InputError(f"sensitivity: other processes did not finish within "
                             f"{wait_timeout} s")
        time.sleep(0.5)
    claims: dict[tuple[str, int], dict] = {}
    implausible: dict[tuple[str, int], list[str]] = {}
    for fname, i, _ in variants:
        loaded = {(scen, model): _load_unit(out / "units" /
                                            f"{keys[(fname, i, scen, model)]}.npz")
                  for scen in ("constant", "lap") for model in ("passive", "his")}
        claims[(fname, i)] = level_claims({k: d for k, (d, _) in loaded.items()})
        implausible[(fname, i)] = [f"{scen} {model} ({n} of {seeds} seeds)"
                                   for (scen, model), (_, n) in loaded.items() if n]
    result = _assemble(out, fs, claims, seeds, figures)
    result.update(_level_notes(out, fs, [(f, i) for f, i, _ in variants], claims, implausible))
    result.update(summary)
    result["wall_time_s"] = time.perf_counter() - t0
    atomic_write_text(out / "sensitivity.json", json.dumps(json_finite(result), indent=1))
    return result


def _level_notes(out: Path, fs, levels, claims: dict, implausible: dict) -> dict:
    """Per level: the runs that went unstable, the claims not evaluable and every check's
    numbers; the first two are also appended to ``sensitivity.md``."""
    label = {(fname, i): f"{fname} {fs_level(fs, fname, i)}" for fname, i in levels}
    notes = {"implausible": {label[k]: where for k, where in implausible.items() if where}}
    notes["not_evaluable"] = {
        label[k]: {cid: c["not_evaluable"] for cid, c in claims[k].items() if c["holds"] is None}
        for k in levels if any(c["holds"] is None for c in claims[k].values())}
    # The numbers behind each verdict, per factor level: every check of every claim.
    notes["checks"] = {label[k]: {
        cid: [{"test": ch["test"], "passed": ch["passed"],
               "rel_ci95": ch["rel_ci95"], "spread_ratio": ch["spread_ratio"],
               "spread_ratio_ci95": ch["spread_ratio_ci95"]} for ch in c["checks"]]
        for cid, c in claims[k].items()} for k in levels}
    md = []
    if notes["implausible"]:
        md += ["", "## Runs that went unstable", "",
               f"A seed with a bounce RMS above {IMPLAUSIBLE_BOUNCE} m went unstable without "
               "the solver flagging it. Such seeds are counted as failed (left out of both "
               "cars' pairs), so the verdicts at these levels rest on fewer seeds:", ""]
        md += [f"- {k}: {', '.join(w)}" for k, w in notes["implausible"].items()]
    if notes["not_evaluable"]:
        md += ["", "## Claims not evaluable", "",
               "Too few seeds succeeded on both cars at these levels to judge the claims "
               "named (their other claims, and every other level, stand):", ""]
        md += [f"- {lev}: " + "; ".join(f"{cid} ({why})" for cid, why in bad.items())
               for lev, bad in notes["not_evaluable"].items()]
    if md:
        path = out / "sensitivity.md"
        atomic_write_text(path, path.read_text() + "\n".join(md) + "\n")
    return notes


AXIS_MAX = 300.0  # %, the tornado's right end
IMPLAUSIBLE_BOUNCE = 0.5  # m: a bounce RMS beyond this is a run that went unstable


def fs_level(fs: list[Factor], fname: str, i: int) -> str:
    """The label of level ``i`` of factor ``fname`` ("paper" for the baseline)."""
    return next((f.levels[i] for f in fs if f.name == fname), "paper")


NOT_EVALUABLE = "not evaluable"


def level_claims(per_seed: dict[tuple[str, str], dict[str, np.ndarray]]) -> dict[str, dict]:
    """Every claim's verdict at one level, as :func:`~hics_jax.study.evaluate_claims`, except
    that a claim whose scenario left fewer than 2 seeds that succeeded on both cars is *not
    evaluable* there (``holds`` None, the reason in ``not_evaluable``) instead of stopping the
    study: one level that drives a car unstable leaves the other levels' verdicts standing.

    Example:
        >>> import numpy as np
        >>> x = 1.0 + 0.02 * np.sin(np.arange(8.0))
        >>> ok = {k: x for k in ("bounce_rms", "roll_rms", "pitch_rms", "wheel_road_FL_rms")}
        >>> bad = {k: np.full(8, np.nan) for k in ok}  # every lap seed failed on the HIS
        >>> data = {("constant", "his"): ok, ("constant", "passive"): ok,
        ...         ("lap", "his"): bad, ("lap", "passive"): ok}
        >>> v = level_claims(data)
        >>> [_verdict(v[c]) for c in ("C1", "C5")]
        ['holds', 'not evaluable']
        >>> v["C5"]["not_evaluable"]
        'wheel_road_FL_rms: need at least 2 seeds that succeeded on both cars to compare, got 0'
    """
    out = {}
    for cid, (scen, text) in CLAIMS.items():
        try:
            out[cid] = evaluate_claim(cid, per_seed)
        except InputError as err:
            out[cid] = {"scenario": scen, "claim": text, "holds": None, "checks": [],
                        "not_evaluable": str(err)}
    return out


def _verdict(c: dict) -> str:
    if c["holds"] is None:
        return NOT_EVALUABLE
    return "holds" if c["holds"] else "fails"


def _flips(verdict: str, baseline: str) -> bool:
    """A level flips a claim when both verdicts are known and differ."""
    return NOT_EVALUABLE not in (verdict, baseline) and verdict != baseline


def _effect(c: dict) -> float:
    """The claim's first check's HIS/passive − 1, the tornado's axis (NaN where the claim
    was not evaluable)."""
    if not c["checks"]:
        return math.nan
    ch = c["checks"][0]
    return ch["his_mean"] / ch["passive_mean"] - 1 if ch["passive_mean"] else math.nan


def _assemble(out: Path, fs: list[Factor], claims: dict, seeds: int, figures: bool) -> dict:
    base = claims[("baseline", 0)]
    verdicts = {cid: {f.name: [_verdict(claims[(f.name, i)][cid]) for i in range(len(f.levels))]
                      for f in fs} for cid in CLAIMS}
    effects = {cid: {f.name: [_effect(claims[(f.name, i)][cid]) for i in range(len(f.levels))]
                     for f in fs} for cid in CLAIMS}
    flips = {cid: [f.name for f in fs if any(_flips(v, _verdict(base[cid]))
                                            for v in verdicts[cid][f.name])] for cid in CLAIMS}
    rows = []
    for cid in CLAIMS:
        rows.append({"claim": cid, "factor": "baseline", "level": "paper", "verdict":
                     _verdict(base[cid]), "his_over_passive_minus_1": _effect(base[cid])})
        for f in fs:
            for i, lev in enumerate(f.levels):
                rows.append({"claim": cid, "factor": f.name, "level": lev,
                             "verdict": verdicts[cid][f.name][i],
                             "his_over_passive_minus_1": effects[cid][f.name][i]})
    with atomic_write(out / "sensitivity.csv", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    atomic_write_text(out / "sensitivity.md", _markdown(fs, base, verdicts, effects, flips,
                                                        seeds))
    files = ["sensitivity.csv", "sensitivity.md", "sensitivity.json"]
    if figures:
        files += [str(p.relative_to(out)) for p in _tornados(out / "figures", fs, base, effects,
                                                              flips)]
    return {"baseline": {cid: _verdict(c) for cid, c in base.items()},
            "factors": [{"name": f.name, "levels": list(f.levels)} for f in fs],
            "verdicts": verdicts, "effects": effects, "flipped_by": flips,
            "files": files}


def _percent(x: float) -> str:
    return f"{100 * x:+.1f}%" if math.isfinite(x) else "—"


def _markdown(fs, base, verdicts, effects, flips, seeds: int) -> str:
    lines = ["# Sensitivity of the claims' verdicts", "",
             f"Seeds per run: {seeds} (the same roads for every level and both cars). One factor "
             "at a time; each cell is the claim's verdict at that level, with its first "
             "check's HIS/passive − 1. **Bold**: the verdict differs from the baseline. "
             f"\"{NOT_EVALUABLE}\": fewer than 2 seeds succeeded on both cars at that level, "
             "so the claim could not be judged there (it flips nothing).", "",
             "| claim | baseline | flipped by |", "|---|---|---|"]
    for cid in CLAIMS:
        lines.append(f"| {cid} ({CLAIMS[cid][0]}: {CLAIMS[cid][1]}) | {_verdict(base[cid])} "
                     f"({_percent(_effect(base[cid]))}) | {', '.join(flips[cid]) or '—'} |")
    for cid in CLAIMS:
        lines += ["", f"## {cid}: {CLAIMS[cid][1]} ({CLAIMS[cid][0]})", "",
                  "| factor | level | verdict | HIS/passive − 1 |", "|---|---|---|---|"]
        for f in fs:
            for i, lev in enumerate(f.levels):
                v = verdicts[cid][f.name][i]
                shown = f"**{v}**" if _flips(v, _verdict(base[cid])) else v
                lines.append(f"| {f.name} | {lev} | {shown} | "
                             f"{_percent(effects[cid][f.name][i])} |")
    return "\n".join(lines) + "\n"


def _tornados(folder: Path, fs, base, effects, flips) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._io import atomic_path

    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for cid in CLAIMS:
        b = 100 * _effect(base[cid])
        spans = []
        for f in fs:
            # a level that was not evaluable has no effect to draw
            e = [x for x in (100 * y for y in effects[cid][f.name]) if math.isfinite(x)]
            e += [b] if math.isfinite(b) else []
            spans.append((f.name, min(e, default=0.0), max(e, default=0.0), f.name in flips[cid]))
        spans.sort(key=lambda s: s[2] - s[1])
        fig, ax = plt.subplots(figsize=(7, 0.35 * len(spans) + 1.5))
        for j, (_, lo, hi, flip) in enumerate(spans):
            # A run that went unstable reads as 1e10 %: clip it, and say so on the bar.
            c_lo, c_hi = max(lo, -100.0), min(hi, AXIS_MAX)
            ax.barh(j, c_hi - c_lo, left=c_lo, color="tab:red" if flip else "tab:gray")
            if hi > AXIS_MAX:
                ax.text(AXIS_MAX, j, " off scale", va="center", ha="right", fontsize=7)
        if math.isfinite(b):
            ax.axvline(b, color="k", lw=1)
        ax.set_yticks(range(len(spans)), [s[0] for s in spans])
        ax.set_xlabel(f"{CLAIM_METRIC[cid]}, HIS / passive − 1 [%] ({CLAIMS[cid][0]})")
        ax.set_title(f"{cid}: {CLAIMS[cid][1]}\nbaseline {_verdict(base[cid])}; red: a level "
                     "flips the verdict", fontsize=9)
        fig.tight_layout()
        path = folder / f"tornado_{cid}.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


__all__ = ["BUILTIN_FACTORS", "Factor", "default_factors", "road_factor", "scale_factor",
           "sensitivity"]
