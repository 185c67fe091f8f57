"""The grip-and-pitch objective over a fixed set of road seeds.

Per scenario and seed set (train or held-out), two terms:

- **grip**: the mean over the four wheels of ``std(dynamic tyre load) / static wheel load``,
  averaged over the seeds. The static wheel load is the weight on that wheel at rest
  (standard gravity): the sprung weight split by the CG position (front axle ``m a2 / L``,
  rear ``m a1 / L``, halved per side) plus the unsprung weight of that corner (BS19: 634.7 N
  front, 689.2 N rear per wheel). A smaller grip term is a steadier contact patch.
- **pitch**: ``pitch_std``, rad, averaged over the seeds (downforce stability: the wings'
  angle of attack follows pitch).

The objective is ``J = Σ_s (1/S) [w_g grip_s / grip0_s + w_p pitch_s / pitch0_s]`` over the
``S`` scenarios, with ``grip0``, ``pitch0`` the baseline setup's terms on the same seeds, so
with the default weights ``w_g = w_p = 0.5`` the baseline scores exactly 1.0. Seeds whose
solve failed are left out of the means (and counted).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._constants import GRAVITY
from .._errors import InputError
from .._setup import Setup, Vehicle
from ..engine import BatchConfig, RoadSpec, SolverConfig, prepare, simulate, solve_batch
from ..inputs import ConstantSpeed, Lap, LapTrace
from ..models import WHEELS

SCENARIOS = ("constant", "lap", "both")
Terms = dict[str, dict[str, Array]]


@dataclass(frozen=True)
class Weights:
    """Weights of the two normalised terms (the default sums to 1, so the baseline is 1.0).

    Example:
        >>> w = Weights(grip=1.0, pitch=0.0)  # grip only
        >>> w.grip + w.pitch
        1.0
        >>> try:
        ...     Weights(grip=-1.0)
        ... except ValueError as err:  # an InputError, one line naming the key
        ...     print(err)
        weights grip: must be a finite number >= 0, got -1.0
    """

    grip: float = 0.5
    pitch: float = 0.5

    def __post_init__(self):
        for k in ("grip", "pitch"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and np.isfinite(v) and v >= 0):
                raise InputError(f"weights {k}: must be a finite number >= 0, got {v!r}")
        if self.grip + self.pitch <= 0:
            raise InputError("weights: grip and pitch cannot both be 0")


@dataclass(frozen=True)
class Problem:
    """What one objective evaluation simulates (everything but the setup and the seeds).

    Attributes:
        scenarios: the scenario objects, e.g. ``(ConstantSpeed(duration=8.0),)``.
        master_seed: the study's master seed.
        road: the road spec (ISO class A by default).
        solver: the engine solver (default: fixed-step RK4 with the automatic step).
        devices: devices to shard seeds over. 1 by default: reverse-mode gradients through
            the engine's multi-device ``shard_map`` path fail in equinox's checkpointed loop.

    Example:
        >>> p = Problem(scenarios=make_scenarios("constant", duration=0.5))
        >>> [s.name for s in p.scenarios], p.scenarios[0].speed, p.master_seed, p.devices
        (['constant'], 25.0, 0, 1)
    """

    scenarios: tuple = (ConstantSpeed(duration=8.0),)
    master_seed: int = 0
    road: RoadSpec = field(default_factory=RoadSpec)
    solver: SolverConfig = field(default_factory=SolverConfig)
    devices: int = 1


def make_scenarios(
    kind: str, *, speed: float = 25.0, duration: float = 8.0, track: str = "fs-paper"
) -> tuple:
    """``"constant"``, ``"lap"`` or ``"both"`` as scenario objects.

    Example:
        >>> [s.name for s in make_scenarios("both")]
        ['constant', 'lap']
    """
    if kind not in SCENARIOS:
        raise InputError(f"scenario: expected one of {', '.join(SCENARIOS)}, got {kind!r}")
    out = []
    if kind in ("constant", "both"):
        out.append(ConstantSpeed(speed=float(speed), duration=float(duration)))
    if kind in ("lap", "both"):
        out.append(Lap(track=track))
    return tuple(out)


def static_wheel_loads(vehicle: Vehicle) -> Float[Array, "4"]:
    """Static load on each tyre, FL FR RL RR, N (sprung share by CG position + unsprung).

    Example:
        >>> import hics_jax
        >>> [round(float(x), 1) for x in static_wheel_loads(hics_jax.load_vehicle("bs19"))]
        [634.7, 634.7, 689.2, 689.2]
    """
    v = vehicle
    front = 0.5 * v.m * v.sprung_front_share * GRAVITY + v.m_f * GRAVITY
    rear = 0.5 * v.m * (1.0 - v.sprung_front_share) * GRAVITY + v.m_r * GRAVITY
    return jnp.stack([front, front, rear, rear])


def _masked_mean(x: Array, ok: Array) -> Array:
    # No successful seed gives NaN, not 0: a setup that fails everywhere must never score as
    # the perfect one (the trainers skip or reject non-finite objectives).
    n = jnp.sum(ok.astype(x.dtype))
    mean = jnp.sum(jnp.where(ok, x, jnp.zeros_like(x))) / jnp.maximum(n, 1.0)
    return jnp.where(n > 0, mean, jnp.full_like(mean, jnp.nan))


def terms_from_metrics(metrics: dict[str, Array], ok: Array, vehicle: Vehicle) -> dict[str, Array]:
    """The raw ``grip`` and ``pitch`` terms from per-seed metrics (failed seeds left out).

    With no successful seed the terms are NaN.

    Example:
        >>> import hics_jax, jax.numpy as jnp, numpy as np
        >>> s = hics_jax.load_setup("bs19-passive")
        >>> res = hics_jax.simulate(s, hics_jax.ConstantSpeed(duration=0.5), np.arange(2),
        ...                         chunk_size=1)
        >>> t = terms_from_metrics(res.metrics, jnp.asarray(res.status) == 0, s.vehicle)
        >>> sorted(t), 0.0 < float(t["grip"]) < 1.0, float(t["pitch"]) > 0.0
        (['grip', 'pitch'], True, True)
        >>> t1 = terms_from_metrics(res.metrics, jnp.asarray([True, False]), s.vehicle)
        >>> bool(t1["pitch"] == res.metrics["pitch_std"][0])  # seed 1 "failed": left out
        True
    """
    fz = static_wheel_loads(vehicle)
    rel = jnp.stack([metrics[f"tyre_load_{w}_std"] / fz[i] for i, w in enumerate(WHEELS)])
    return {
        "grip": _masked_mean(jnp.mean(rel, axis=0), ok),
        "pitch": _masked_mean(metrics["pitch_std"], ok),
    }


def evaluate_terms(
    setup: Setup, problem: Problem, seeds: np.ndarray
) -> tuple[Terms, Array]:
    """Simulate ``setup`` on every scenario of ``problem`` and return the raw terms.

    Differentiable in the setup's float leaves. Returns ``({scenario: {"grip", "pitch"}},
    n_failed)``.

    Example:
        >>> import hics_jax, numpy as np
        >>> p = Problem(scenarios=make_scenarios("constant", duration=0.5))
        >>> terms, n_failed = evaluate_terms(hics_jax.load_setup("bs19-passive"), p,
        ...                                  np.arange(1))
        >>> sorted(terms), sorted(terms["constant"]), int(n_failed)
        (['constant'], ['grip', 'pitch'], 0)
    """
    terms: Terms = {}
    n_failed = jnp.zeros((), jnp.int32)
    for sc in problem.scenarios:
        res = simulate(
            setup, sc, seeds, master_seed=problem.master_seed, road=problem.road,
            solver=problem.solver, chunk_size=len(seeds), devices=problem.devices,
        )
        ok = jnp.asarray(res.status) == 0
        terms[sc.name] = terms_from_metrics(res.metrics, ok, setup.vehicle)
        n_failed = n_failed + jnp.sum(~ok).astype(jnp.int32)
    return terms, n_failed


class PreparedScenario(NamedTuple):
    """One scenario made ready for a jitted objective: its trace and its static config."""

    name: str
    trace: LapTrace
    config: BatchConfig


def prepare_problem(setup: Setup, problem: Problem) -> tuple[PreparedScenario, ...]:
    """Build every scenario's trace and batch config once, from the concrete ``setup``.

    The traces depend on the vehicle only, which the optimiser never frees, so they can be
    built outside ``jax.jit`` and held fixed: :func:`prepared_terms` then needs no concrete
    value and a whole training step (value and gradient) compiles once.

    Example:
        >>> import hics_jax
        >>> p = Problem(scenarios=make_scenarios("constant", duration=0.5))
        >>> [(s.name, s.trace.distance) for s in prepare_problem(
        ...     hics_jax.load_setup("bs19-passive"), p)]
        [('constant', 12.5)]
    """
    out = []
    for sc in problem.scenarios:
        _, man = prepare(setup, sc)
        out.append(PreparedScenario(sc.name, man,
                                    BatchConfig.for_trace(man, problem.road, problem.solver)))
    return tuple(out)


def prepared_terms(
    setup: Setup, prepared: Sequence[PreparedScenario], seeds: ArrayLike, master_seed: int
) -> tuple[Terms, Array]:
    """:func:`evaluate_terms` on prepared scenarios: pure, so ``jax.jit`` can wrap it.

    Equal to :func:`evaluate_terms` (the same engine core on one device), seed by seed.
    """
    terms: Terms = {}
    n_failed = jnp.zeros((), jnp.int32)
    for name, man, cfg in prepared:
        s = setup.astype(man.v.dtype)
        out = solve_batch(s, man, jnp.asarray(seeds), jnp.asarray(master_seed), cfg)
        ok = out.status == 0
        terms[name] = terms_from_metrics(out.metrics, ok, setup.vehicle)
        n_failed = n_failed + jnp.sum(~ok).astype(jnp.int32)
    return terms, n_failed


def combine(terms: Terms, norm: Terms, weights: Weights) -> Array:
    """``J``: the weighted, normalised terms averaged over the scenarios.

    Example:
        >>> import jax.numpy as jnp
        >>> norm = {"constant": {"grip": jnp.asarray(0.10), "pitch": jnp.asarray(2e-3)}}
        >>> terms = {"constant": {"grip": jnp.asarray(0.09), "pitch": jnp.asarray(2e-3)}}
        >>> round(float(combine(norm, norm, Weights())), 12)  # the baseline scores 1
        1.0
        >>> round(float(combine(terms, norm, Weights())), 12)  # 0.5 * 0.9 + 0.5 * 1.0
        0.95
    """
    parts = [
        weights.grip * t["grip"] / norm[k]["grip"] + weights.pitch * t["pitch"] / norm[k]["pitch"]
        for k, t in terms.items()
    ]
    return sum(parts[1:], parts[0]) / len(parts)


def summarize_terms(terms: Terms, norm: Terms, weights: Weights) -> dict:
    """Plain floats for reports: ``J``, and each term raw and normalised, per scenario.

    Example:
        >>> import jax.numpy as jnp
        >>> norm = {"constant": {"grip": jnp.asarray(0.10), "pitch": jnp.asarray(2e-3)}}
        >>> terms = {"constant": {"grip": jnp.asarray(0.09), "pitch": jnp.asarray(2e-3)}}
        >>> out = summarize_terms(terms, norm, Weights())
        >>> round(out["objective"], 12), sorted(out["scenarios"]["constant"])
        (0.95, ['grip', 'grip_normalised', 'pitch_normalised', 'pitch_std_rad'])
        >>> round(out["scenarios"]["constant"]["grip_normalised"], 12)
        0.9
    """
    out = {"objective": float(combine(terms, norm, weights)), "scenarios": {}}
    for k, t in terms.items():
        out["scenarios"][k] = {
            "grip": float(t["grip"]),
            "pitch_std_rad": float(t["pitch"]),
            "grip_normalised": float(t["grip"] / norm[k]["grip"]),
            "pitch_normalised": float(t["pitch"] / norm[k]["pitch"]),
        }
    return out


def cost_timing(t_vg: list[float], t_fwd: list[float], n_train: int) -> dict:
    """Median value-and-gradient time, forward time per seed and their per-seed ratio.

    The first call of each compiles, so it is left out where there are more.

    Example:
        >>> cost_timing([9.0, 2.0, 2.0], [9.0, 0.5], n_train=2)["grad_cost_ratio"]
        2.0
        >>> cost_timing([], [0.5], n_train=2)
        {}
    """
    vg, fw = t_vg[1:] or t_vg, t_fwd[1:] or t_fwd
    if not (vg and fw):
        return {}
    return {"value_and_grad_s": float(np.median(vg)), "forward_per_seed_s": float(np.median(fw)),
            "grad_cost_ratio": float(np.median(vg)) / n_train / float(np.median(fw))}
