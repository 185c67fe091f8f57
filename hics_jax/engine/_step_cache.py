"""The step pilots' choices, remembered: an explicit object, in memory or backed by a file.

A pilot (engine/_accuracy.py) costs a few small solves, seconds on the HIS's lap. Its choice
depends only on the setup's and trace's values, the run's configuration and the master
seed, so a second run of the same case can take the same step without it. Where that
memory lives is the caller's choice: :func:`simulate` takes a :class:`StepCache`; a run
given none takes that of the enclosing ``with StepCache(...):`` block, and outside any a
fresh one in memory, its own. The ``hics`` command runs each command inside one backed by a
JSON file in the user cache, so that another process running the same case skips the pilot
too. The library keeps none of its own.
"""

from __future__ import annotations

import hashlib
import json
import threading
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np

from .._io import atomic_write_text


@dataclass(frozen=True)
class StepChoice:
    """The step a run took and why.

    Attributes:
        step: the fixed step, s (None for an adaptive method).
        error: the measured bound on the worst relative error of the RMS/std metrics at that
            step (None where nothing was measured).
        rule: ``"pilot"`` (measured here), ``"pilot failed"`` (no rung held: a diverging
            setup; the a-priori step was taken), ``"a-priori"`` (the stability rule capped at
            ``dt_max``: a traced setup, or no tolerance asked), ``"fixed"`` (the user's ``dt``)
            or ``"adaptive"``.
        tolerance: the metric tolerance asked for (None: none).
        exposure: the largest ``seed_exposure`` (engine/_accuracy.py) of the pilot's seeds
            at ``step``: a run's seed beyond it is checked by itself (None: not measured).
    """

    step: float | None
    error: float | None
    rule: str
    tolerance: float | None
    exposure: float | None = None

    def as_json(self) -> dict:
        return dict(step=self.step, error=self.error, rule=self.rule, tolerance=self.tolerance,
                    exposure=self.exposure)


@dataclass(frozen=True)
class PilotReference:
    """A pilot's finest solve (the metrics of its seeds and the bound on their error), and
    the step that pilot chose (None until known)."""

    metrics: dict
    bound: float
    step: float | None = None


MEMORY_ENTRIES = 4096  # choices kept in memory; past it the memory starts again
# Choices kept in a file (a cache, not a record); past it the older half is dropped. A
# study of 288 runs stores about 700 (a choice, and a reference beside some): the file
# must hold a whole study, or a second run of it pilots again from where the file reset.
FILE_ENTRIES = 4096


def source_fingerprint(root: Path | None = None) -> str:
    """A digest of the package's source by content, so that a file-backed cache never
    serves a step chosen by another version of the engine (an edit, a reinstall, a branch
    switch), and serves it again whatever the files' modification times.

    Example:
        >>> a, b = source_fingerprint(), source_fingerprint()
        >>> a == b and len(a) == 64
        True
    """
    root = Path(__file__).resolve().parents[1] if root is None else Path(root)
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


# The cache of the innermost ``with StepCache(...):`` block of this thread or task (None
# outside any). Never assigned: only ``StepCache.__enter__``/``__exit__`` set and reset its
# value, within their block, so a run outside every block sees no one else's cache.
_ENCLOSING: ContextVar[StepCache | None] = ContextVar("hics_jax_step_cache", default=None)


