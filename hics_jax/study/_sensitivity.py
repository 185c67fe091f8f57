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
  ``bs19-his-targets``), and the car that could be built, ``realistic``
  (``fs-realistic-passive`` against ``fs-realistic-his``);
- ``a3_columns``: Table A3's pitch and roll columns swapped (``k_p`` with ``k_r`` and
  ``c_p`` with ``c_r``; :func:`a3_columns`), against ``printed``;
- ``aero_front_share``: the downforce's front share 0.44, 0.52, 0.56 (0.48, ``a2/(a1+a2)``,
  is the baseline): the paper gives no aero balance;
- ``stops``: ±25 mm bump and droop stops (the realistic car's, :data:`STOPS`) against none;
- ``warp_damping``: the HIS warp damper ``matched`` to the passive car's wheel modes (ζ,
  :func:`~hics_jax.study._targets.his_matched`) against ``none`` (the paper's 500 N s/m);
- ``tyre_law``: the tyre's ``exact`` unilateral law against the ``smooth`` one;
- ``gravity``: the body weight's moment in roll and pitch ``off`` (the paper's equations).

Beyond one factor at a time, the **reading space** (:func:`reading_grid`): for each pair of
:data:`PAIRS`, every combination of the four readings nobody can settle from the paper
(``a3_columns`` × ``aero_front_share`` {0.44, 0.48, 0.52, 0.56} × ``stops`` ×
``warp_damping``; ``a3_columns`` only for the paper's pair, whose HIS rates are Table A3's),
and for the paper's pair also every one-factor level. ``"robustness"`` gives, per pair and
claim, the share of that space where the claim holds, fails or stays undecided, and the
readings that flip it (:func:`decide`).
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
from ..engine import (
    METRICS,
    STATUS_DIVERGED,
    STATUS_OK,
    RoadSpec,
    simulate,
    simulate_setups,
)
from ..inputs import ConstantSpeed, Lap
from ..sweep import digest_of, file_sha256, flat_fields
from ._claims import CLAIMS, EQUAL_BAND, evaluate_claim
from ._targets import his_reading, warp_matched

BASE_SETUPS = {"passive": "bs19-passive", "his": "bs19-his"}
SCALES = (0.03, 0.1, 0.3, 3.0)
# What each claim's tornado bar shows: its first check's metric and scenario.
CLAIM_METRIC = {cid: claim.metric for cid, claim in CLAIMS.items()}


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
        from ..inputs import smooth_trace, write_trace_csv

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
    names = ("matched", "targets", "realistic")

    def apply(v: Variant, i: int) -> Variant:
        p, h = PAIRS[names[i]]
        return dataclasses.replace(v, setups={"passive": load_setup(p), "his": load_setup(h)})

    return Factor("cars", names, apply)


# --- the readings nobody can settle from the paper ------------------------------------------

PAIRS = {"paper": ("bs19-passive", "bs19-his"),
         "matched": ("bs19-passive", "bs19-his-matched"),
         "targets": ("bs19-passive-targets", "bs19-his-targets"),
         "realistic": ("fs-realistic-passive", "fs-realistic-his")}
A3_COLUMNS = ("printed", "swapped")
AERO_SHARES = (0.44, 0.48, 0.52, 0.56)  # a2/(a1+a2) = 0.48 ± 0.08 of the balance
STOPS_LEVELS = ("off", "on")
WARP_LEVELS = ("none", "matched")
WARP_NONE = 500.0  # N s/m: Table A3's c_w, the paper's warp damper
READINGS = ("a3_columns", "aero_front_share", "stops", "warp_damping")
# What the shipped cars of each pair read (the grid's baseline cell).
PAIR_BASELINE = {
    "paper": {"a3_columns": "printed", "aero_front_share": 0.48, "stops": "off",
              "warp_damping": "none"},
    "matched": {"aero_front_share": 0.48, "stops": "off", "warp_damping": "matched"},
    "targets": {"aero_front_share": 0.48, "stops": "off", "warp_damping": "none"},
    "realistic": {"aero_front_share": 0.48, "stops": "on", "warp_damping": "matched"},
}


