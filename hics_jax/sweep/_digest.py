"""What a sweep computes, as plain data: the content its digest hashes.

A resumed sweep may keep its old chunk files only if they were computed from the same cars,
scenarios, road and solver. So the digest hashes the *resolved* inputs, not the paths that
named them: every leaf value and static field of each setup (after its vehicle file was
merged in), each scenario (with the contents of its track file), the road spec and the solver
config. The description is kept in the manifest, so that a refusal can name what changed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

# An array with more elements than this is described by its hash, not its values.
_INLINE = 64


def _scalar(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return repr(x)  # JSON has no NaN or inf
    return x


def flat_fields(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Every leaf value and static field of a dataclass / ``eqx.Module`` tree, by dotted path.

    Example:
        >>> import hics_jax
        >>> d = flat_fields(hics_jax.load_setup("bs19-passive"))
        >>> d["suspension.k_f"], d["name"], d["suspension.damper_f.law"]
        (7138.0, 'bs19-passive', 'smooth')
    """
    key = prefix or "value"
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out: dict[str, Any] = {}
        for f in dataclasses.fields(obj):
            out.update(flat_fields(getattr(obj, f.name), f"{prefix}.{f.name}" if prefix
                                   else f.name))
        return out
    if isinstance(obj, dict):
        out = {}
        for k in sorted(obj, key=str):
            out.update(flat_fields(obj[k], f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(obj, list | tuple):
        out = {}
        for i, v in enumerate(obj):
            out.update(flat_fields(v, f"{prefix}[{i}]"))
        return out or {key: []}
    if obj is None or isinstance(obj, bool | int | float | str):
        return {key: _scalar(obj)}
    if hasattr(obj, "__array__") or isinstance(obj, np.generic):
        a = np.asarray(obj)
        if a.size <= _INLINE:
            v = a.tolist()
            return {key: [_scalar(x) for x in v] if isinstance(v, list) else _scalar(v)}
        return {key: {"sha256": hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest(),
                      "shape": list(a.shape), "dtype": str(a.dtype)}}
    # Anything else (a diffrax solver object, a dtype …): its repr is what tells it apart.
    return {key: repr(obj)}


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def digest_of(parts: dict[str, Any]) -> str:
    """A short stable hash of a JSON-able description.

    Example:
        >>> digest_of({"a": 1}) == digest_of({"a": 1}), digest_of({"a": 1}) == digest_of({"a": 2})
        (True, False)
    """
    text = json.dumps(parts, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def first_difference(a: Any, b: Any, path: str = "") -> tuple[str, Any, Any] | None:
    """The path of the first leaf that differs between two JSON-like values, and both leaves.

    Example:
        >>> first_difference({"grid": [{"points": [1, 2, 3]}]}, {"grid": [{"points": [1, 2, 4]}]})
        ('grid[0].points[2]', 3, 4)
        >>> first_difference({"a": 1}, {"a": 1}) is None
        True
    """
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            sub = f"{path}.{k}" if path else str(k)
            if k not in b:
                return sub, a[k], "(absent)"
            if k not in a:
                return sub, "(absent)", b[k]
            found = first_difference(a[k], b[k], sub)
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list):
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            found = first_difference(x, y, f"{path}[{i}]")
            if found:
                return found
        if len(a) != len(b):
            return f"{path} length", len(a), len(b)
        return None
    return None if a == b else (path, a, b)


def describe_change(old: dict[str, Any], new: dict[str, Any],
                    units: dict[str, str] | None = None) -> str | None:
    """One phrase naming the first part that differs, the first differing path in it and
    both values (``units`` maps a path to the unit its values are written in).

    Example:
        >>> describe_change({"setup 'x.toml'": {"k_f": 1.0, "k_r": 2.0}},
        ...                 {"setup 'x.toml'": {"k_f": 1.5, "k_r": 2.0}})
        "setup 'x.toml' changed since the sweep started (k_f: 1.0 -> 1.5)"
        >>> describe_change({"study": {"points": [[4e5], [4.1e5]]}},
        ...                 {"study": {"points": [[4e5], [4.2e5]]}}, {"points[1][0]": "N/m"})
        'study changed since the sweep started (points[1][0]: 410000.0 N/m -> 420000.0 N/m)'
        >>> describe_change({"a": {}}, {"a": {}}) is None
        True
    """
    for part in list(old) + [p for p in new if p not in old]:
        if part not in new:
            return f"{part} is no longer in the study"
        if part not in old:
            return f"{part} was not in the study when the sweep started"
        found = first_difference(old[part], new[part])
        if found is None:
            continue
        path, a, b = found
        unit = (units or {}).get(path)
        sa, sb = _pair(a, b)
        if unit:
            sa, sb = f"{sa} {unit}", f"{sb} {unit}"
        where = f"{path}: " if path else ""
        return f"{part} changed since the sweep started ({where}{sa} -> {sb})"
    return None


def _pair(a: Any, b: Any, width: int = 40) -> tuple[str, str]:
    """Both values as text; long texts are cut around their first difference, so the two
    never read alike.

    Example:
        >>> _pair("x" * 60 + "a", "x" * 60 + "b")
        ('...xxxxxxxxxxxxxxxxxxxxa', '...xxxxxxxxxxxxxxxxxxxxb')
    """
    sa = a if isinstance(a, str) else json.dumps(a)
    sb = b if isinstance(b, str) else json.dumps(b)
    if max(len(sa), len(sb)) <= width:
        return sa, sb
    i = next((k for k, (x, y) in enumerate(zip(sa, sb, strict=False)) if x != y),
             min(len(sa), len(sb)))
    lo = max(0, i - width // 2)

    def cut(t: str) -> str:
        return ("..." if lo else "") + t[lo:lo + width] + ("..." if len(t) > lo + width else "")

    return cut(sa), cut(sb)