class StepCache:
    """Step choices (and the pilot references beside them) by case.

    Args:
        path: a JSON file that keeps them across processes too (``None``: memory only).
            Runs on a road profile read from a file are never stored there (the file may
            change under the same name).

    A ``with`` block makes it the cache of every run inside that is given none (a study's
    runs, say), and of no run outside it (:func:`enclosing_step_cache`).

    Example:
        >>> from hics_jax.engine import StepChoice, StepCache
        >>> cache = StepCache()
        >>> cache.get(("digest", "config", 0)) is None
        True
        >>> cache.put(("digest", "config", 0), StepChoice(2e-3, 1e-4, "pilot", 1e-3))
        >>> cache.get(("digest", "config", 0)).step
        0.002
        >>> with cache:
        ...     enclosing_step_cache() is cache
        True
        >>> enclosing_step_cache() is cache  # outside the block: a fresh one
        False
    """

    def __init__(self, path: str | Path | None = None):
        self.path = None if path is None else Path(path)
        self._choices: dict = {}
        self._references: dict = {}
        self._fingerprint: str | None = None
        # the file's table as last read or written, and the file's (mtime, size) then: a
        # lookup parses the file again only where another process has written it since
        self._mirror: dict | None = None
        self._mirror_texts: dict = {}  # the mirror's entries as JSON text, by name
        self._mirror_stamp = None
        self._tokens: list = []
        # setups solved side by side (engine/_simulate.py) share one cache: a write of the
        # file is a read, a change and a replace, which two threads must not interleave
        self._lock = threading.Lock()

    def __enter__(self) -> StepCache:
        self._tokens.append(_ENCLOSING.set(self))
        return self

    def __exit__(self, *exc) -> None:
        _ENCLOSING.reset(self._tokens.pop())

    def __repr__(self) -> str:
        return f"StepCache(path={self.path!r}, entries={len(self._choices)})"

    def get(self, key):
        """The choice kept under ``key``, from memory, else from the file; or None."""
        if key in self._choices:
            return self._choices[key]
        entry = self._read(key)
        if entry is None:
            return None
        try:
            choice = StepChoice(**entry)
        except TypeError:  # a file from another layout: measure again
            return None
        self._choices[key] = choice
        return choice

    def reference(self, key):
        """The pilot reference kept with the choice under ``key``, or None."""
        if key in self._references:
            return self._references[key]
        entry = self._read(key, "/reference")
        if entry is None:
            return None
        try:
            metrics = {k: np.asarray(v, float) for k, v in entry["metrics"].items()}
            return PilotReference(metrics, float(entry["bound"]), entry["step"])
        except (TypeError, KeyError, ValueError):
            return None

    def put(self, key, choice, reference=None) -> None:
        """Keep ``choice`` (and the pilot's ``reference``, in the same write, so that a
        process that reads the one reads the other) under ``key``."""
        with self._lock:
            self._put(key, choice, reference)

    def _put(self, key, choice, reference) -> None:
        if len(self._choices) >= MEMORY_ENTRIES:  # together, so a choice keeps its reference
            self._choices.clear()
            self._references.clear()
        self._choices[key] = choice
        if reference is not None:
            self._references[key] = reference
        name = self._file_key(key)
        if name is None:
            return
        try:
            table = dict(self._table())
            texts = dict(self._mirror_texts) if self._mirror is not None else {}
            if len(table) >= FILE_ENTRIES:  # the older half goes (a dict keeps its order)
                table = dict(list(table.items())[len(table) // 2:])
            new = {name: choice.as_json()}
            if reference is not None:
                new[name + "/reference"] = dict(
                    metrics={k: np.asarray(v, float).tolist()
                             for k, v in reference.metrics.items()},
                    bound=reference.bound, step=reference.step)
            table.update(new)
            # each entry serialised once, the file joined from them: a study's table is a
            # megabyte, and dumping it whole at every choice cost 30 ms a choice
            texts.update({k: json.dumps(v) for k, v in new.items()})
            texts = {k: texts[k] if k in texts else json.dumps(table[k]) for k in table}
            self.path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self.path, "{" + ", ".join(
                f"{json.dumps(k)}: {v}" for k, v in texts.items()) + "}")
            self._mirror, self._mirror_texts, self._mirror_stamp = table, texts, self._stamp()
        except OSError:  # a read-only or full cache directory costs the next run a pilot only
            pass

    def clear(self) -> None:
        """Forget what this process remembers (the file, if any, stays)."""
        self._choices.clear()
        self._references.clear()

    def _file_key(self, key) -> str | None:
        if self.path is None:
            return None
        digest, cfg, master_seed, *tag = key
        if getattr(getattr(cfg, "road", None), "profile", None) is not None:
            return None
        if self._fingerprint is None:
            self._fingerprint = source_fingerprint()
        text = f"{self._fingerprint}|{jax.__version__}|{digest}|{cfg!r}|{master_seed}|{tag!r}"
        return hashlib.sha256(text.encode()).hexdigest()

    def _stamp(self):
        try:
            st = self.path.stat()
        except OSError:
            return None
        return (st.st_mtime_ns, st.st_size)

    def _table(self) -> dict:
        stamp = self._stamp()
        if self._mirror is not None and stamp is not None and stamp == self._mirror_stamp:
            return self._mirror
        try:
            table = json.loads(self.path.read_text())
        except (OSError, ValueError):  # no file yet, or a damaged one
            return {}
        table = table if isinstance(table, dict) else {}
        self._mirror, self._mirror_texts, self._mirror_stamp = table, {}, stamp
        return table

    def _read(self, key, suffix: str = ""):
        name = self._file_key(key)
        return None if name is None else self._table().get(name + suffix)


def enclosing_step_cache() -> StepCache:
    """The cache of the innermost enclosing ``with StepCache(...):`` block, else a fresh
    in-memory one (a run given no cache then remembers its choices for itself alone)."""
    cache = _ENCLOSING.get()
    return StepCache() if cache is None else cache
