"""The fixed step the engine takes: the largest that holds the metric tolerance, measured.

A fixed-step method's error on the RMS/std metrics depends on the setup (its stiffness,
its dampers, its tyres) and the scenario, so no single step is right: 2 ms is 30–7000 times
tighter than 0.1% on the paper's cars, and an unstable step for a stiffer HIS. The engine
therefore measures. It solves a small pilot batch (seeds 0-3 of the master seed, the
run's compiled function) on a halving ladder of steps ``h0, h0/2, h0/4, …`` and bounds the
error of each rung from its difference to the next:

    err(h) ≤ |M(h) - M(h/2)| + err(h/2),   err(h/2) ≤ |M(h) - M(h/2)| / (2^p - 1) ≤ d/3

for any method of observed order ``p ≥ 2`` in its asymptotic range (Richardson's argument;
RK4 has ``p = 4``, but the road's C¹ interpolant and the contact law bring the observed
order near 2 on the paper's cars: the ladder measures it, and a lower one loosens the
bound to ``d / (2^p - 1)``). The step chosen is the largest rung whose bound, maximised over
the pilot seeds and the 30 RMS/std metrics, is within :data:`SAFETY` of the tolerance (the
rest covers seeds the pilot did not see); one step between that rung and the next larger,
predicted from the observed order, is tried and kept if its own measured bound passes. ``h0`` is the
method's stability bound times the safety factor, at most :data:`PILOT_START`.

The pilot's bound speaks for seeds like its own. Where a tyre leaves the road or a wheel
meets its bump stop, the equations change at a kink, and a seed's error there stops
following the step smoothly: a seed that spends longer on such kinks than any pilot seed
(its *exposure*, :func:`seed_exposure`) can miss the tolerance by far (``bs19-his`` on the
fs-paper lap at the pilot's 0.45 ms: 13 of 100 seeds over 0.1%, the worst by 7.5%). The
driver therefore checks each such seed by itself after the run (:func:`check_seeds`): it
solves it again at another step (coarser where that is safe, else finer), estimates its
error from the difference, and refines that seed alone until its own estimate holds.
Where the check is coarse, and so costs half a solve, every seed that meets a kink at all
is checked, not only those more exposed than the pilot's (:func:`seeds_to_check`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ._metrics import CONTACT_METRICS, METRICS
from ._step_cache import PilotReference, StepChoice, enclosing_step_cache

PILOT_START = 8e-3  # s: the largest step tried; beyond it the road's cells are undersampled
PILOT_SEEDS = 4  # seeds in the pilot batch
# A one-device run whose chunk is at most this many seeds runs its pilot at the chunk's
# shape (seeds 0-3 repeated), so that the pilot and the run share one compiled function: a
# compile costs seconds, a few more pilot seeds milliseconds. (The pilot always runs on one
# device: the engine's driver asks it so.)
PILOT_SHARED_CHUNK = 8
SAFETY = 0.7  # the pilot's bound must be within this fraction of the tolerance
GUESS_CAP = 0.95  # the step guessed between rungs h and 2h is at most 2 GUESS_CAP h
MAX_HALVINGS = 6  # 8 ms / 2^6 = 0.125 ms: below, a setup is better served by tsit5
# A checked seed tries at most this many finer steps (the HIS lap's worst seeds hold 0.1%
# from an eighth of the pilot's step)
MAX_SEED_HALVINGS = 4
INTEGRALS = tuple(k for k in METRICS if k not in CONTACT_METRICS)
# A rung this much below dt_min (relative) is known to fail without its solve; nearer, it is
# solved (the compiled solve compares in the run's dtype).
BELOW_DT_MIN_SLACK = 1e-6
# A pilot's bar shows only once it has run this long, unless progress was asked for: most
# pilots take well under a second, the HIS's lap several seconds.
PILOT_BAR_DELAY = 2.0  # s


def check_step(solve, h: float, reference: PilotReference, tol: float) -> StepChoice:
    """One step ``h``, of another method, measured against an earlier pilot's finest solve:
    ``err(h) <= |M(h) - M_ref| + err(M_ref)``, the ladder's own bound on its guessed step.

    A ``"pilot"`` choice of ``h`` if that is within :data:`SAFETY` of the tolerance, else a
    ``"pilot failed"`` one (no step) with the bound found.

    Example:
        >>> ref = PilotReference({k: np.array([1.0]) for k in INTEGRALS}, 1e-5)
        >>> near = lambda h: {k: np.array([1.0 + 0.1 * h]) for k in INTEGRALS}
        >>> check_step(near, 4e-3, ref, 1e-3).rule, check_step(near, 8e-3, ref, 1e-3).rule
        ('pilot', 'pilot failed')
    """
    # on the reference's seeds (the pilot's distinct ones): a solve at another chunk's shape
    # repeats them
    n = min(np.size(v) for v in reference.metrics.values())
    got = {k: np.asarray(v)[:n] for k, v in solve(h).items()}
    bound = _worst(got, reference.metrics) + reference.bound
    if np.isfinite(bound) and bound <= SAFETY * tol:
        return StepChoice(h, float(bound), "pilot", tol)
    return StepChoice(None, float(bound), "pilot failed", tol)


def _worst(a: dict, b: dict) -> float:
    """The largest relative difference of the RMS/std metrics, over metrics and seeds (inf
    where any is not finite: a failed rung must never pass)."""
    return float(np.max(_worst_per_seed(a, b)))


def pilot_step(solve, h0: float, tol: float, keep: dict | None = None,
               stop_below: float | None = None) -> StepChoice:
    """Choose the step from pilot solves: ``solve(h) -> metrics dict`` (see module doc).

    A rung whose metrics are not finite (a failed or unstable solve) counts as failing.
    Where a rung held and ``keep`` is a dict, ``keep["reference"]`` is set to the
    :class:`PilotReference` the choice was measured against (its finest solve).

    ``stop_below``: a step another method can take (s). Once a rung ``h`` fails, no step
    above ``0.95 h`` can be chosen (the guess between the next two rungs stays below
    ``1.9 h/2``); where that is at most ``stop_below`` the ladder stops there, with a
    ``"pilot stopped"`` choice (no step), instead of paying its finest rungs to find a step
    the other method beats.

    Example:
        >>> # a fake second-order method: M(h) = 1 + 20 h^2 (relative error 20 h^2)
        >>> fake = lambda h: {k: np.array([1.0 + 20.0 * h**2]) for k in INTEGRALS}
        >>> c = pilot_step(fake, 0.02, 1e-3)
        >>> round(c.step, 4), round(c.error / (20.0 * c.step**2), 3), c.rule
        (0.0056, 1.0, 'pilot')
    """
    target = SAFETY * tol
    h = float(h0)
    coarse = solve(h)
    d_prev, order = None, 2.0
    bound = np.inf
    for _ in range(MAX_HALVINGS + 1):
        fine = solve(0.5 * h)
        d = _worst(coarse, fine)
        if d_prev is not None and d > 0 and d_prev > d:
            # the observed order, for the next estimate; the road's C¹ interpolant and the
            # contact law keep it near 2 on the paper's cars, whatever RK4's formal 4
            order = float(np.clip(np.log2(d_prev / d), 1.0, 4.0))
        tail = d / (2.0 ** min(order, 2.0) - 1.0)  # err(h/2), conservatively
        bound = d + tail
        if np.isfinite(bound) and bound <= target:
            break
        if stop_below is not None and np.isfinite(bound) and GUESS_CAP * h <= stop_below:
            return StepChoice(None, float(bound), "pilot stopped", tol)
        h, coarse, d_prev = 0.5 * h, fine, d
    else:
        # No rung held (a diverging setup): no measured step to offer; the run falls back
        # to the a-priori rule and flags what fails, instead of crawling at the last rung.
        return StepChoice(None, float(bound), "pilot failed", tol)
    choice = StepChoice(h, float(bound), "pilot", tol)
    if keep is not None:
        keep["reference"] = PilotReference(fine, float(tail))
    if h >= h0 or not d > 0:
        return choice
    # One step between h and 2h from the observed order, checked against the same
    # reference M(h/2): err(h') <= |M(h') - M(h/2)| + err(h/2).
    guess = min(2.0 * GUESS_CAP * h, 0.95 * h * (target / bound) ** (1.0 / order))
    if guess <= 1.05 * h:
        return choice
    b2 = _worst(solve(guess), fine) + tail
    if np.isfinite(b2) and b2 <= target:
        return StepChoice(guess, float(b2), "pilot", tol)
    return choice


def pilot_start(h_stable: float, duration: float) -> float:
    """The pilot's first rung: the stable step ``h_stable``, at most :data:`PILOT_START`, as
    a whole step of the run (see :func:`whole_step`).

    Example:
        >>> pilot_start(float("inf"), 24.0), pilot_start(1.5e-3, 24.0)
        (0.008, 0.0015)
    """
    return whole_step(min(PILOT_START, h_stable), float(duration))


def seed_exposure(metrics: dict, lifts: bool, stops: bool) -> np.ndarray:
    """Per seed, the time its wheels spend where the equations have a kink, as a fraction of
    the run summed over the four wheels: lifted (a unilateral tyre, ``lifts``) and on the
    bump stops (``stops``). Zero for a car without either: its equations are smooth.

    Example:
        >>> m = {"contact_loss_FL": np.array([0.0, 0.1]), "bump_stop_RR": np.array([0.2, 0.0])}
        >>> seed_exposure(m, True, False).tolist(), seed_exposure(m, True, True).tolist()
        ([0.0, 0.1], [0.2, 0.1])
    """
    n = len(np.asarray(next(iter(metrics.values()))))
    total = np.zeros(n)
    for k, v in metrics.items():
        if (lifts and k.startswith("contact_loss_")) or (stops and k.startswith("bump_stop_")):
            total = total + np.nan_to_num(np.asarray(v, float))
    return total


def seeds_to_check(exposure: np.ndarray, seed_indices: np.ndarray,
                   pilot_exposure: float | None, coarse: bool) -> np.ndarray:
    """Which seeds of a run :func:`check_seeds` checks by itself, from their exposures.

    Where the check is coarse (a solve at ``2h``: half a solve a seed), every seed that
    meets a kink at all (``exposure > 0``). Where it is fine (a solve at ``h/1.5``: 1.5
    solves a seed), only the seeds more exposed than the pilot's most exposed one
    (``pilot_exposure``), which the pilot's bound does not speak for. The exposure sorts
    seeds only roughly: on the HIS's lap, where every seed's lies within 0.8–1.1 of the
    others', seed 15 at 0.97 of the pilot's was 5% over the tolerance; where a check is
    cheap the run takes no such chance. Never the pilot's own seeds
    (indices ``0 … PILOT_SEEDS - 1``): its bound is theirs.

    Example:
        >>> ex, idx = np.array([0.5, 0.0, 0.3, 0.5]), np.array([2, 10, 11, 12])
        >>> seeds_to_check(ex, idx, 0.4, coarse=False).tolist()
        [False, False, False, True]
        >>> seeds_to_check(ex, idx, 0.4, coarse=True).tolist()
        [False, False, True, True]
    """
    exposure = np.asarray(exposure, float)
    if coarse or pilot_exposure is None:
        exposed = exposure > 0.0
    else:
        exposed = exposure > pilot_exposure
    return exposed & (np.asarray(seed_indices) >= PILOT_SEEDS)


def _worst_per_seed(a: dict, b: dict) -> np.ndarray:
    """Per seed, the largest relative difference of the RMS/std metrics (inf if either is
    not finite: a failed solve never passes)."""
    worst = None
    for k in INTEGRALS:
        x, y = np.asarray(a[k], float), np.asarray(b[k], float)
        rel = np.abs(x - y) / np.maximum(np.abs(y), 1e-300)
        rel = np.where(np.isfinite(rel), rel, np.inf)
        worst = rel if worst is None else np.maximum(worst, rel)
    return worst


@dataclass(frozen=True)
class SeedCheck:
    """What :func:`check_seeds` found for the seeds it was given.

    Attributes:
        step: per seed, the step whose solve the run keeps, s (the run's where it held).
        error: per seed, the estimate of that solve's worst relative error on the RMS/std
            metrics.
        converged: per seed, whether that estimate is within :data:`SAFETY` of the tolerance.
    """

    step: np.ndarray
    error: np.ndarray
    converged: np.ndarray


def coarser_check(h: float, h_first: float, duration: float) -> float | None:
    """The coarser step a seed check at the run's step ``h`` compares with: ``2h`` (whole),
    where that is at most half the pilot's first rung ``h_first``, else None (check finer).

    Within a factor 2 of the first rung the error at ``2h`` can be past the asymptotic
    range, and the difference to it says little of a seed's error at ``h``: on the paper
    case, against 8 ms, 104 of the passive car's 106 lifted seeds of 1,024 looked over 0.1%
    (none was), and three of the HIS's five seeds over 0.1% looked like the rest.

    Example:
        >>> coarser_check(0.5e-3, 8e-3, 24.0), coarser_check(4e-3, 8e-3, 24.0)
        (0.001, None)
    """
    h_check = whole_step(2.0 * h, duration)
    if 2.0 * h_check > h_first * (1 + 1e-9) or h_check < 1.5 * h:
        return None
    return h_check


def seed_ladder(h: float, coarse: bool, duration: float) -> tuple[float, ...]:
    """The finer steps :func:`check_seeds` may try, in order: ``h/2, h/4, h/8, h/16`` after a
    coarser check; without one, ``h/1.5, h/3, h/6, h/12``, so that the check's own solve,
    which every checked seed pays, costs 1.5 solves at ``h`` rather than 2. Whole steps of
    the run (:func:`whole_step`).

    Example:
        >>> [round(x * 1e3, 4) for x in seed_ladder(4e-3, False, 2.0)]
        [2.6667, 1.3333, 0.6667, 0.3333]
    """
    first = whole_step(h / 2.0 if coarse else h / 1.5, duration)
    return tuple(first / 2.0**k for k in range(MAX_SEED_HALVINGS))


def check_seeds(solve, base: dict, h: float, h_check: float | None, tol: float,
                finer: tuple[float, ...] | None = None, h_min: float = 0.0) -> SeedCheck:
    """Check seeds one by one at the run's step ``h``, and refine those that miss.

    ``solve(rows, h) -> metrics`` solves the seeds at positions ``rows`` of ``base`` (their
    metrics at ``h``) at step ``h``. With a coarser ``h_check`` (``r = h_check / h``), each
    seed is first solved there: for a method of order ``p >= 2``, ``err(h) ≈ |M(h) - M(r h)|
    / (r^p - 1) <= d / (r^2 - 1)``. A seed whose estimate misses :data:`SAFETY` of ``tol``
    is solved at the ``finer`` steps in turn (default ``h/2, h/4, h/8, h/16``; never below
    ``h_min``), each estimated from the one before in the same way (``d / (r^2 - 1)``,
    ``r`` their ratio), until its own estimate holds; it then keeps that rung's solve, or,
    if none held, its finest. ``h_check=None`` (no coarser step is safe) starts at the
    first finer step.

    Example:
        >>> # seed 1 has ten times seed 0's error constant: M = 1 + c h^2
        >>> c = np.array([20.0, 200.0])
        >>> solve = lambda rows, h: {k: 1.0 + c[rows] * h**2 for k in INTEGRALS}
        >>> out = check_seeds(solve, solve(np.arange(2), 4e-3), 4e-3, 8e-3, 1e-3)
        >>> (out.step * 1e3).tolist(), out.converged.tolist()
        ([4.0, 1.0], [True, True])
    """
    target = SAFETY * tol
    n = len(np.asarray(base[INTEGRALS[0]]))
    step = np.full(n, float(h))
    error = np.full(n, np.inf)
    converged = np.zeros(n, bool)
    rows = np.arange(n)
    prev = base
    if h_check is not None and h_check > h:
        r = h_check / h
        error = _worst_per_seed(base, solve(rows, h_check)) / (r**2 - 1.0)
        converged = error <= target
        rows = rows[~converged]
        prev = {k: np.asarray(v)[~converged] for k, v in base.items()}
    if finer is None:
        finer = tuple(h / 2.0**k for k in range(1, MAX_SEED_HALVINGS + 1))
    h_prev = float(h)
    for hk in finer:
        if len(rows) == 0 or hk < h_min:
            break
        fine = solve(rows, hk)
        est = _worst_per_seed(fine, prev) / ((h_prev / hk) ** 2 - 1.0)
        finite = np.isfinite(est)
        # a seed keeps its finest finite solve; one that failed keeps what it had
        step[rows[finite]] = hk
        error[rows[finite]] = est[finite]
        ok = est <= target
        converged[rows[ok]] = True
        rows = rows[~ok]
        prev = {k: np.asarray(v)[~ok] for k, v in fine.items()}
        h_prev = hk
    return SeedCheck(step, error, converged)


def pilot_batch(n_dev: int) -> int:
    """The pilot's batch: :data:`PILOT_SEEDS` seeds, rounded up to whole devices."""
    return (max(PILOT_SEEDS, n_dev) + n_dev - 1) // n_dev * n_dev


def pilot_seeds(n_dev: int, chunk: int | None = None) -> np.ndarray:
    """The pilot's seeds: indices ``0 … PILOT_SEEDS - 1`` of the master seed.

    Fixed indices, not the run's: the step, hence every seed's numbers, then depends on the
    setup, the scenario, the road and the master seed only, never on which seeds a run
    asks for, its chunks or its devices. A run's ``chunk`` of at most
    :data:`PILOT_SHARED_CHUNK` seeds sets the batch's shape (the same seeds, repeated), so
    the pilot reuses the run's compiled function.

    Example:
        >>> pilot_seeds(2).tolist(), pilot_seeds(1, chunk=6).tolist()
        ([0, 1, 2, 3], [0, 1, 2, 3, 0, 1])
    """
    n = pilot_batch(n_dev)
    if chunk is not None and n <= chunk <= PILOT_SHARED_CHUNK:
        n = chunk
    return np.arange(n) % PILOT_SEEDS


def _digest(tree) -> str:
    import hashlib

    leaves, treedef = jax.tree_util.tree_flatten(tree)
    hasher = hashlib.sha256(str(treedef).encode())
    for leaf in leaves:
        arr = np.asarray(leaf)
        hasher.update(str((arr.dtype, arr.shape)).encode())
        hasher.update(arr.tobytes())
    return hasher.hexdigest()


def _pilot_bar(progress: bool | None, label: str, what: str = "choosing the step"):
    """A tqdm bar on stderr counting the pilot's solves (or the seed check's: ``what``), or
    None (``progress=False``).

    ``progress=None`` shows it only past :data:`PILOT_BAR_DELAY`, so that a pilot of a
    fraction of a second prints nothing.
    """
    if progress is False:
        return None
    from tqdm.auto import tqdm

    desc = f"{label}: {what}" if label else what
    # every solve redrawn (a long pilot's solves are seconds apart)
    return tqdm(desc=desc, leave=False, delay=0.0 if progress else PILOT_BAR_DELAY,
                mininterval=0.0, miniters=1,
                bar_format="{desc}: {n_fmt} solves [{elapsed}{postfix}]")


def choose_step(setup, man, cfg, master_seed, n_dev, compiled, compiled_roads, road_key,
                chunk=None, progress=None, label="", against=None, exposure=None, cache=None,
                stop_below=None, solved=None):
    """The :class:`StepChoice` for one concrete setup (the driver's hook; see module doc).

    Remembered per setup content, trace, configuration and master seed, so a second run of
    the same case (more seeds, another chunking) takes the same step without a pilot.
    ``chunk`` is the run's chunk size (see :func:`pilot_seeds`); ``progress`` and ``label``
    are the run's, for the pilot's bar (see :func:`_pilot_bar`).

    ``against``: the configuration of another method's pilot of the same case, run earlier
    in this process, whose step this method must beat. That pilot's finest solve is then the
    reference: this method's rungs ``h0, h0/2, …`` down to that step are each solved once and
    bounded against it (:func:`check_step`), and the first that holds is the choice
    (``"pilot failed"`` if none does), instead of a ladder that needs a finer rung of its
    own for every rung (the HIS's lap: one solve instead of four). Remembered apart from the
    ladder's choice. The reference is kept with that pilot's choice, in this process and in
    the store, so the check does not depend on which process ran the pilot; where it is
    missing all the same (a store from elsewhere), the ladder runs as without ``against``.

    ``exposure``: ``metrics -> per-seed array`` (:func:`seed_exposure` for the setup); the
    largest over the pilot's seeds at the chosen step is kept in the choice.

    ``cache``: the :class:`~hics_jax.engine.StepCache` the choice is remembered in (default:
    :func:`~hics_jax.engine.enclosing_step_cache`).

    ``stop_below``: another method's largest step; the ladder stops once this method cannot
    beat it (:func:`pilot_step`). Remembered apart from the whole ladder's choice.

    ``solved``: a dict of this case's pilot solves by step, filled and read here, so that a
    ladder run again after a stopped one (or a check after a ladder) does not solve a rung
    twice. The caller keeps one per method and case.
    """
    from ._stability import setup_stability_bound

    solver = cfg.solver
    if solver.adaptive:
        return StepChoice(None, None, "adaptive", solver.metric_tol)
    if solver.dt is not None:
        return StepChoice(whole_step(float(solver.dt), float(cfg.duration)), None, "fixed",
                          solver.metric_tol)
    if solver.stability_limit is None:  # lawson4: no explicit bound; the pilot finds it
        h_stable = np.inf
    else:
        h_stable = solver.safety * float(setup_stability_bound(setup, solver))
    if solver.metric_tol is None:
        return StepChoice(whole_step(min(solver.dt_max, h_stable), float(cfg.duration)), None,
                          "a-priori", None)
    # Whole steps over the run, so that every step is the same (a clipped last step would
    # cost Lawson RK4 its propagators' recomputation).
    h0 = pilot_start(h_stable, float(cfg.duration))
    # Saving time histories does not change the dynamics: a run with histories takes the
    # step of the same run without them (so its histories belong to those metrics), and
    # does not pilot again.
    cache = enclosing_step_cache() if cache is None else cache
    key = (_digest((setup, man)), dataclasses.replace(cfg, n_save=0), int(master_seed))
    if stop_below is not None and against is None:
        key = (*key, "stop below", float(stop_below))
    reference = None
    if against is not None:
        ref_key = (key[0], dataclasses.replace(against, n_save=0), key[2])
        checked = (*key, "against", ref_key[1])
        stored = cache.get(checked)
        if stored is not None:
            return stored
        reference = cache.reference(ref_key)
        if reference is not None:
            key = checked
    stored = cache.get(key)
    if stored is not None:
        return stored
    seeds = jnp.asarray(pilot_seeds(n_dev, chunk))
    ms = jnp.asarray(master_seed, jnp.int64 if jax.config.jax_enable_x64 else jnp.int32)
    dtype = jnp.dtype(man.v.dtype)
    roads = compiled_roads(road_key, n_dev, dtype)(seeds, ms)
    fn = compiled(cfg, n_dev)

    bar = _pilot_bar(progress, label)
    exposures = {}  # step -> the pilot seeds' largest exposure there
    solved = {} if solved is None else solved

    def solve(h):
        if h in solved:
            metrics, exposures[h] = solved[h]
            return metrics
        metrics = solve_once(h)
        solved[h] = (metrics, exposures.get(h))
        return metrics

    def solve_once(h):
        h_run = whole_step(h, float(cfg.duration))
        if h_run < solver.dt_min * (1.0 - BELOW_DT_MIN_SLACK):
            # The compiled solve flags every seed at a step below dt_min (its loop is sized
            # for dt_min, so it would run out of steps after spending the whole budget):
            # the rung fails as that solve would, without the solve.
            exposures[h] = 0.0
            return {k: np.full(len(seeds), np.nan) for k in INTEGRALS}
        out = fn(setup, man, roads, jnp.asarray(h_run, dtype))
        ok = np.asarray(out.status) == 0
        if exposure is not None:
            seen = np.asarray(exposure({k: np.asarray(v) for k, v in out.metrics.items()}))
            exposures[h] = float(np.max(np.where(ok, seen, 0.0)[:PILOT_SEEDS]))
        if bar is not None:
            bar.set_postfix_str(f"{solver.name} at {h * 1e3:.4g} ms", refresh=False)
            bar.update(1)
        return {k: np.where(ok, np.asarray(out.metrics[k]), np.nan) for k in INTEGRALS}

    keep: dict = {}
    try:
        if reference is not None:
            # down the halving ladder while a step beats the other method's, each rung
            # checked against its reference (so no finer rung of its own is needed)
            h, c = h0, check_step(solve, h0, reference, solver.metric_tol)
            while c.rule != "pilot":
                h = whole_step(0.5 * h, float(cfg.duration))
                if h < reference.step:
                    break
                c = check_step(solve, h, reference, solver.metric_tol)
        else:
            c = pilot_step(solve, h0, solver.metric_tol, keep, stop_below)
    finally:
        if bar is not None:
            bar.close()
    if c.step is not None:
        c = StepChoice(whole_step(c.step, float(cfg.duration)), c.error, c.rule, c.tolerance,
                       exposures.get(c.step))
    reference = None
    if "reference" in keep:  # its distinct seeds only (see pilot_seeds)
        ref = keep["reference"]
        reference = PilotReference(
            {k: np.asarray(v)[:PILOT_SEEDS] for k, v in ref.metrics.items()}, ref.bound, c.step)
    cache.put(key, c, reference)
    return c


# A step within this fraction of a step of dividing the duration already counts as whole.
WHOLE_STEP_SLACK = 1e-9


def whole_step(h: float, duration: float) -> float:
    """The step at or below ``h`` that divides ``duration`` into whole steps.

    diffrax's ``ConstantStepSize`` takes ``dt0`` for its first step and ``T / n`` for the
    rest, so only a whole step makes every step the same length (which Lawson RK4 needs to
    reuse its propagators instead of recomputing them at every step).

    Example:
        >>> whole_step(0.0049, 6.0), whole_step(0.004, 6.0)
        (0.004897959183673469, 0.004)
    """
    return float(duration / np.ceil(duration / h - WHOLE_STEP_SLACK))


def whole_step_traced(h: jax.Array, duration: float | jax.Array) -> jax.Array:
    """:func:`whole_step` of a traced step, inside a compiled solve.

    Example:
        >>> import jax, jax.numpy as jnp
        >>> float(jax.jit(whole_step_traced, static_argnums=1)(jnp.asarray(0.004), 6.0))
        0.004
    """
    return duration / jnp.ceil(duration / h - WHOLE_STEP_SLACK)
