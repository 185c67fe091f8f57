"""Training loop: optax Adam on log-parameters, held-out validation, early stopping, resume.

The objective is a sample-average approximation: the road seeds are fixed (train seeds
``0 … N-1``), so ``J(θ)`` is deterministic and smooth and its gradient is exact, taken by
reverse mode through the diffrax solve. Generalisation is checked on held-out seeds
(``val_offset …``, by default 10000 on), which the optimiser never sees.

Optimiser: ``optax.chain(clip_by_global_norm(clip), adam(lr))``. Adam normalises each
parameter's step by its own gradient scale, which matters here: in log space the pitch
damper's sensitivity and the bounce spring's differ by orders of magnitude, and plain
gradient descent would need a learning rate per parameter. The learning rate is then a
relative change per step (0.05 ≈ 5%). Clipping the global norm before Adam keeps one
outlier gradient (a seed close to wheel lift-off, or the first steps into the penalty) from
inflating Adam's second-moment estimate for many steps afterwards.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._errors import InputError
from .._io import atomic_write_text
from .._setup import Setup
from .._xla import jit
from ..laptime import AxleLapConfig, LapTimeConfig
from ._constraints import Limits, constraint_report, penalty
from ._laptime import OBJECTIVES, LapTimeEvaluator
from ._objective import (
    PreparedScenario,
    Problem,
    Weights,
    combine,
    cost_timing,
    evaluate_terms,
    prepare_problem,
    prepared_terms,
    summarize_terms,
)
from ._params import (
    Params,
    apply_params,
    check_startable,
    get_values,
    log_bounds,
    parse_free,
    to_physical,
    zero_params,
)

GRADIENT_MODES = ("auto", "reverse", "forward")
# Forward mode carries one tangent per free parameter through the solve; reverse mode one
# backward sweep whatever their number. Measured on the paper's cars
# (benchmarks/results/HISTORY.md, "forward-mode gradients"), forward mode is the cheaper for
# up to three parameters (the passive car's three springs: 2.2 against 3.6 forward passes),
# and about equal for the HIS's three springs.
FORWARD_MODE_MAX_FREE = 3


@dataclass(frozen=True)
class TrainConfig:
    """How long and how carefully to train, and how to take the gradient.

    Attributes:
        steps: the most gradient steps.
        lr: Adam's learning rate, in log-parameter units (0.05 ≈ 5% per step).
        clip_norm: the global-norm clip of the gradient.
        n_train: training seeds, indices ``0 … n_train-1``.
        n_val: held-out seeds, indices ``val_offset … val_offset + n_val - 1``.
        val_offset: first held-out seed index.
        val_every: validate every this many steps (and at the start and end).
        patience: stop after this many validations without an improvement of the best
            held-out objective by more than ``min_delta``.
        min_delta: the improvement that counts.
        bound_factor: parameters without explicit bounds stay within ``[p0/F, p0 F]``;
            None for no default bound.
        gradient: ``"reverse"`` (backpropagation through the solve, checkpointed at every
            step), ``"forward"`` (``jax.jacfwd`` through ``diffrax.ForwardMode``: one tangent
            per free parameter, nothing stored), or ``"auto"``: forward mode for at most
            :data:`FORWARD_MODE_MAX_FREE` free parameters, where it is the cheaper
            (docs/optimisation.md), reverse mode otherwise.

    Example:
        >>> cfg = TrainConfig(steps=10, n_train=2, n_val=2)
        >>> cfg.lr, cfg.val_offset, cfg.bound_factor  # the defaults kept
        (0.05, 10000, 4.0)
        >>> try:
        ...     TrainConfig(lr=0)
        ... except ValueError as err:  # an InputError, one line naming the key
        ...     print(err)
        lr: must be a finite number > 0, got 0
    """

    steps: int = 40
    lr: float = 0.05
    clip_norm: float = 1.0
    n_train: int = 12
    n_val: int = 12
    val_offset: int = 10_000
    val_every: int = 5
    patience: int = 3
    min_delta: float = 1e-4
    bound_factor: float | None = 4.0
    gradient: str = "auto"

    def __post_init__(self):
        for k in ("steps", "n_train", "n_val", "val_every", "patience"):
            v = getattr(self, k)
            if not (isinstance(v, int) and v >= (0 if k == "steps" else 1)):
                raise InputError(f"{k}: must be a positive integer, got {v!r}")
        for k in ("lr", "clip_norm"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"{k}: must be a finite number > 0, got {v!r}")
        if self.bound_factor is not None and not self.bound_factor > 1:
            raise InputError(f"bound_factor: must be > 1, got {self.bound_factor!r}")
        if self.gradient not in GRADIENT_MODES:
            raise InputError(f"gradient: expected one of {', '.join(GRADIENT_MODES)}, got "
                             f"{self.gradient!r}")

    def gradient_mode(self, n_free: int) -> str:
        """``"forward"`` or ``"reverse"``: how a run with ``n_free`` free parameters
        differentiates its objective.

        Example:
            >>> [TrainConfig().gradient_mode(n) for n in (2, 3, 6)]
            ['forward', 'forward', 'reverse']
        """
        if self.gradient != "auto":
            return self.gradient
        return "forward" if n_free <= FORWARD_MODE_MAX_FREE else "reverse"


@dataclass
class OptimizeResult:
    """What :func:`optimize` returns.

    Attributes:
        setup: the best setup (by held-out objective, feasible first).
        baseline: the starting setup.
        free: the free parameter names.
        initial, final: ``{"train": ..., "val": ...}`` objective summaries (see
            :func:`~hics_jax.optimize.summarize_terms`) of the baseline and the best setup.
        constraints: ``{"initial": ..., "final": ...}`` from
            :func:`~hics_jax.optimize.constraint_report`.
        parameters: ``{name: {"initial", "final", "unit"}}``.
        history: one dict per step (``step``, ``loss``, ``objective``, ``penalty``,
            ``grad_norm``, and ``val_objective`` on validation steps).
        best_step: the step whose parameters were kept (0 = the baseline).
        stopped_early: whether early stopping ended the run.
        steps_run: gradient steps taken (for :func:`random_search`, the number of draws).
        n_failed_seeds: failed training-seed solves summed over the gradient steps (for
            :func:`random_search`, over the baseline and the draws).
        timing: wall time, the gradient's mode (``"forward"`` or ``"reverse"``) and the
            measured cost of a value-and-gradient vs a forward pass.

    Example:
        >>> import hics_jax
        >>> r = optimize(hics_jax.load_setup("bs19-passive"), "k_f",
        ...              problem=Problem(scenarios=(hics_jax.ConstantSpeed(duration=0.5),)),
        ...              config=TrainConfig(steps=0, n_train=1, n_val=1), progress=False)
        >>> r.free, r.best_step, r.steps_run, r.stopped_early  # no steps: the baseline is kept
        (('k_f',), 0, 0, False)
        >>> j = r.as_json()
        >>> j["feasible"], {k: round(v, 12) for k, v in j["improvement"].items()}
        (True, {'train': 0.0, 'val': 0.0})
    """

    setup: Setup
    baseline: Setup
    free: tuple[str, ...]
    initial: dict
    final: dict
    constraints: dict
    parameters: dict
    history: list[dict]
    best_step: int
    stopped_early: bool
    steps_run: int
    n_failed_seeds: int
    timing: dict = field(default_factory=dict)

    def as_json(self) -> dict:
        return {
            "free": list(self.free),
            "initial": self.initial,
            "final": self.final,
            "improvement": {
                k: 1.0 - self.final[k]["objective"] / self.initial[k]["objective"]
                for k in ("train", "val")
            },
            "constraints": self.constraints,
            "feasible": all(c["satisfied"] for c in self.constraints["final"].values()),
            "parameters": self.parameters,
            "best_step": self.best_step,
            "steps_run": self.steps_run,
            "stopped_early": self.stopped_early,
            "n_failed_seeds": self.n_failed_seeds,
            "timing": self.timing,
            "history": self.history,
        }


def make_optimizer(lr: float, clip_norm: float) -> optax.GradientTransformation:
    """``clip_by_global_norm`` then Adam (see the module docstring for why).

    Example:
        >>> import jax, jax.numpy as jnp
        >>> opt = make_optimizer(lr=0.05, clip_norm=1.0)
        >>> theta = {"k_f": jnp.asarray(0.0)}
        >>> with jax.numpy_dtype_promotion("standard"):  # optax mixes int32 and floats
        ...     updates, _ = opt.update({"k_f": jnp.asarray(100.0)}, opt.init(theta), theta)
        >>> round(float(updates["k_f"]), 6)  # Adam's first step is -lr, whatever the scale
        -0.05
    """
    return optax.chain(optax.clip_by_global_norm(clip_norm), optax.adam(lr))


def _project(theta: Params, lo: Params, hi: Params) -> Params:
    return {n: jnp.clip(v, lo[n], hi[n]) for n, v in theta.items()}


def _to_list(tree) -> list:
    return [np.asarray(x).tolist() for x in jax.tree_util.tree_leaves(tree)]


def _from_list(template, leaves: list):
    ref = jax.tree_util.tree_leaves(template)
    if len(ref) != len(leaves):
        raise InputError("resume: checkpoint does not match this optimiser state")
    arrs = [jnp.asarray(np.asarray(v, dtype=np.asarray(r).dtype)) for v, r in zip(leaves, ref,
                                                                                 strict=True)]
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(template), arrs)


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON to ``path`` atomically (never half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(obj))


def _fingerprint(setup, free, problem, weights, limits, cfg, objective="grip-pitch",
                 laptime=None) -> dict:
    c = asdict(cfg)
    c.pop("steps")  # a resumed run may go further
    return {
        "objective": objective,
        "laptime": None if laptime is None else repr(laptime),
        "setup": setup.name,
        "model": setup.model,
        "free": list(free),
        "scenarios": [s.describe() for s in problem.scenarios],
        "master_seed": problem.master_seed,
        "weights": asdict(weights),
        "limits": asdict(limits),
        "train": json.loads(json.dumps(c)),
        "baseline": {n: np.asarray(v).tolist()
                     for n, v in get_values(setup, free).items()},
    }


def _loss(theta, base, setup, traces, norm_train, seeds, statics):
    scenarios, master_seed, weights, limits = statics
    s = apply_params(setup, theta, base)
    prepared = [PreparedScenario(name, tr, cfg)
                for (name, cfg), tr in zip(scenarios, traces, strict=True)]
    terms, n_failed = prepared_terms(s, prepared, seeds, master_seed)
    j = combine(terms, norm_train, weights)
    pen = penalty(s, limits)
    return j + pen, (j, pen, terms, n_failed)


# One compiled training step per problem shape, shared by every run and resume in a process:
# an eager grad would re-trace the whole solve at every step. The traces are arguments, built
# once from the baseline outside the jit (the optimiser never frees the vehicle).
_train_step = jit(jax.value_and_grad(_loss, has_aux=True), static_argnums=(6,))


def _value_and_jacfwd(theta, *rest):
    """:func:`_loss` and its gradient by forward mode, shaped as ``value_and_grad``'s."""
    def loss_twice(th):  # the loss as the aux output too: one forward solve
        loss, aux = _loss(th, *rest)
        return loss, (loss, aux)

    g, (loss, aux) = jax.jacfwd(loss_twice, has_aux=True)(theta)
    return (loss, aux), g


