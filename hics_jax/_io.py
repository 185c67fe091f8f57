"""Atomic file writes: a file is either whole or absent, never half written.

Every writer of results, chunks, checkpoints and setups goes through :func:`atomic_write`:
it writes to a temporary file in the same folder (so the final rename stays on one
filesystem), flushes it to disk, then renames it over the target with :func:`os.replace`,
which POSIX makes atomic. A run killed at any moment, even by SIGKILL, or a full disk, leaves
the previous file (or none) in place, and no temporary file when Python is still alive to
clean up.
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["atomic_path", "atomic_write", "atomic_write_bytes", "atomic_write_text",
           "tidy_float"]


def _tmp_name(path: Path) -> Path:
    # The pid and the thread keep two processes (several sweep processes on one shared
    # folder), or two threads of one (setups solved side by side), writing the same file
    # from sharing a temporary file; the leading dot hides it from globs.
    return path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")


def _fsync(path: Path) -> None:
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())


def _cannot_write(path: Path, err: OSError) -> OSError:
    reason = err.strerror or str(err)
    if err.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
        reason += " (free some space and run again; finished files are kept)"
    new = OSError(f"cannot write {path}: {reason}")  # str() is the one-line message
    new.errno = err.errno
    return new


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path to write ``path`` through, for writers that want a file name.

    The caller writes the temporary file (``Dataset.to_netcdf``, ``savefig`` …); on a clean
    exit it is synced and renamed over ``path``; on any error it is deleted and the error
    re-raised (an ``OSError`` names ``path``).

    Example:
        >>> import tempfile
        >>> from pathlib import Path
        >>> p = Path(tempfile.mkdtemp()) / "out.txt"
        >>> with atomic_path(p) as tmp:
        ...     _ = tmp.write_text("whole")
        >>> p.read_text(), sorted(q.name for q in p.parent.iterdir())
        ('whole', ['out.txt'])
    """
    path = Path(path)
    tmp = _tmp_name(path)
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException as err:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(err, OSError) and not str(err).startswith("cannot write "):
            raise _cannot_write(path, err) from None
        raise


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "w", **kwargs) -> Iterator:
    """Open ``path`` for writing atomically: ``with atomic_write(p) as fh: fh.write(...)``.

    Args:
        path: the final file.
        mode: ``"w"`` (text) or ``"wb"`` (bytes).
        **kwargs: passed to :func:`open` (``newline``, ``encoding`` …).

    Example:
        >>> import tempfile
        >>> from pathlib import Path
        >>> p = Path(tempfile.mkdtemp()) / "a.csv"
        >>> with atomic_write(p, newline="") as fh:
        ...     _ = fh.write("t,v\\n")
        >>> p.read_text()
        't,v\\n'
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode: expected 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp, open(tmp, mode, **kwargs) as fh:
        yield fh


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see the module docstring).

    Example:
        >>> import tempfile
        >>> from pathlib import Path
        >>> p = Path(tempfile.mkdtemp()) / "u.bin"
        >>> atomic_write_bytes(p, b"abc"); p.read_bytes()
        b'abc'
    """
    with atomic_write(path, "wb") as fh:
        fh.write(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (see the module docstring).

    Example:
        >>> import tempfile
        >>> from pathlib import Path
        >>> p = Path(tempfile.mkdtemp()) / "summary.json"
        >>> atomic_write_text(p, "{}"); p.read_text()
        '{}'
    """
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def json_finite(obj: Any) -> Any:
    """JSON has no NaN: non-finite floats become null, so that other tools can parse the output.

    Example:
        >>> json_finite({"a": [1.0, float("nan")], "b": float("inf")})
        {'a': [1.0, None], 'b': None}
    """
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_finite(v) for v in obj]
    return obj


def tidy_float(x: float, ulps: int = 4) -> float:
    """``x`` with the rounding noise of arithmetic taken out, for files people read.

    The value written is the shortest decimal of at most 15 significant digits within
    ``ulps`` units in the last place of ``x``, where there is one, else ``x`` itself:
    ``0.35000000000000003`` (a sum of two lengths) is written ``0.35``, and a ratio of
    ``2.999999999999999`` (through a square root and back) ``3.0``, while a value that
    really has 16 or 17 significant digits keeps them. ``repr`` of the result is the text
    written, and reads back to the same float.

    Example:
        >>> tidy_float(0.35000000000000003), tidy_float(2.999999999999999), tidy_float(0.1 + 0.2)
        (0.35, 3.0, 0.3)
        >>> tidy_float(7001.123456789), tidy_float(1 / 3) == 1 / 3
        (7001.123456789, True)
    """
    x = float(x)
    if not math.isfinite(x) or x == 0.0:
        return x
    for digits in range(1, 16):
        y = float(f"{x:.{digits}g}")
        if abs(y - x) <= ulps * math.ulp(x):
            return y
    return x
