"""The shape of the package, checked from its source: no import cycles, a library that does
not know the command line's flags, and documentation that cites the docs, not a spec that
ships with nothing."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "hics_jax"


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _resolve(mod: str, path: Path, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = mod.split(".")
    if path.name != "__init__.py":
        base = base[:-1]  # a module's package
    base = base[: len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(mod: str, path: Path) -> set[str]:
    """The package's modules that ``mod`` imports, at import time or inside a function."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(mod, path, node)
            # ``from . import x`` may name a submodule rather than an attribute.
            targets = [f"{target}.{a.name}" if f"{target}.{a.name}" in MODULES else target
                       for a in node.names]
        else:
            continue
        out.update(t for t in targets if t in MODULES and t != mod)
    return out


GRAPH = {m: imports_of(m, p) for m, p in MODULES.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a list of modules, or None (depth-first search, three colours)."""
    colour = dict.fromkeys(graph, 0)  # 0 unseen, 1 on the stack, 2 done
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        colour[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if colour[n] == 1:
                return [*stack[stack.index(n):], n]
            if colour[n] == 0 and (cyc := visit(n)):
                return cyc
        stack.pop()
        colour[m] = 2
        return None

    for m in sorted(graph):
        if colour[m] == 0 and (cyc := visit(m)):
            return cyc
    return None


def _ignoring_package_inits(graph):
    """Edges into a package's ``__init__`` from inside that package are re-exports, not
    dependencies: ``hics_jax.sweep._run`` importing ``hics_jax.engine`` means the engine."""
    packages = {m for m, p in MODULES.items() if p.name == "__init__.py"}
    return {m: {n for n in deps if not (n in packages and m.startswith(n + "."))}
            for m, deps in graph.items()}


def test_the_import_graph_is_read():
    assert len(MODULES) > 40
    assert "hics_jax.engine" in GRAPH["hics_jax.sweep._run"]
    assert "hics_jax._errors" in GRAPH["hics_jax._config"]


def test_find_cycle_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycles():
    cycle = find_cycle(_ignoring_package_inits(GRAPH))
    assert cycle is None, " -> ".join(cycle)


def _subpackage(mod: str) -> str:
    """``hics_jax.engine._core`` -> ``engine``; a module of the package root -> ``""``."""
    parts = mod.split(".")
    is_package = MODULES[mod].name == "__init__.py"
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and is_package) else ""


def private_reaches(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """Imports of another subpackage's private module: ``(importer, imported)``. The
    package root's own private modules (``hics_jax._errors``, ``hics_jax._setup``) are
    shared by every subpackage and do not count; a subpackage's are its own business."""
    out = []
    for mod, deps in graph.items():
        for dep in deps:
            parts = dep.split(".")
            if (len(parts) >= 3 and parts[1] != _subpackage(mod)
                    and any(p.startswith("_") for p in parts[2:])):
                out.append((mod, dep))
    return sorted(out)


def test_private_reaches_are_found():
    graph = {"hics_jax.study._sensitivity": {"hics_jax.engine._core", "hics_jax.engine",
                                             "hics_jax._errors", "hics_jax.study._claims"}}
    assert private_reaches(graph) == [("hics_jax.study._sensitivity", "hics_jax.engine._core")]


def test_no_module_imports_another_subpackages_private_module():
    # Each subpackage is used through its ``__init__``: what another part needs is exported
    # there, so a module can be split or renamed inside its subpackage without breaking
    # the rest.
    found = private_reaches(GRAPH)
    assert not found, "\n".join(f"{m} imports {d}" for m, d in found)


FLAG = re.compile(r"(?<![\w-])--[a-z]")
MESSAGE_CALLS = {"InputError", "ConfigError", "ValueError", "TypeError", "warn", "RuntimeError",
                 "OSError", "write", "print"}


def _strings(node) -> list[str]:
    return [n.value for n in ast.walk(node) if isinstance(n, ast.Constant)
            and isinstance(n.value, str)]


def flag_messages(path: Path) -> list[tuple[int, str]]:
    """(line, text) of string literals in raise statements, warnings and messages that name a
    command-line flag."""
    found = set()  # a raise of a call is seen twice, as the raise and as the call
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        texts = []
        if isinstance(node, ast.Raise) and node.exc is not None:
            texts = _strings(node.exc)
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name in MESSAGE_CALLS:
                texts = _strings(node)
        found.update((node.lineno, t) for t in texts if FLAG.search(t))
    return sorted(found)


def test_flag_detector_sees_a_flag():
    src = 'raise InputError(f"--free: unknown {x}")\nwarnings.warn("use --resume")\n'
    p = ROOT / "tests" / ".flag_probe.py"
    p.write_text(src)
    try:
        assert [line for line, _ in flag_messages(p)] == [1, 2]
    finally:
        p.unlink()


@pytest.mark.parametrize("path", [p for p in sorted(PKG.rglob("*.py"))
                                  if "cli" not in p.relative_to(PKG).parts],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_library_messages_name_parameters_not_flags(path):
    assert flag_messages(path) == [], "the CLI maps parameter names to flags (cli/_common.as_flags)"


def _cited_files():
    yield from [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")),
              *sorted(PKG.rglob("*.py")), *sorted(PKG.rglob("*.toml"))]


def test_nothing_cites_the_spec():
    """Users get docs/; the specification is not shipped, so nothing may send them to it."""
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in _cited_files()
            for i, line in enumerate(p.read_text().splitlines(), 1) if "SPEC" in line]
    assert hits == []


def test_oldest_pins_are_the_lower_bounds():
    """tests/constraints-oldest.txt (the versions the lower bounds were tested with) and
    pyproject.toml's lower bounds must say the same thing."""
    import tomllib

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    bounds = dict(re.fullmatch(r"([\w-]+)>=([\w.]+)", d).groups() for d in deps)
    pins = dict(line.split("==") for line in
                (ROOT / "tests" / "constraints-oldest.txt").read_text().splitlines()
                if line and not line.startswith("#"))
    assert set(pins) == set(bounds)
    for name, low in bounds.items():
        assert pins[name].startswith(low), (name, low, pins[name])


def test_compiled_programs_are_freed_when_the_process_is_crowded():
    """The driver's guard against vm.max_map_count: past the fraction, JAX's caches go."""
    import jax

    from hics_jax.engine._mappings import mapping_count, release_if_crowded

    f = jax.jit(lambda x: x + 1.0)
    f(1.0)
    assert f._cache_size() == 1
    assert release_if_crowded(1.0) is False and f._cache_size() == 1
    if mapping_count() is None:  # no /proc: nothing to measure, nothing freed
        assert release_if_crowded(0.0) is False
        return
    assert release_if_crowded(0.0) is True
    assert f._cache_size() == 0


def test_every_slow_doctest_named_in_conftest_exists():
    # A misspelt name would silently leave a compiling doctest in the fast tier.
    import importlib

    import conftest

    for name in conftest.SLOW_DOCTESTS:
        module, attr = name.rsplit(".", 1)
        obj = getattr(importlib.import_module(module), attr)
        assert ">>>" in (obj.__doc__ or ""), name


def test_the_heavy_groups_handed_out_first_exist():
    """Each group that the root conftest hands out first names a test module, a notebook or
    an ``xdist_group`` mark that exists: a renamed module would drop silently to the back of
    the queue and leave one worker a long tail."""
    from conftest import HEAVY_GROUPS_FIRST

    marks = set(re.findall(r'xdist_group\("([^"]+)"\)',
                           "".join(p.read_text() for p in (ROOT / "tests").glob("test_*.py"))))
    for group in HEAVY_GROUPS_FIRST:
        if group.startswith("notebook "):
            assert (ROOT / "notebooks" / f"{group.split(' ', 1)[1]}.ipynb").is_file(), group
        elif group.endswith(".py"):
            assert (ROOT / group).is_file(), group
        else:
            assert group in marks, group
    assert len(set(HEAVY_GROUPS_FIRST)) == len(HEAVY_GROUPS_FIRST)