_train_step_forward = jit(_value_and_jacfwd, static_argnums=(6,))


def _forward_mode(cfg):
    """A scenario's batch config with the forward-mode loop that ``jax.jacfwd`` needs (the
    checkpointed reverse-mode loop has no forward derivative)."""
    return dataclasses.replace(
        cfg, solver=dataclasses.replace(cfg.solver, adjoint=diffrax.ForwardMode()))


class _Evaluator:
    """The objective pieces of one run: baseline norms, the loss and its gradient."""

    def __init__(self, setup, free, problem, weights, limits, cfg):
        self.setup, self.problem, self.weights, self.limits = setup, problem, weights, limits
        self.base = get_values(setup, free)
        check_startable(self.base)
        self.train_seeds = np.arange(cfg.n_train)
        self.val_seeds = np.arange(cfg.val_offset, cfg.val_offset + cfg.n_val)
        self.norm_train, _ = evaluate_terms(setup, problem, self.train_seeds)
        self.norm_val, self.val_failed0 = evaluate_terms(setup, problem, self.val_seeds)
        for nm in (self.norm_train, self.norm_val):
            for sc, t in nm.items():
                for k, v in t.items():
                    if not (np.isfinite(float(v)) and float(v) > 0):
                        raise InputError(
                            f"baseline {sc} {k} term is {float(v)!r}: the baseline setup "
                            "cannot be used to normalise the objective"
                        )
        prepared = prepare_problem(setup, problem)
        self.traces = tuple(p.trace for p in prepared)
        self.gradient = cfg.gradient_mode(len(self.base))
        forward = self.gradient == "forward"
        self.statics = (tuple((p.name, _forward_mode(p.config) if forward else p.config)
                              for p in prepared), problem.master_seed, weights, limits)
        self._step = _train_step_forward if forward else _train_step
        self.t_fwd: list[float] = []
        self.t_vg: list[float] = []

    def setup_at(self, theta: Params) -> Setup:
        return apply_params(self.setup, theta, self.base)

    def value_and_grad(self, theta):
        t0 = time.perf_counter()
        (loss, (j, pen, terms, nf)), g = self._step(theta, self.base, self.setup, self.traces,
                                                    self.norm_train, self.train_seeds,
                                                    self.statics)
        jax.block_until_ready(g)
        self.t_vg.append(time.perf_counter() - t0)
        return float(loss), float(j), float(pen), terms, int(nf), g

    def evaluate(self, theta, which: str) -> tuple[dict, float, int]:
        """Forward only: the summary on ``"train"`` or ``"val"`` seeds and the penalty."""
        s = self.setup_at(theta)
        seeds, norm = ((self.train_seeds, self.norm_train) if which == "train"
                       else (self.val_seeds, self.norm_val))
        t0 = time.perf_counter()
        terms, nf = evaluate_terms(s, self.problem, seeds)
        summ = summarize_terms(terms, norm, self.weights)
        self.t_fwd.append((time.perf_counter() - t0) / len(seeds))
        return summ, float(penalty(s, self.limits)), int(nf)

    def timing(self) -> dict:
        return {"gradient": self.gradient,
                **cost_timing(self.t_vg, self.t_fwd, len(self.train_seeds))}


