"""Sweep study files: setups × scenarios × a parameter grid (or Latin hypercube) × seeds.

```toml
name = "his-bounce"
setups = ["bs19-his"]            # built-in names or paths (relative to this file)
seeds = 1000                     # seed indices seed_offset … seed_offset + seeds - 1
chunk_size = 250                 # seeds per chunk file (the unit of work and of resumption)
master_seed = 0

[road]                           # optional; ISO 8608 class and level
iso_class = "A"
# amplitudes = "rayleigh"        # Gaussian coefficients instead of Eq. 32's fixed amplitudes
# file = "survey.csv"            # or a measured profile (s, left, right in m), relative to
# detrend = true                 # this file; every seed then drives that one profile

[[scenario]]                     # one or more; default: constant, 25 m/s for 24 s
type = "constant"
speed = "25 m/s"
duration = "24 s"

[[scenario]]
type = "lap"
track = "fs-paper"

[grid]                           # full factorial over named parameters (SI or with units)
k_b = ["250 N/mm", "324 N/mm", "400 N/mm"]
c_r = [230000, 459740]

# or, instead of [grid]:
# [lhs]
# samples = 16
# seed = 1
# [lhs.ranges]
# k_b = ["200 N/mm", "500 N/mm"]
```

Parameter names are those of the parameter registry (``k_b``, ``c_r``, ``arb_f`` …, wheel
or unit level, as for ``hics optimize``). A short name is applied to every setup, so it must
exist in each setup's model with one meaning; ``k_r`` and ``c_r`` mean the rear wheel rate
and damping of a passive car but the roll unit of an HIS, so a sweep over both models writes
``passive.k_r`` or ``his.k_r``, each applied to the setups of its own model only.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import _registry as registry
from .._config import BUILTIN_SETUPS, Field, config_dir, load_setup, parse_table, read_toml
from .._errors import ConfigError, InputError
from .._units import parse_quantity
from ..engine import RoadSpec, SolverConfig
from ..inputs import BUILTIN_TRACKS, ConstantSpeed, Lap
from ._digest import digest_of, file_sha256, flat_fields

TOP_KEYS = ("name", "description", "setups", "seeds", "seed_offset", "chunk_size",
            "master_seed", "road", "scenario", "grid", "lhs")


def _kind(name: str) -> str:
    try:
        return registry.kind_of(name)
    except InputError as err:
        raise ConfigError(str(err)) from None


@dataclass(frozen=True)
class SweepStudy:
    """A validated sweep study (see the module docstring for the file format).

    Built by :func:`load_study`; one unit of work is one chunk of seeds of one point.

    Example:
        >>> import tempfile
        >>> from pathlib import Path
        >>> p = Path(tempfile.mkdtemp()) / "study.toml"
        >>> _ = p.write_text('''
        ... setups = ["bs19-his"]
        ... seeds = 5
        ... seed_offset = 10
        ... chunk_size = 2
        ... ''')
        >>> s = load_study(p)
        >>> s.setup_names, s.seed_indices.tolist(), s.n_chunks
        (('bs19-his',), [10, 11, 12, 13, 14], 3)
        >>> s.units()  # (setup, scenario, point, chunk)
        [(0, 0, 0, 0), (0, 0, 0, 1), (0, 0, 0, 2)]
    """

    name: str
    setups: tuple[str, ...]
    setup_names: tuple[str, ...]
    scenarios: tuple[tuple[str, Any], ...]  # (label, ConstantSpeed | Lap)
    param_names: tuple[str, ...]
    points: np.ndarray  # (n_points, n_params), SI
    seeds: int
    seed_offset: int
    chunk_size: int
    master_seed: int
    road: RoadSpec
    digest: str
    solver: SolverConfig = field(default_factory=SolverConfig)
    # The resolved contents the digest hashes, by part ("setup 'x.toml'", "road" ...).
    parts: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def seed_indices(self) -> np.ndarray:
        return np.arange(self.seed_offset, self.seed_offset + self.seeds, dtype=np.int64)

    @property
    def n_chunks(self) -> int:
        return math.ceil(self.seeds / self.chunk_size)

    def units(self) -> list[tuple[int, int, int, int]]:
        """Every unit of work: (setup, scenario, point, chunk) indices, in a fixed order."""
        return list(itertools.product(range(len(self.setups)), range(len(self.scenarios)),
                                      range(max(len(self.points), 1)), range(self.n_chunks)))


def _int(raw: dict, key: str, where: str, default: int | None, minimum: int) -> int:
    if key not in raw:
        if default is None:
            raise ConfigError(f"{where}: missing key {key!r}")
        return default
    v = raw[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(f"{where} {key}: expected an integer, got {v!r}")
    if v < minimum:
        raise ConfigError(f"{where} {key}: must be >= {minimum}, got {v}")
    return v


def _scenario(raw: Any, i: int, where: str):
    w = f"{where} [[scenario]] {i + 1}"
    if not isinstance(raw, dict):
        raise ConfigError(f"{w}: expected a table")
    kind = raw.get("type")
    if kind == "constant":
        v = parse_table({k: x for k, x in raw.items() if k != "type"},
                        {"speed": Field("velocity", "positive"),
                         "duration": Field("time", "positive")}, w,
                        optional={"speed": 25.0, "duration": 24.0})
        sc = ConstantSpeed(speed=v["speed"], duration=v["duration"])
        return f"constant_{v['speed']:g}mps_{v['duration']:g}s", sc
    if kind == "lap":
        extra = sorted(set(raw) - {"type", "track"})
        if extra:
            raise ConfigError(f"{w}: unknown key {extra[0]!r} (allowed: type, track)")
        track = raw.get("track", "fs-paper")
        if not isinstance(track, str):
            raise ConfigError(f"{w} track: expected a name or path, got {track!r}")
        return f"lap_{Path(track).stem}", Lap(track=track)
    raise ConfigError(f"{w} type: expected 'constant' or 'lap', got {kind!r}")


def _values(raw: Any, name: str, where: str) -> list[float]:
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{where} {name}: expected a non-empty list of values")
    return [parse_quantity(x, _kind(name), f"{where} {name}[{j}]") for j, x in enumerate(raw)]


def load_study(path: str | Path) -> SweepStudy:
    """Read and validate a sweep study TOML file.

    Raises:
        ConfigError: one line naming the offending key.

    Example:
        >>> import tempfile
        >>> from pathlib import Path
        >>> p = Path(tempfile.mkdtemp()) / "study.toml"
        >>> _ = p.write_text('''
        ... setups = ["bs19-passive", "bs19-his"]
        ... seeds = 4
        ... [[scenario]]
        ... type = "constant"
        ... speed = "20 m/s"
        ... duration = "2 s"
        ... [grid]
        ... mr_f = [1.8, 2.0]
        ... "passive.c_r" = ["1 N*s/mm", "1.5 N*s/mm", "2 N*s/mm"]
        ... ''')
        >>> s = load_study(p)
        >>> s.param_names, s.points.shape, s.points[-1].tolist()  # full factorial, SI
        (('mr_f', 'passive.c_r'), (6, 2), [2.0, 2000.0])
        >>> [label for label, _ in s.scenarios], len(s.units())  # 2 setups × 6 points
        (['constant_20mps_2s'], 12)
        >>> _ = p.write_text(p.read_text().replace('"passive.c_r"', "c_r"))
        >>> try:  # c_r: the passive rear damping, but the HIS roll damping
        ...     load_study(p)
        ... except ValueError as err:
        ...     print(err)  # doctest: +ELLIPSIS
        study.toml: parameter 'c_r' is ambiguous: passive.c_r is the rear damping ...
        >>> _ = p.write_text('''
        ... setups = ["bs19-passive"]
        ... seeds = 0
        ... ''')
        >>> try:
        ...     load_study(p)
        ... except ValueError as err:  # a ConfigError, one line naming the key
        ...     print(err)
        study.toml seeds: must be >= 1, got 0
    """
    path = Path(path)
    raw = read_toml(path, "study")
    where = path.name
    unknown = sorted(set(raw) - set(TOP_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(TOP_KEYS)})")
    given, resolved, loaded = _setups(raw, path, where)
    scenarios = _scenarios(raw, where)
    road = _road(raw, path, where)
    param_names, points = _points(raw, where)
    _check_points(param_names, points, loaded, where)
    seeds = _int(raw, "seeds", where, None, 1)
    chunk = _int(raw, "chunk_size", where, 256, 1)
    offset = _int(raw, "seed_offset", where, 0, 0)
    master = _int(raw, "master_seed", where, 0, 0)
    name = raw.get("name", path.stem)
    if not isinstance(name, str):
        raise ConfigError(f"{where} name: expected a string")
    solver = SolverConfig()
    # What is computed, not what named it: a setup file edited between a run and its resume
    # changes the digest (and the manifest can say which setup and which values).
    parts: dict[str, Any] = {
        "study": {"setups": list(given), "scenarios": [lab for lab, _ in scenarios],
                  "params": list(param_names), "points": points.tolist(), "seeds": seeds,
                  "seed_offset": offset, "chunk_size": chunk, "master_seed": master},
        **{f"setup {g!r}": flat_fields(s) for g, s in zip(given, loaded, strict=True)},
        **{f"scenario {lab!r}": _scenario_content(sc) for lab, sc in scenarios},
        "road": flat_fields(road),
        "solver": flat_fields(solver),
    }
    return SweepStudy(
        name=name, setups=resolved, setup_names=tuple(s.name for s in loaded),
        scenarios=scenarios, param_names=param_names, points=points, seeds=seeds,
        seed_offset=offset, chunk_size=chunk, master_seed=master, road=road,
        digest=digest_of(parts), solver=solver, parts=parts,
    )


def _setups(raw: dict, path: Path, where: str):
    setups = raw.get("setups")
    if not isinstance(setups, list) or not setups or not all(isinstance(s, str) for s in setups):
        raise ConfigError(f"{where} setups: expected a non-empty list of setup names or paths")
    resolved = tuple(s if s in BUILTIN_SETUPS else str((path.parent / s).resolve()) for s in setups)
    loaded = []
    for s in resolved:
        try:
            loaded.append(load_setup(s))
        except ConfigError as err:  # name the study's key, not only the setup
            if "unknown setup" not in str(err):
                raise
            raise ConfigError(f"{where} setups: {err}") from None
    names = tuple(s.name for s in loaded)
    if len(set(names)) != len(names):
        raise ConfigError(f"{where} setups: two setups share the name {names!r}")
    return tuple(setups), resolved, loaded


def _scenarios(raw: dict, where: str) -> tuple[tuple[str, Any], ...]:
    scen_raw = raw.get("scenario", [{"type": "constant"}])
    if not isinstance(scen_raw, list) or not scen_raw:
        raise ConfigError(f"{where} scenario: expected one or more [[scenario]] tables")
    scenarios = tuple(_scenario(s, i, where) for i, s in enumerate(scen_raw))
    if len({lab for lab, _ in scenarios}) != len(scenarios):
        raise ConfigError(f"{where} scenario: two scenarios are the same")
    return scenarios


def _scenario_content(sc) -> dict[str, Any]:
    content = flat_fields(sc)
    if isinstance(sc, Lap):  # the track file's contents, wherever it lives
        track = str(sc.track)
        p = config_dir() / "tracks" / f"{track}.toml" if track in BUILTIN_TRACKS else Path(track)
        content["track_sha256"] = file_sha256(p) if p.is_file() else None
    return content


def _road(raw: dict, path: Path, where: str) -> RoadSpec:
    road_raw = raw.get("road", {})
    if not isinstance(road_raw, dict) or set(road_raw) - {"iso_class", "level", "file",
                                                          "detrend", "amplitudes"}:
        raise ConfigError(f"{where} [road]: allowed keys are iso_class, level, amplitudes, "
                          "file and detrend")
    from ..inputs import iso_class_k

    iso = road_raw.get("iso_class", "A")
    if not isinstance(iso, str):
        raise ConfigError(f"{where} [road] iso_class: expected a letter A-H, got {iso!r}")
    try:
        iso_class_k(iso)
    except Exception as err:
        raise ConfigError(f"{where} [road] {err}") from None
    level = road_raw.get("level", "upper")
    if level not in ("upper", "geometric_mean"):
        raise ConfigError(f"{where} [road] level: expected 'upper' or 'geometric_mean'")
    amplitudes = road_raw.get("amplitudes", "fixed")
    if amplitudes not in ("fixed", "rayleigh"):
        raise ConfigError(f"{where} [road] amplitudes: expected 'fixed' or 'rayleigh', got "
                          f"{amplitudes!r}")
    road_spec = RoadSpec(iso_class=iso.upper(), level=level, amplitudes=amplitudes)
    if "file" in road_raw or "detrend" in road_raw:
        road_file, detrend = road_raw.get("file"), road_raw.get("detrend", False)
        if not isinstance(road_file, str):
            raise ConfigError(f"{where} [road] file: expected a profile CSV path, got "
                              f"{road_file!r}")
        if not isinstance(detrend, bool):
            raise ConfigError(f"{where} [road] detrend: expected true or false, got {detrend!r}")
        try:
            road_spec = RoadSpec(iso_class=iso.upper(), level=level, amplitudes=amplitudes,
                                 file=str((path.parent / road_file).resolve()), detrend=detrend)
        except ConfigError:
            raise
        except InputError as err:
            raise ConfigError(f"{where} [road] file: {err}") from None
    return road_spec


def _points(raw: dict, where: str) -> tuple[tuple[str, ...], np.ndarray]:
    """The parameter names and the points (n_points, n_params), SI, of [grid] or [lhs]."""
    if "grid" in raw and "lhs" in raw:
        raise ConfigError(f"{where}: give [grid] or [lhs], not both")
    if "grid" in raw:
        grid = raw["grid"]
        if not isinstance(grid, dict) or not grid:
            raise ConfigError(f"{where} [grid]: expected named lists of values")
        param_names = tuple(grid)
        axes = [_values(grid[n], n, f"{where} [grid]") for n in param_names]
        return param_names, np.array(list(itertools.product(*axes)), float)
    if "lhs" not in raw:
        return (), np.zeros((1, 0))
    lhs = raw["lhs"]
    if not isinstance(lhs, dict) or set(lhs) - {"samples", "seed", "ranges"}:
        raise ConfigError(f"{where} [lhs]: allowed keys are samples, seed and ranges")
    n = _int(lhs, "samples", f"{where} [lhs]", None, 1)
    rng_seed = _int(lhs, "seed", f"{where} [lhs]", 0, 0)
    ranges = lhs.get("ranges")
    if not isinstance(ranges, dict) or not ranges:
        raise ConfigError(f"{where} [lhs.ranges]: expected named [lo, hi] pairs")
    param_names = tuple(ranges)
    lo_hi = []
    for nm in param_names:
        v = _values(ranges[nm], nm, f"{where} [lhs.ranges]")
        if len(v) != 2 or not v[0] < v[1]:
            raise ConfigError(f"{where} [lhs.ranges] {nm}: expected [lo, hi] with lo < hi")
        lo_hi.append(v)
    from scipy.stats import qmc

    # One stratum per sample and dimension, shuffled independently (McKay et al. 1979).
    u = qmc.LatinHypercube(len(param_names), rng=np.random.default_rng(rng_seed)).random(n)
    lo, hi = np.array(lo_hi).T
    return param_names, qmc.scale(u, lo, hi)


def _check_points(param_names, points: np.ndarray, loaded, where: str) -> None:
    models = [s.model for s in loaded]
    for nm in param_names:
        try:
            applies = registry.lookup(nm, models)
        except InputError as err:
            raise ConfigError(f"{where}: {err}") from None
        if any(p.name == "area_ratios" for p in applies.values()):
            raise ConfigError(f"{where}: parameter {nm!r} is a 4x4 array and cannot be swept")
    for nm, col in zip(param_names, points.T, strict=True):
        # A free warp, no damper or no ARB is physical; a zero spring or motion ratio is not.
        short = nm.rsplit(".", 1)[-1]
        may_be_zero = short == "k_w" or short.startswith(("c_", "arb_"))
        if np.any(col < 0) or (not may_be_zero and np.any(col <= 0)):
            raise ConfigError(f"{where} {nm}: values must be {'>= 0' if may_be_zero else '> 0'}")
        for p in registry.lookup(nm, models).values():  # the registry's physical range
            p.check_range(col, f"{where} {nm}")
