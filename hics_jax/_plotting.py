"""Figures every part of the package draws the same way: one constrained layout, one save.

Matplotlib is imported only when a figure is made, so importing the package loads no
plotting backend.
"""

from __future__ import annotations

from pathlib import Path

from ._errors import InputError


def new_figure(*size: float):
    """A matplotlib ``Figure`` of ``size`` inches with a constrained layout (no pyplot state).

    Example:
        >>> new_figure(4, 3).get_size_inches().tolist()
        [4.0, 3.0]
    """
    from matplotlib.figure import Figure

    return Figure(figsize=size, layout="constrained")


def save_figure(fig, path: Path | str, dpi: int = 120) -> Path:
    """Write ``fig`` to ``path`` (folders made as needed); a path that cannot be written is
    bad input naming it, not a traceback."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=dpi)
    except OSError as err:
        raise InputError(f"path: cannot write {path} ({err})") from None
    return path