# What the training loop drives: the grip-and-pitch terms or the lap time.
Evaluator = _Evaluator | LapTimeEvaluator


def _make_evaluator(setup, free, problem, weights, limits, cfg, objective, laptime):
    """The evaluator of ``objective``: grip and pitch, or the lap time."""
    if objective == "grip-pitch":
        return _Evaluator(setup, free, problem, weights, limits, cfg)
    if objective != "laptime":
        raise InputError(f"objective: expected one of {', '.join(OBJECTIVES)}, "
                         f"got {objective!r}")
    from ..laptime import LapTimeConfig

    if cfg.gradient == "forward":  # "auto" takes reverse mode here
        raise InputError("gradient: the lap-time objective is differentiated in reverse "
                         "mode only (gradient = 'reverse' or 'auto')")
    lcfg = laptime or LapTimeConfig(master_seed=problem.master_seed)
    return LapTimeEvaluator(setup, free, lcfg, limits, np.arange(cfg.n_train),
                            np.arange(cfg.val_offset, cfg.val_offset + cfg.n_val))


def _better(cand: tuple[bool, float], best: tuple[bool, float], min_delta: float) -> bool:
    """Finite beats non-finite; then feasible beats infeasible; then lower objective + penalty.

    A non-finite objective means every seed of the evaluation failed: never the best.
    """
    if not math.isfinite(cand[1]):
        return False
    if not math.isfinite(best[1]):
        return True
    if cand[0] != best[0]:
        return cand[0]
    return cand[1] < best[1] - min_delta