def _stops_part():
    """The ±25 mm stops of ``fs-realistic-passive`` (one part for every car that gets
    stops): 25 mm free travel each way, a 5 mm ramp, 10x that car's rear wheel rate."""
    return load_setup("fs-realistic-passive").stops


def a3_columns(setup, reading: str | dict = "swapped"):
    """Table A3's HIS unit columns, read as printed, with pitch and roll swapped, or by a
    mapping ``{key: source key}`` (``{"k_p": "k_r", "k_r": "k_p"}``: the swap's stiffnesses).

    The swap moves ``k_p``↔``k_r`` and ``c_p``↔``c_r``: it gives roll 6.0 Hz and pitch
    3.3 Hz against the paper's 5.9 and 3.63 Hz (as printed: 4.0 and 4.9 Hz).

    Raises:
        InputError: a key that is no HIS unit rate, or a reading that leaves a unit without
            stiffness (its ``k`` at 0 N/m), one line naming the key.

    Example:
        >>> import hics_jax
        >>> h = hics_jax.load_setup("bs19-his")
        >>> s = a3_columns(h, "swapped")
        >>> float(s.suspension.k_p), float(s.suspension.k_r)
        (587510.0, 3851000.0)
        >>> a3_columns(h, {"k_r": "k_w"})
        Traceback (most recent call last):
        ...
        hics_jax._errors.InputError: a3_columns: reading k_r from k_w leaves the roll unit ...
    """
    if setup.model != "his":
        return setup
    if reading == "printed":
        return setup
    if reading == "swapped":
        reading = {"k_p": "k_r", "k_r": "k_p", "c_p": "c_r", "c_r": "c_p"}
    if not isinstance(reading, dict):
        raise InputError(f"a3_columns: expected one of {', '.join(A3_COLUMNS)} or a "
                         f"mapping, got {reading!r}")
    rates = [f"{k}_{u}" for k in "kc" for u in "bprw"]
    bad = [k for kv in reading.items() for k in kv if k not in rates]
    if bad:
        raise InputError(f"a3_columns: his.{bad[0]} is no HIS unit rate "
                         f"(rates: {', '.join(rates)})")
    old = {k: float(registry.get_value(setup, k)) for k in rates}
    new = {k: old[src] for k, src in reading.items()}
    unit = {"b": "bounce", "p": "pitch", "r": "roll"}
    for k, v in new.items():
        if k[0] == "k" and k[2] in unit and not v > 0:
            raise InputError(f"a3_columns: reading {k} from {reading[k]} leaves the "
                             f"{unit[k[2]]} unit without stiffness (his.{k} = {v:g} N/m)")
    for k, v in new.items():
        setup = registry.set_value(setup, k, np.asarray(v))
    return setup


def _with_vehicle(setups: dict, **changes) -> dict:
    return {k: dataclasses.replace(s, vehicle=dataclasses.replace(s.vehicle, **changes))
            for k, s in setups.items()}


def _warp_key(passive, his) -> str:
    """What the warp damper's solve reads: the linear model, so neither the aero balance
    nor the stops (which carry no force at rest)."""
    def parts(x):
        return {k: v for k, v in flat_fields(x.nameless()).items()
                if k != "vehicle.aero_front_share" and not k.startswith("stops")}

    return digest_of({"p": parts(passive), "h": parts(his)})


def _matched_warp(passive, his, cache: dict | None):
    """``his`` with its warp damper matched to ``passive`` (:func:`warp_matched`), solved
    once per linear model when a ``cache`` dict is given; a car already matched (the
    shipped ``bs19-his-matched`` and ``fs-realistic-his``) is returned as it is."""
    from ._targets import wheel_mode_targets

    warp = wheel_mode_targets(passive, his).get("wheel_warp")
    if warp is not None and abs(warp["rel_diff"]) < 1e-6:
        return his
    key = _warp_key(passive, his)
    c_w = None if cache is None else cache.get(key)
    if c_w is None:
        c_w = float(registry.get_value(warp_matched(passive, his), "c_w"))
        if cache is not None:
            cache[key] = c_w
    return registry.set_value(his, "c_w", np.asarray(c_w))


