"""How the library's programs are built by XLA: two options, set per program, never per process.

On CPU, XLA's newer fusion emitters take 1.3-1.8x as long to build this engine's solves as
its classic emitters, and the solves they build run 1.3-1.6x slower (a 14-state car over
rows of seeds is many small elementwise fusions; ``benchmarks/archive/xla_emitters.py``
measures it, ``benchmarks/results/HISTORY.md`` has the numbers). So every solve-like program
the library compiles asks for the classic emitters through ``jax.jit``'s
``compiler_options``, which changes nothing for the user's own programs. (Its road
generator, FFTs and a layout change, keeps XLA's default emitters, which ran it faster.)

The same programs also take their matrix products on the calling thread, not Eigen's thread
pool (``xla_cpu_multi_thread_eigen``): the car's products are 14 x 14 against a few hundred
seeds at most, too small to split, and handing each to the pool and waiting for it cost more
than the product. A step of the step pilot (4 seeds) ran 1.4-2.7x faster so; a 2048-seed run
(a device per core) ran no slower (``benchmarks/results/HISTORY.md``, "2026-12-21").

- A user's ``XLA_FLAGS`` that sets one of the options wins: the library then asks for
  nothing of that option.
- A backend that is not the CPU, or a jaxlib that no longer knows an option, gets nothing of
  it.
- The choice is made at the first compile, not at import, so importing ``hics_jax`` still
  starts no JAX backend.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import numpy as np

# The options asked of every library program on a CPU, and their values (module doc).
CPU_OPTIONS = {"xla_cpu_use_fusion_emitters": False, "xla_cpu_multi_thread_eigen": False}


def _accepted(options: dict[str, Any]) -> bool:
    """Whether this backend builds a program with ``options`` (a jaxlib that does not know
    one refuses it by name)."""
    try:
        jax.jit(lambda x: x, compiler_options=options).lower(np.float32(0)).compile()
    except Exception:  # any refusal means the same: not supported here
        return False
    return True


@functools.cache
def compiler_options() -> dict[str, Any]:
    """The XLA options the library's programs are built with on this backend.

    Returns:
        On a CPU backend, :data:`CPU_OPTIONS` (the classic emitters, products on the calling
        thread), less any that ``XLA_FLAGS`` sets and any this jaxlib does not know; else
        ``{}``.

    Example:
        >>> set(compiler_options()) <= set(CPU_OPTIONS)
        True
    """
    if jax.default_backend() != "cpu":
        return {}
    flags = os.environ.get("XLA_FLAGS", "")
    wanted = {k: v for k, v in CPU_OPTIONS.items() if k not in flags}
    if not wanted or _accepted(wanted):
        return wanted
    return {k: v for k, v in wanted.items() if _accepted({k: v})}


class _LazyJit:
    """A jitted function whose compiler options are read at its first use, not at import.

    Called on traced values (inside a ``jit``, ``grad`` or ``jacfwd`` of the caller's, or of
    the library's own: the optimiser's step holds the constraints), it is staged into the
    enclosing program without options: JAX takes compiler options on the outermost program
    only, and refuses them on a nested one. (A branch on tracers, here only: what it
    changes is how a program is built, never what it computes.)
    """

    def __init__(self, make: Callable, fun: Callable, kwargs: dict[str, Any]):
        # name and docs only: the wrapped function's __dict__ (another _LazyJit's, under a
        # jax.grad) must not overwrite this one's attributes
        functools.update_wrapper(self, fun, updated=())
        self._make, self._fun, self._kwargs = make, fun, kwargs
        self._jitted = self._nested = None

    def _get(self):
        if self._jitted is None:
            self._jitted = self._make(self._fun, compiler_options=compiler_options(),
                                      **self._kwargs)
        return self._jitted

    def __call__(self, *args, **kwargs):
        leaves = jax.tree_util.tree_leaves((args, kwargs))
        if not any(isinstance(x, jax.core.Tracer) for x in leaves):
            return self._get()(*args, **kwargs)
        if self._nested is None:
            self._nested = self._make(self._fun, **self._kwargs)
        return self._nested(*args, **kwargs)


def jit(fun: Callable, **kwargs) -> Callable:
    """``jax.jit`` with the library's :func:`compiler_options`.

    Example:
        >>> import jax.numpy as jnp
        >>> double = jit(lambda x: 2 * x)
        >>> double(jnp.arange(3)).tolist()
        [0, 2, 4]
    """
    return _LazyJit(jax.jit, fun, kwargs)


def filter_jit(fun: Callable, **kwargs) -> Callable:
    """``equinox.filter_jit`` with the library's :func:`compiler_options`; a decorator too.

    Example:
        >>> import jax.numpy as jnp
        >>> @filter_jit
        ... def scale(x, factor: int):  # the int is static, as in equinox
        ...     return factor * x
        >>> scale(jnp.arange(3), 3).tolist()
        [0, 3, 6]
    """
    return _LazyJit(eqx.filter_jit, fun, kwargs)