def optimize(
    setup: Setup,
    free: str | tuple[str, ...] | None = None,
    *,
    problem: Problem | None = None,
    weights: Weights | None = None,
    limits: Limits | None = None,
    bounds: dict[str, tuple[float, float]] | None = None,
    config: TrainConfig | None = None,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    progress: bool | None = None,
    objective: str = "grip-pitch",
    laptime: LapTimeConfig | AxleLapConfig | None = None,
) -> OptimizeResult:
    """Tune the free parameters of ``setup`` for grip and pitch (or for lap time), subject to
    the constraints.

    Args:
        setup: the baseline (the start point and the normaliser of the objective).
        free: parameter names (see :mod:`hics_jax.optimize._params`), or None for the
            model's stiffnesses and dampings.
        problem: scenarios, road, solver (default: 8 s at 25 m/s).
        weights: objective weights (default 0.5 / 0.5).
        limits: constraint limits (default :class:`Limits`).
        bounds: physical ``(lower, upper)`` per parameter name.
        config: the training settings.
        checkpoint: a JSON file written atomically after every step.
        resume: continue from ``checkpoint`` if it exists (it must be of the same run).
        progress: a tqdm bar on stderr (default: when stderr is a terminal).
        objective: ``"grip-pitch"`` (the weighted terms over ``problem``'s scenarios) or
            ``"laptime"`` (the mean ride-coupled lap time over the training seeds, see
            :mod:`hics_jax.optimize._laptime`; ``problem`` and ``weights`` are then unused).
        laptime: the lap-time settings for ``objective="laptime"`` (track, road, fixed
            point; default :class:`~hics_jax.laptime.LapTimeConfig` at ``problem``'s master
            seed). An :class:`~hics_jax.laptime.AxleLapConfig` takes the axle-limited lap,
            differentiated through its fixed point.

    Returns:
        An :class:`OptimizeResult`.

    Example:
        >>> import hics_jax
        >>> from hics_jax.optimize import optimize, Problem, TrainConfig, make_scenarios
        >>> r = optimize(hics_jax.load_setup("bs19-passive"), "k_f",
        ...              problem=Problem(scenarios=make_scenarios("constant", duration=0.5)),
        ...              config=TrainConfig(steps=0, n_train=1, n_val=1), progress=False)
        >>> round(r.initial["train"]["objective"], 12)
        1.0
    """
    t_start = time.perf_counter()
    problem = problem or Problem()
    weights = weights or Weights()
    limits = limits or Limits()
    cfg = config or TrainConfig()
    free = parse_free(free if free is None or isinstance(free, str) else list(free),
                      setup.model)
    # Bounds are checked before the baseline's solves compile: a bad table costs no time.
    lo, hi = log_bounds(get_values(setup, free), bounds or {}, cfg.bound_factor)
    ev = _make_evaluator(setup, free, problem, weights, limits, cfg, objective, laptime)
    opt = make_optimizer(cfg.lr, cfg.clip_norm)
    theta = zero_params(ev.base)
    fp = _fingerprint(setup, free, problem, weights, limits, cfg, objective, laptime)
    ckpt = Path(checkpoint) if checkpoint else None
    if resume and ckpt is None:
        raise InputError("resume: needs a checkpoint to resume from (use checkpoint)")
    if resume and ckpt.exists():
        st = _load_checkpoint(ckpt, fp, opt.init(theta))
    else:
        st = _TrainState(theta=theta, opt_state=opt.init(theta), patience_left=cfg.patience)
        st.history.append({"step": 0, **_validate(ev, st, 0, theta, cfg)})

    show = sys.stderr.isatty() if progress is None else progress
    from tqdm.auto import tqdm

    bar = tqdm(total=cfg.steps, initial=min(st.step, cfg.steps), desc=f"optimize {setup.name}",
               unit="step", file=sys.stderr, disable=not show, leave=False)
    try:
        while st.step < cfg.steps and not st.stopped_early:
            rec = _adam_step(ev, opt, st, lo, hi)
            if st.step % cfg.val_every == 0 or st.step == cfg.steps:
                rec.update(_validate(ev, st, st.step, st.theta, cfg))
                st.stopped_early = st.patience_left <= 0 and st.step < cfg.steps
            st.history.append(rec)
            bar.update(1)
            bar.set_postfix(J=f"{rec['objective']:.4f}",
                            val=f"{st.best[1]:.4f}" if st.best else "-")
            if ckpt is not None:
                write_json_atomic(ckpt, _checkpoint(st, fp))
    finally:
        bar.close()

    zero = zero_params(ev.base)
    best_setup, initial, final, params = _before_after(ev, free, zero, st.best[3])
    timing = {"wall_time_s": time.perf_counter() - t_start, **ev.timing()}
    return OptimizeResult(
        setup=best_setup, baseline=setup, free=free, initial=initial, final=final,
        constraints={"initial": constraint_report(setup, limits),
                     "final": constraint_report(best_setup, limits)},
        parameters=params, history=st.history, best_step=int(st.best[2]),
        stopped_early=st.stopped_early, steps_run=st.step, n_failed_seeds=st.n_failed,
        timing=timing,
    )