def apply_readings(v: Variant, readings: dict, cache: dict | None = None) -> Variant:
    """The variant under the readings named (any of :data:`READINGS`); the rest as they are.
    ``cache``: a dict that keeps matched warp dampers between calls (one study's)."""
    setups = dict(v.setups)
    if "a3_columns" in readings:
        setups["his"] = a3_columns(setups["his"], readings["a3_columns"])
    if "aero_front_share" in readings:
        setups = _with_vehicle(setups, aero_front_share=np.asarray(
            float(readings["aero_front_share"])))
    if "stops" in readings:
        st = {"off": None, "on": _stops_part()}
        if readings["stops"] not in st:
            raise InputError(f"stops: expected off or on, got {readings['stops']!r}")
        setups = {k: dataclasses.replace(s, stops=st[readings["stops"]])
                  for k, s in setups.items()}
    if "warp_damping" in readings and setups["his"].model == "his":
        w = readings["warp_damping"]
        if w == "none":
            setups["his"] = registry.set_value(setups["his"], "c_w", np.asarray(WARP_NONE))
        elif w == "matched":
            setups["his"] = _matched_warp(setups["passive"], setups["his"], cache)
        else:
            raise InputError(f"warp_damping: expected none or matched, got {w!r}")
    return dataclasses.replace(v, setups=setups)


def _reading_factor(name: str, values: tuple, labels: tuple[str, ...],
                    cache: dict | None = None) -> Factor:
    return Factor(name, labels, lambda v, i: apply_readings(v, {name: values[i]}, cache))


def _tyre_law() -> Factor:
    def apply(v: Variant, i: int) -> Variant:
        out = {k: dataclasses.replace(s, tyre=dataclasses.replace(s.tyre, law="exact"))
               for k, s in v.setups.items()}
        return dataclasses.replace(v, setups=out)

    return Factor("tyre_law", ("exact",), apply)


def _gravity() -> Factor:
    def apply(v: Variant, i: int) -> Variant:
        return dataclasses.replace(v, setups={k: dataclasses.replace(s, body_gravity=False)
                                              for k, s in v.setups.items()})

    return Factor("gravity", ("off",), apply)


def reading_grid(pair: str) -> list[dict]:
    """Every combination of the four readings for one pair (a dict per cell); the paper's
    pair has 32 cells (``a3_columns`` too), the derived pairs 16.

    Example:
        >>> len(reading_grid("paper")), len(reading_grid("realistic"))
        (32, 16)
        >>> reading_grid("matched")[0]
        {'aero_front_share': 0.44, 'stops': 'off', 'warp_damping': 'none'}
    """
    if pair not in PAIRS:
        raise InputError(f"pair {pair!r}: unknown (pairs: {', '.join(PAIRS)})")
    axes = {"a3_columns": A3_COLUMNS, "aero_front_share": AERO_SHARES,
            "stops": STOPS_LEVELS, "warp_damping": WARP_LEVELS}
    names = [k for k in READINGS if k in PAIR_BASELINE[pair]]
    cells = [{}]
    for k in names:
        cells = [{**c, k: x} for c in cells for x in axes[k]]
    return cells


def cell_label(pair: str, cell: dict) -> str:
    """The readings of a cell that differ from the pair's shipped cars ("baseline": none)."""
    base = PAIR_BASELINE[pair]
    diff = [f"{k}={cell[k]:g}" if isinstance(cell[k], float) else f"{k}={cell[k]}"
            for k in READINGS if k in cell and cell[k] != base[k]]
    return ", ".join(diff) or "baseline"


# The factors that are readings of the paper (docs/parameters.md lists each as a choice).
READING_FACTORS = ("a3_columns", "aero_front_share", "stops", "warp_damping", "tyre_law",
                   "gravity", "his_reading", "tyre_contact", "c_t", "tracks")
