"""Every notebook in notebooks/ runs top to bottom in small mode (HICS_NOTEBOOK_SMALL=1).

Each notebook is executed with nbclient in a fresh kernel (tests/helpers.py), with a
temporary working directory, and is never written back: the committed notebooks keep their
full-size outputs. A cell that raises fails the test. Notebook 01 shows a ``reproduce`` run,
so it runs in tests/test_study.py against that test's own ``hics reproduce`` run (one copy of
the end-to-end run, not two).
"""

from __future__ import annotations

import pytest
from helpers import NOTEBOOK_DIR, execute_notebook

NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.ipynb"))
HERE_RUN = [p for p in NOTEBOOKS if p.name != "01_reproduce_paper.ipynb"]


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
@pytest.mark.parametrize("path", HERE_RUN, ids=[p.stem for p in HERE_RUN])
def test_notebook_runs_in_small_mode(path, tmp_path, monkeypatch):
    monkeypatch.setenv("HICS_NOTEBOOK_SMALL", "1")
    execute_notebook(path, tmp_path)
