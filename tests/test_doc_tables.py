"""The docs' generated tables (modes, metric lists) are what the code gives today.

``tools/doc_tables.py`` renders each block between its ``<!-- generated:NAME -->`` markers
from the public API; a block that differs fails here with the file and the command that
regenerates it. No solves: the modes are eigenvalues of the linearised models.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load():
    spec = importlib.util.spec_from_file_location("doc_tables", ROOT / "tools" / "doc_tables.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


DT = _load()


def test_generated_blocks_are_current():
    stale = DT.stale()
    assert not stale, "; ".join(
        f"{DT._rel(p)}: generated block(s) {', '.join(n)} out of date with the code; "
        f"run `{DT.COMMAND}`" for p, n in stale)


def test_every_renderer_has_a_block_in_the_docs():
    """A renderer whose markers were deleted would check nothing."""
    found = {n for p in DT.DOC_FILES for n in DT.blocks(p.read_text())}
    assert found == set(DT.RENDERERS), (found, set(DT.RENDERERS))


def test_a_stale_block_is_named_and_rewritten(tmp_path):
    from hics_jax.engine import METRICS

    doc = tmp_path / "x.md"
    doc.write_text("the <!-- generated:metric-count -->30<!-- /generated:metric-count --> "
                   "metrics\n\n<!-- generated:metrics -->\nold\n<!-- /generated:metrics -->\n")
    assert DT.stale([doc]) == [(doc, ["metric-count", "metrics"])]
    DT.write([doc])
    text = doc.read_text()
    assert DT.stale([doc]) == []
    assert f"the <!-- generated:metric-count -->{len(METRICS)}<!--" in text
    assert all(f"`{m}`" in text for m in METRICS) and "old" not in text


def test_an_unknown_block_is_an_error(tmp_path):
    doc = tmp_path / "x.md"
    doc.write_text("<!-- generated:nope -->x<!-- /generated:nope -->\n")
    with pytest.raises(SystemExit, match="unknown generated block 'nope'"):
        DT.stale([doc])


BENCH_PATH = re.compile(r"benchmarks/[\w./-]+?\.(?:py|sh|toml|jsonl|json|md|txt|png)(?![\w<*-])")
REL_PATH = re.compile(r"(?<![\w/.-])(?:results|archive)/[\w./-]+?\.(?:py|json|jsonl|md|txt|png)"
                      r"(?![\w<*-])")
# a file a command writes (``--out FILE``, ``> FILE``) need not exist yet
WRITTEN = re.compile(r"(?:--out|>)\s*$")


def _named(pattern: re.Pattern, text: str) -> list[str]:
    return [m[0] for m in pattern.finditer(text) if not WRITTEN.search(text[:m.start()])]


def test_every_benchmark_file_the_docs_name_exists():
    """The benchmarks' files moved (the one-off studies to ``benchmarks/archive/``): every
    path the manual, the notebooks, the package and the benchmarks name must be there.
    ``benchmarks/results/HISTORY.md`` keeps the old paths verbatim and is not checked."""
    bench = ROOT / "benchmarks"
    pages = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md")),
             *sorted((ROOT / "notebooks").glob("*.ipynb")), *sorted(ROOT.glob("hics_jax/**/*.py")),
             *sorted(bench.glob("*.py")), *sorted(bench.glob("archive/*.py"))]
    missing = [f"{p.relative_to(ROOT)}: {m}" for p in pages
               for m in _named(BENCH_PATH, p.read_text()) if not (ROOT / m).exists()]
    for readme in (bench / "README.md", bench / "archive" / "README.md"):
        text = readme.read_text()
        missing += [f"{readme.relative_to(ROOT)}: {m}" for m in _named(BENCH_PATH, text)
                    if not (ROOT / m).exists()]
        missing += [f"{readme.relative_to(ROOT)}: {m}" for m in _named(REL_PATH, text)
                    if not (readme.parent / m).exists() and not (bench / m).exists()]
    assert missing == [], missing