BUILTIN_FACTORS = ("his.c_r", "his.c_p", "his.c_b", "his.c_w", "his_reading", "his_area_split",
                   "c_t", "tyre_contact", "tracks", "road_class", "lap_smoothing", "cars",
                   "a3_columns", "aero_front_share", "stops", "warp_damping", "tyre_law",
                   "gravity")


def default_factors(out: Path, names: tuple[str, ...] | None = None,
                    cache: dict | None = None) -> list[Factor]:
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
        "a3_columns": lambda: _reading_factor("a3_columns", ("swapped",), ("swapped",)),
        "aero_front_share": lambda: _reading_factor(
            "aero_front_share", (0.44, 0.52, 0.56), ("0.44", "0.52", "0.56")),
        "stops": lambda: _reading_factor("stops", ("on",), ("on",)),
        "warp_damping": lambda: _reading_factor("warp_damping", ("matched",), ("matched",),
                                                cache),
        "tyre_law": _tyre_law, "gravity": _gravity,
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


def _unit_bytes(res, seeds: int) -> bytes:
    """A run's per-seed metrics and status; a pilot that failed is kept as such, so that the
    level is *not evaluable* rather than judged on seeds no step was chosen for."""
    buf = io.BytesIO()
    rule = (res.step or {}).get("rule", "") if res is not None else "error"
    if res is None:
        metrics = np.full((len(METRICS), seeds), np.nan)
        status = np.ones(seeds, np.int32)
    else:
        metrics = np.stack([np.asarray(res.metrics[k], np.float64) for k in METRICS])
        status = np.asarray(res.status, np.int32)
    np.savez(buf, metrics=metrics, status=status, rule=np.asarray(str(rule)))
    return buf.getvalue()


def _run_unit(setup, scenario, road, seeds: int, master_seed: int) -> bytes:
    res = simulate(setup, scenario, seeds, master_seed=master_seed, road=road, progress=False)
    return _unit_bytes(res, seeds)


def _run_group(units: list, scenario, road, seeds: int, master_seed: int) -> list[bytes]:
    """Several setups on one scenario, road and seeds: ONE ``simulate_setups`` call (the
    roads generated once, the engine free to batch setups that share a model structure).
    A call that fails falls back to one run per setup, and a setup whose run fails is kept
    as a unit of failed seeds (so not evaluable), never as a verdict."""
    try:
        runs = simulate_setups(list(units), scenario, seeds, master_seed=master_seed,
                               road=road, progress=False)
        return [_unit_bytes(r, seeds) for r in runs]
    except Exception:  # one bad setup must not stop the others
        out = []
        for u in units:
            try:
                out.append(_run_unit(u, scenario, road, seeds, master_seed))
            except Exception:
                out.append(_unit_bytes(None, seeds))
        return out


def _load_unit(path: Path) -> tuple[dict[str, np.ndarray], int]:
    """A unit's metrics, NaN on failed seeds, and how many seeds went unstable.

    A seed the engine flagged as diverged (its one rule: a body or wheel motion RMS over
    1 m or 1 rad, finite or not) is counted as failed (NaN), not as data, and reported. A
    unit whose pilot failed has every seed failed.
    """
    with np.load(path) as z:
        unstable = z["status"] == STATUS_DIVERGED
        ok = z["status"] == STATUS_OK
        if "rule" in z.files and str(z["rule"]) in ("pilot failed", "error"):
            ok = np.zeros_like(ok)
        return ({k: np.where(ok, z["metrics"][i], np.nan) for i, k in enumerate(METRICS)},
                int(unstable.sum()))


# --- the reading space: shares, flips and power ----------------------------------------------

SPREAD_CLAIMS = ("C3", "C5")  # the "less spread" / "more consistent" halves
SPREAD_BAND = 0.10  # the spread ratio's 95% interval asked for: ±10 %