@dataclass
class _TrainState:
    """Everything a training run carries from step to step (and through a checkpoint)."""

    theta: Params
    opt_state: Any
    patience_left: int
    step: int = 0
    history: list = field(default_factory=list)
    stopped_early: bool = False
    best: tuple | None = None  # (feasible, score, step, theta)
    n_failed: int = 0  # failed seeds in this process's steps (not saved)


def _validate(ev: Evaluator, st: _TrainState, step: int, th: Params, cfg: TrainConfig) -> dict:
    """Score ``th`` on the held-out seeds; keep it if it is the best so far."""
    summ, pen, _ = ev.evaluate(th, "val")
    cand = (pen == 0.0, summ["objective"] + pen)
    if st.best is None or _better(cand, st.best[:2], cfg.min_delta):
        st.best = (cand[0], cand[1], step, th)
        st.patience_left = cfg.patience
    else:
        st.patience_left -= 1
    return {"val_objective": summ["objective"], "val_penalty": pen}


def _adam_step(ev: Evaluator, opt, st: _TrainState, lo: Params, hi: Params) -> dict:
    """One gradient step on the training seeds (skipped if the loss or gradient is not
    finite); the history record of it."""
    loss, j, pen, _, nf, g = ev.value_and_grad(st.theta)
    st.n_failed += nf
    gnorm = float(optax.tree.norm(g))
    rec = {"step": st.step + 1, "loss": loss, "objective": j, "penalty": pen, "grad_norm": gnorm}
    if math.isfinite(loss) and math.isfinite(gnorm):
        # optax mixes its int32 step count with floats: allow that under the strict
        # promotion the tests (and careful users) switch on.
        with jax.numpy_dtype_promotion("standard"):
            updates, st.opt_state = opt.update(g, st.opt_state, st.theta)
            st.theta = _project(optax.apply_updates(st.theta, updates), lo, hi)
    else:
        rec["skipped"] = True  # a non-finite loss or gradient: keep θ, say so
    st.step += 1
    return rec


