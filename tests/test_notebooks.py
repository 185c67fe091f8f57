"""Every notebook in notebooks/ runs top to bottom in small mode (HICS_NOTEBOOK_SMALL=1).

Each notebook is executed with nbclient in a fresh kernel (the ``python3`` kernel of the
interpreter running pytest), with a temporary working directory, and is never written back:
the committed notebooks keep their full-size outputs. A cell that raises fails the test.
All four together take about 2–3 minutes on a 2-core CPU, most of it JAX compile time.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("[0-9][0-9]_*.ipynb"))
CELL_TIMEOUT_S = 600


def test_all_notebooks_are_collected():
    names = [p.name for p in NOTEBOOKS]
    assert names == [
        "01_reproduce_paper.ipynb",
        "02_seed_sweeps.ipynb",
        "03_setup_optimisation.ipynb",
        "04_benchmarks.ipynb",
        "05_laptime.ipynb",
    ], names


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_in_small_mode(path, tmp_path, monkeypatch):
    monkeypatch.setenv("HICS_NOTEBOOK_SMALL", "1")
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(
        nb,
        timeout=CELL_TIMEOUT_S,
        kernel_name="python3",
        allow_errors=False,
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()  # raises CellExecutionError, naming the cell, on the first failure
    # The small-mode flag reached the kernel: the first cell prints which size ran.
    first = next(c for c in nb.cells if c.cell_type == "code")
    text = "".join(o.get("text", "") for o in first.outputs if o.get("output_type") == "stream")
    assert "SMALL" in text, text