def _decide_check(ch: dict) -> str:
    """One check: ``holds`` (its rule passed), ``fails`` (its interval shows the opposite, or
    a practical equality within ±10 % where a difference was claimed), else ``undecided``."""
    if ch["passed"]:
        return "holds"
    lo, hi = ch["rel_ci95"]
    equal = -EQUAL_BAND < lo and hi < EQUAL_BAND
    test = ch["test"]
    if test == "about equal":
        out = lo >= EQUAL_BAND or hi <= -EQUAL_BAND
    elif test == "HIS greater":
        out = ch["diff_ci95"][1] < 0 or equal
    elif test == "HIS smaller":
        out = ch["diff_ci95"][0] > 0 or equal
    else:  # HIS less spread
        slo, shi = ch["spread_ratio_ci95"]
        out = slo > 1 or (1 - SPREAD_BAND < slo and shi < 1 + SPREAD_BAND)
    return "fails" if out else "undecided"


def decide(claim: dict) -> str:
    """A claim's outcome at one reading: ``holds`` when every check holds, ``fails`` when a
    check fails (:func:`_decide_check`), else ``undecided`` (not evaluable included).

    Example:
        >>> ch = {"test": "HIS greater", "passed": False, "rel_ci95": [-0.3, -0.2],
        ...       "diff_ci95": [-0.02, -0.01], "spread_ratio_ci95": [0.8, 1.2]}
        >>> decide({"holds": False, "checks": [ch]})
        'fails'
        >>> decide({"holds": False, "checks": [{**ch, "diff_ci95": [-0.01, 0.01],
        ...                                     "rel_ci95": [-0.2, 0.2]}]})
        'undecided'
    """
    if claim["holds"] is None or not claim["checks"]:
        return "undecided"
    got = [_decide_check(ch) for ch in claim["checks"]]
    return "fails" if "fails" in got else "holds" if all(g == "holds" for g in got) else \
        "undecided"


def _pair_space(pair: str, cells: list[dict], fs: list[Factor], claims: dict) -> list:
    """``[(label, claims)]``: the pair's reading points, its shipped cars first. The paper's
    pair adds every one-factor level of a reading (:data:`READING_FACTORS`): the damper
    scalings, road classes and lap smoothing change the car or its input, not how the paper
    is read, and stay in the one-factor table only."""
    pts = [(cell_label(pair, c), claims[(f"grid:{pair}", j)]) for j, c in enumerate(cells)]
    pts.sort(key=lambda x: x[0] != "baseline")
    if pair == "paper":
        seen = {lab for lab, _ in pts}
        for f in fs:
            if f.name not in READING_FACTORS:
                continue
            for i, lev in enumerate(f.levels):
                lab = f"{f.name}={lev}"
                if lab not in seen:
                    seen.add(lab)
                    pts.append((lab, claims[(f.name, i)]))
    return pts


def robustness(points: list) -> dict:
    """Per claim: the shares of the reading points where it holds, fails and is undecided,
    and the points whose decided outcome is the opposite of the shipped cars' (the first
    point). Each point counts once.

    Example:
        >>> c = lambda ok: {"C1": {"holds": ok, "checks": [{"test": "about equal",
        ...     "passed": ok, "rel_ci95": [0.0, 0.05] if ok else [0.2, 0.3],
        ...     "diff_ci95": [0, 1], "spread_ratio_ci95": [1, 1]}]}}
        >>> r = robustness([("baseline", c(True)), ("stops=on", c(False)), ("x", c(True))])
        >>> r["C1"]["holds"], r["C1"]["fails"], r["C1"]["flipped_by"]
        (0.6667, 0.3333, ['stops=on'])
    """
    out = {}
    for cid in points[0][1]:
        got = [(lab, decide(cl[cid])) for lab, cl in points]
        base = got[0][1]
        n = len(got)
        out[cid] = {k: round(sum(g == k for _, g in got) / n, 4)
                    for k in ("holds", "fails", "undecided")}
        out[cid]["flipped_by"] = [lab for lab, g in got[1:] if "undecided" not in (g, base)
                                  and g != base]
        out[cid]["baseline"] = base
        out[cid]["points"] = n
    return out


