"""Small shared builders for tests (kept out of conftest so tests can import them)."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp

from hics_jax import Setup


def with_damper_law(setup: Setup, law: str, rate_scale: float = 1.0) -> Setup:
    """The setup with every damper switched to ``law`` and its rate scaled."""
    s = setup.suspension
    names = ["damper_f", "damper_r"] if setup.model == "passive" else [
        "damper_b", "damper_p", "damper_r", "damper_w"
    ]
    for n in names:
        d = getattr(s, n)
        d = eqx.tree_at(lambda x: x.rate, d, d.rate * rate_scale)
        d = type(d)(
            rate=d.rate, asymmetry=d.asymmetry, knee=d.knee, progressivity=d.progressivity,
            high_speed_ratio=d.high_speed_ratio, smoothing=d.smoothing, law=law,
        )
        s = eqx.tree_at(lambda x, n=n: getattr(x, n), s, d)
    return eqx.tree_at(lambda x: x.suspension, setup, s)


def undamped(setup: Setup) -> Setup:
    return with_damper_law(setup, "linear", 0.0)


def replace(obj, **kw):
    """``eqx.tree_at`` over several named scalar fields."""
    for k, v in kw.items():
        obj = eqx.tree_at(lambda x, k=k: getattr(x, k), obj, jnp.asarray(v, jnp.float64))
    return obj


def paper_reading(setup: Setup, gravity: bool = True) -> Setup:
    """The setup on the paper's bilateral linear tyres (and, with ``gravity=False``, without
    the body weight's roll and pitch moment): where the model is exactly linear in the tyre
    deflection, so closed forms hold to rounding."""
    import dataclasses

    from hics_jax import Tyre

    kw = {"tyre": Tyre(contact="linear")}
    if not gravity:
        kw["body_gravity"] = False
    return dataclasses.replace(setup, **kw)


NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
CELL_TIMEOUT_S = 600


def execute_notebook(path, cwd) -> None:
    """Run a notebook top to bottom in a fresh kernel (the ``python3`` kernel of this
    interpreter, which inherits this process's environment), in ``cwd``, without writing it
    back: the committed notebook keeps its full-size outputs. A cell that raises fails the
    caller (``CellExecutionError``, naming the cell). The small-mode flag must have reached
    the kernel: the first code cell prints which size ran."""
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3", allow_errors=False,
                   resources={"metadata": {"path": str(cwd)}}).execute()
    first = next(c for c in nb.cells if c.cell_type == "code")
    text = "".join(o.get("text", "") for o in first.outputs if o.get("output_type") == "stream")
    assert "SMALL" in text, text


def xla_flags_with_devices(n: int) -> str:
    """This run's ``XLA_FLAGS`` (the suite's build options) with ``n`` host CPU devices."""
    return f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={n}".strip()


def run_python(code: str, env: dict | None = None, timeout: float = 600) -> str:
    """Run ``code`` in a fresh Python process and return its stdout.

    A failure shows the exit status (a signal, if it died of one) and the end of the
    process's stderr: ``check=True`` alone would keep only the status, and an abort inside XLA
    is worth its message.
    """
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=timeout)
    rc = out.returncode
    why = f"killed by {signal.Signals(-rc).name}" if rc < 0 else f"exit status {rc}"
    assert rc == 0, f"{why}:\n{out.stderr[-4000:]}"
    return out.stdout