def _checkpoint(st: _TrainState, fp: dict) -> dict:
    return {
        "fingerprint": fp, "step": st.step,
        "theta": {n: np.asarray(v).tolist() for n, v in st.theta.items()},
        "opt_state": _to_list(st.opt_state), "history": st.history,
        "patience_left": st.patience_left, "stopped_early": st.stopped_early,
        "best": [bool(st.best[0]), float(st.best[1]), int(st.best[2]),
                 {n: np.asarray(v).tolist() for n, v in st.best[3].items()}],
    }


def _load_checkpoint(ckpt: Path, fp: dict, opt_state) -> _TrainState:
    """The state saved in ``ckpt``, which must come from the run ``fp`` describes."""
    try:
        saved = json.loads(ckpt.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise InputError(f"resume: cannot read checkpoint {ckpt} ({err})") from None
    if saved.get("fingerprint") != json.loads(json.dumps(fp)):
        raise InputError(f"resume: checkpoint {ckpt} was written by a different run "
                         "(setup, free parameters, problem or settings differ)")
    best = tuple(saved["best"])
    return _TrainState(
        theta={n: jnp.asarray(np.asarray(v, float)) for n, v in saved["theta"].items()},
        opt_state=_from_list(opt_state, saved["opt_state"]),
        patience_left=int(saved["patience_left"]), step=int(saved["step"]),
        history=saved["history"], stopped_early=bool(saved["stopped_early"]),
        best=(best[0], best[1], best[2], {n: jnp.asarray(np.asarray(v, float))
                                          for n, v in best[3].items()}),
    )


def random_search(
    setup: Setup,
    free: str | tuple[str, ...] | None = None,
    *,
    samples: int = 100,
    seed: int = 0,
    problem: Problem | None = None,
    weights: Weights | None = None,
    limits: Limits | None = None,
    bounds: dict[str, tuple[float, float]] | None = None,
    config: TrainConfig | None = None,
    progress: bool | None = None,
    objective: str = "grip-pitch",
    laptime: LapTimeConfig | AxleLapConfig | None = None,
) -> OptimizeResult:
    """Gradient-free baseline: ``samples`` log-uniform draws inside the bounds.

    Each draw costs one forward solve of the training seeds; the best draw (feasible first,
    then the lowest training objective + penalty; the baseline counts as draw 0) is then
    scored on the held-out seeds. The bounds are those :func:`optimize` uses (by default
    ``[p0/4, 4 p0]``), so both methods search the same box. ``config`` supplies the seeds and
    the bounds; its ``steps`` and learning rate are not used. ``objective`` and ``laptime``
    as for :func:`optimize`.

    Example:
        >>> import hics_jax
        >>> r = random_search(hics_jax.load_setup("bs19-passive"), "k_f", samples=1,
        ...                   problem=Problem(scenarios=(hics_jax.ConstantSpeed(duration=0.5),)),
        ...                   config=TrainConfig(n_train=1, n_val=1), progress=False)
        >>> len(r.history), r.steps_run  # the baseline (draw 0) and one draw
        (2, 1)
        >>> r.final["train"]["objective"] <= r.initial["train"]["objective"]  # never worse
        True
        >>> 0.25 <= r.parameters["k_f"]["final"] / r.parameters["k_f"]["initial"] <= 4.0
        True
    """
    t_start = time.perf_counter()
    problem = problem or Problem()
    weights = weights or Weights()
    limits = limits or Limits()
    cfg = config or TrainConfig()
    if not (isinstance(samples, int) and samples >= 1):
        raise InputError(f"samples: must be a positive integer, got {samples!r}")
    free = parse_free(free if free is None or isinstance(free, str) else list(free),
                      setup.model)
    # Bounds are checked before the baseline's solves compile: a bad table costs no time.
    lo, hi = log_bounds(get_values(setup, free), bounds or {}, cfg.bound_factor)
    ev = _make_evaluator(setup, free, problem, weights, limits, cfg, objective, laptime)
    if any(not np.all(np.isfinite(np.asarray(lo[n]))) or not np.all(np.isfinite(
            np.asarray(hi[n]))) for n in lo):
        raise InputError("random search: every free parameter needs finite bounds")
    rng = np.random.default_rng(seed)
    zero = zero_params(ev.base)
    summ, pen, n_failed = ev.evaluate(zero, "train")
    best = (pen == 0.0, summ["objective"] + pen, 0, zero)
    history = [{"step": 0, "objective": summ["objective"], "penalty": pen,
                "best": best[1]}]
    from tqdm.auto import tqdm

    show = sys.stderr.isatty() if progress is None else progress
    for i in tqdm(range(1, samples + 1), desc=f"random {setup.name}", file=sys.stderr,
                  disable=not show, leave=False):
        th = {n: jnp.asarray(rng.uniform(np.asarray(lo[n]), np.asarray(hi[n])))
              for n in free}
        summ, pen, nf = ev.evaluate(th, "train")
        n_failed += nf
        cand = (pen == 0.0, summ["objective"] + pen)
        if _better(cand, best[:2], 0.0):
            best = (cand[0], cand[1], i, th)
        history.append({"step": i, "objective": summ["objective"], "penalty": pen,
                        "best": best[1]})
    best_setup, initial, final, params = _before_after(ev, free, zero, best[3])
    return OptimizeResult(
        setup=best_setup, baseline=setup, free=free, initial=initial, final=final,
        constraints={"initial": constraint_report(setup, limits),
                     "final": constraint_report(best_setup, limits)},
        parameters=params, history=history, best_step=int(best[2]), stopped_early=False,
        steps_run=samples, n_failed_seeds=n_failed,
        timing={"wall_time_s": time.perf_counter() - t_start, **ev.timing()},
    )


def _before_after(ev, free, zero, th_best):
    """The best setup, the objective before/after on train and held-out seeds, and the
    parameters before/after (shared by the gradient method and the random-search baseline)."""
    from .._registry import lookup

    model = ev.setup.model
    best_setup = ev.setup_at(th_best)
    initial = {"train": ev.evaluate(zero, "train")[0], "val": ev.evaluate(zero, "val")[0]}
    final = {"train": ev.evaluate(th_best, "train")[0], "val": ev.evaluate(th_best, "val")[0]}
    p0, p1 = to_physical(zero, ev.base), to_physical(th_best, ev.base)
    params = {n: {"initial": np.asarray(p0[n]).tolist(), "final": np.asarray(p1[n]).tolist(),
                  "unit": lookup(n, model)[model].unit} for n in free}
    return best_setup, initial, final, params