def spread_power(claims: dict, seeds: int) -> dict:
    """For the spread halves (C3, C5) at a pair's shipped cars: the spread ratio, its 95%
    interval's relative half-width, and the seeds a ±10 % interval needs (the half-width
    falls as ``1/sqrt(n)``: ``n* = n (h / 0.10)²``); ``"underpowered"`` when fewer ran.

    Example:
        >>> ch = {"test": "HIS less spread", "spread_ratio": 0.8,
        ...       "spread_ratio_ci95": [0.64, 0.96]}
        >>> p = spread_power({"C3": {"holds": True, "checks": [ch]}}, 12)["C3"]
        >>> p["rel_halfwidth"], p["seeds_needed"], p["underpowered"]
        (0.2, 48, True)
    """
    out = {}
    for cid in SPREAD_CLAIMS:
        c = claims.get(cid)
        ch = next((x for x in (c or {}).get("checks", []) if x["test"] == "HIS less spread"),
                  None)
        if ch is None or not all(map(math.isfinite, [ch["spread_ratio"],
                                                     *ch["spread_ratio_ci95"]])):
            out[cid] = {"spread_ratio": None, "rel_halfwidth": None, "seeds": seeds,
                        "seeds_needed": None, "underpowered": True}
            continue
        lo, hi = ch["spread_ratio_ci95"]
        h = (hi - lo) / (2 * ch["spread_ratio"])
        need = max(3, math.ceil(seeds * (h / SPREAD_BAND) ** 2 - 1e-9))
        out[cid] = {"spread_ratio": round(ch["spread_ratio"], 4), "rel_halfwidth": round(h, 4),
                    "seeds": seeds, "seeds_needed": need, "underpowered": seeds < need}
    return out


def _robustness_markdown(rob: dict, power: dict, space: dict, seeds: int) -> str:
    lines = ["", "# Robustness over the reading space", "",
             f"Seeds per run: {seeds}. Each pair's reading space is every combination of the "
             "readings the paper leaves open: Table A3's pitch/roll columns (printed or "
             "swapped; the paper's pair only), the aero front share (0.44, 0.48, 0.52, "
             "0.56), ±25 mm stops (off, on) and the warp damper (none, matched). The "
             "paper's pair adds every one-factor level above. A claim *holds* where every "
             "check passes, *fails* where a check's interval shows the opposite (or an "
             "equality within ±10 % where a difference is claimed), and is *undecided* "
             "otherwise (not evaluable included). Flipped by: the readings whose decided "
             "outcome is the opposite of the shipped cars'.", ""]
    for pr, r in rob.items():
        lines += [f"## {pr}: {PAIRS[pr][0]} against {PAIRS[pr][1]} "
                  f"({len(space[pr])} readings)", "",
                  "| claim | shipped cars | holds | fails | undecided | flipped by |",
                  "|---|---|---|---|---|---|"]
        for cid, c in r.items():
            fl = c["flipped_by"]
            shown = (f"{len(fl)} readings, all with {' and '.join(flip_readings(fl))}"
                     if len(fl) > 3 and set.intersection(*(set(x.split(", ")) for x in fl))
                     else "; ".join(fl[:6]) + (f"; and {len(fl) - 6} more" if len(fl) > 6
                                               else ""))
            lines.append(f"| {cid} ({CLAIMS[cid].text}) | {c['baseline']} | "
                         f"{100 * c['holds']:.0f}% | {100 * c['fails']:.0f}% | "
                         f"{100 * c['undecided']:.0f}% | {shown or '—'} |")
        lines.append("")
    lines += ["## Seeds the spread halves need", "",
              "The spread ratio's 95% interval at the shipped cars, and the seeds a ±10% "
              "interval needs (the half-width falls as 1/sqrt(n)). Underpowered: fewer ran.",
              "", "| pair | claim | spread ratio | half-width | seeds | needed | verdict |",
              "|---|---|---|---|---|---|---|"]
    for pr, pw in power.items():
        for cid, x in pw.items():
            hw = "—" if x["rel_halfwidth"] is None else f"±{100 * x['rel_halfwidth']:.0f}%"
            sr = "—" if x["spread_ratio"] is None else f"{x['spread_ratio']:.3f}"
            lines.append(f"| {pr} | {cid} | {sr} | {hw} | {x['seeds']} | "
                         f"{x['seeds_needed'] or '—'} | "
                         f"{'underpowered' if x['underpowered'] else 'powered'} |")
    return "\n".join(lines) + "\n"


def flip_readings(flipped_by: list[str]) -> list[str]:
    """The single readings behind a claim's flips: those in every flipping point, else the
    three most frequent among them (a point's label lists its readings, ", "-separated).

    Example:
        >>> flip_readings(["aero_front_share=0.56", "aero_front_share=0.56, stops=on"])
        ['aero_front_share=0.56']
    """
    if not flipped_by:
        return []
    parts = [set(lab.split(", ")) for lab in flipped_by]
    every = sorted(set.intersection(*parts))
    if every:
        return every
    count: dict[str, int] = {}
    for p in parts:
        for r in p:
            count[r] = count.get(r, 0) + 1
    return sorted(count, key=lambda r: (-count[r], r))[:3]


def robustness_summary(result: dict) -> str:
    """What survives the reading space, pair by pair, in plain words (docs/reproduction.md
    and the README are written from it)."""
    lines = []
    for pr, rob in result["robustness"].items():
        n = len(result["reading_space"][pr])
        always = [c for c, r in rob.items() if r["holds"] == 1.0]
        never = [c for c, r in rob.items() if r["fails"] == 1.0]
        lines.append(f"- **{pr}** ({PAIRS[pr][0]} against {PAIRS[pr][1]}, {n} readings): "
                     f"holds at every reading: {', '.join(always) or 'none'}; fails at "
                     f"every reading: {', '.join(never) or 'none'}.")
        for cid, r in rob.items():
            if cid in always or cid in never:
                continue
            why = flip_readings(r["flipped_by"])
            lines.append(f"  - {cid} ({CLAIMS[cid].text}): holds {100 * r['holds']:.0f}%, "
                         f"fails {100 * r['fails']:.0f}%, undecided "
                         f"{100 * r['undecided']:.0f}%; shipped cars: {r['baseline']}"
                         + (f"; flipped by {', '.join(why)}" if why else ""))
    return "\n".join(lines) + "\n"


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
    pairs: tuple[str, ...] | None = None,
    max_batch: int | None = None,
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
        pairs: the pairs whose reading grid is run (default all of :data:`PAIRS`; ``()``
            for the one-factor study alone).
        max_batch: at most this many setups per ``simulate_setups`` call (default: a whole
            group, one call per scenario and road); smaller saves finished units sooner,
            so that a killed run loses less.

    Returns:
        ``{"baseline": {claim: verdict}, "factors": [{"name", "levels"}], "verdicts":
        {claim: {factor: [verdict per level]}}, "robustness": {pair: {claim: {"holds",
        "fails", "undecided", "flipped_by"}}}, "power": {pair: {claim: ...}}, ...}`` with the
        files written.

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
    warp_cache: dict = {}  # matched warp dampers, solved once per linear model
    fs = default_factors(out, factors, warp_cache)
    pairs = tuple(PAIRS) if pairs is None else tuple(pairs)
    for pr in pairs:
        if pr not in PAIRS:
            raise InputError(f"pairs: unknown pair {pr!r} (pairs: {', '.join(PAIRS)})")
    base = _baseline(scenarios)
    # Every variant of the study: the baseline, then each factor's levels, then each pair's
    # reading grid (the paper's pair's baseline cell is the baseline itself).
    variants: list[tuple[str, int, Variant]] = [("baseline", 0, base)]
    for f in fs:
        variants += [(f.name, i, f.apply(base, i)) for i in range(len(f.levels))]
    grids = {pr: reading_grid(pr) for pr in pairs}
    for pr, cells in grids.items():
        pv = dataclasses.replace(base, setups={m: load_setup(n) for m, n in
                                               zip(("passive", "his"), PAIRS[pr], strict=True)})
        variants += [(f"grid:{pr}", j, apply_readings(pv, c, warp_cache))
                     for j, c in enumerate(cells)]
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
    # One simulate_setups call per (scenario, road): the seam through which the engine's
    # batching of setups reaches the study. Each unit is still written alone (resumable).
    groups: dict[str, list[str]] = {}
    for k in todo:
        _, sc, road = units[k]
        groups.setdefault(digest_of({"scenario": _scenario_parts(sc),
                                     "road": flat_fields(road)}), []).append(k)
    batches = []
    for gk in sorted(groups, key=lambda g: groups[g][0]):
        # setups of one model structure side by side, so that a batch shares its programs
        ks = sorted(groups[gk], key=lambda k: (units[k][0].model, units[k][0].stops is None,
                                                units[k][0].tyre.law, k))
        step = max_batch or len(ks)
        batches += [ks[i:i + step] for i in range(0, len(ks), step)]
    done = 0
    for ks in batches:
        _, sc, road = units[ks[0]]
        t1 = time.perf_counter()
        blobs = _run_group([units[k][0] for k in ks], sc, road, seeds, master_seed)
        for k, blob in zip(ks, blobs, strict=True):
            atomic_write_bytes(out / "units" / f"{k}.npz", blob)
        done += len(ks)
        _log(f"runs {done}/{len(todo)}: {len(ks)} setups on {sc.name}, class "
             f"{road.iso_class}{', coherent' if road.track_width else ''} "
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
    oat = [(f, i) for f, i, _ in variants if not f.startswith("grid:")]
    result = _assemble(out, fs, {k: claims[k] for k in oat}, seeds, figures)
    result.update(_level_notes(out, fs, oat, claims, implausible))
    space = {pr: _pair_space(pr, grids[pr], fs, claims) for pr in pairs}
    result["robustness"] = {pr: robustness(pts) for pr, pts in space.items()}
    result["reading_space"] = {pr: [lab for lab, _ in pts] for pr, pts in space.items()}
    result["power"] = {pr: spread_power(pts[0][1], seeds) for pr, pts in space.items()}
    result["grid_not_evaluable"] = {
        f"{pr} {lab}": {cid: c["not_evaluable"] for cid, c in cl.items() if c["holds"] is None}
        for pr, pts in space.items() for lab, cl in pts
        if any(c["holds"] is None for c in cl.values())}
    path = out / "sensitivity.md"
    atomic_write_text(path, path.read_text() + _robustness_markdown(
        result["robustness"], result["power"], space, seeds))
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
               "A seed whose body or wheel motion RMS exceeds 1 m or 1 rad went unstable "
               "(the engine flags it as diverged). Such seeds are counted as failed (left out "
               "of both cars' pairs), so the verdicts at these levels rest on fewer seeds:",
               ""]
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
    for cid, claim in CLAIMS.items():
        scen, text = claim.scenario, claim.text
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
    for cid, claim in CLAIMS.items():
        lines.append(f"| {cid} ({claim.scenario}: {claim.text}) | {_verdict(base[cid])} "
                     f"({_percent(_effect(base[cid]))}) | {', '.join(flips[cid]) or '—'} |")
    for cid in CLAIMS:
        lines += ["", f"## {cid}: {CLAIMS[cid].text} ({CLAIMS[cid].scenario})", "",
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
        ax.set_xlabel(f"{CLAIM_METRIC[cid]}, HIS / passive − 1 [%] ({CLAIMS[cid].scenario})")
        ax.set_title(f"{cid}: {CLAIMS[cid].text}\nbaseline {_verdict(base[cid])}; red: a level "
                     "flips the verdict", fontsize=9)
        fig.tight_layout()
        path = folder / f"tornado_{cid}.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


__all__ = ["BUILTIN_FACTORS", "PAIRS", "Factor", "a3_columns", "apply_readings", "decide",
           "default_factors", "flip_readings", "reading_grid", "road_factor", "robustness",
           "robustness_summary", "scale_factor",
           "sensitivity", "spread_power"]
