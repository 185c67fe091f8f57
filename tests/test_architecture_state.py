"""No module-level mutable state in engine/: no caches of its own, no globals, no module-level
object that anything writes to after import. The compiled programs are JAX's to keep (jits
of module-level functions, keyed by their static configuration), and the step cache is the
caller's (a ``StepCache`` passed in, or the enclosing ``with StepCache(...):`` block's)."""

import ast
import contextvars
import pathlib

import hics_jax as h

PACKAGE = pathlib.Path(h.__file__).parent
ENGINE = PACKAGE / "engine"
CACHES = {"lru_cache", "cache", "cached_property"}
MUTATORS = {"append", "extend", "insert", "remove", "pop", "popitem", "clear", "update",
            "setdefault", "add", "discard", "put", "set", "__setitem__"}
# module-level calls that make no mutable object (or, for ContextVar, one whose value only
# a ``with`` block sets, and resets on leaving it)
IMMUTABLE_CALLS = {"tuple", "frozenset", "RoadSpec", "jax.jit", "ContextVar"}


def _module_names(tree):
    names = {}
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else (
            [node.target] if isinstance(node, ast.AnnAssign) and node.value is not None else [])
        for t in targets:
            if isinstance(t, ast.Name):
                names[t.id] = node.value
    return names


def _engine_modules():
    return [(f, ast.parse(f.read_text())) for f in sorted(ENGINE.glob("*.py"))]


def test_engine_keeps_no_cache_and_no_global():
    found = []
    for f, tree in _engine_modules():
        for node in ast.walk(tree):
            if isinstance(node, ast.Global):
                found.append(f"{f.name}:{node.lineno} global {node.names}")
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                for d in node.decorator_list:
                    d = d.func if isinstance(d, ast.Call) else d
                    name = d.attr if isinstance(d, ast.Attribute) else getattr(d, "id", "")
                    if name in CACHES:
                        found.append(f"{f.name}:{node.lineno} @{name} {node.name}")
    assert found == []


def test_engine_module_level_objects_are_immutable_or_never_written():
    found = []
    written = set()
    # every write anywhere in the package to a name's item or attribute, or a mutating call
    for f in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            targets = []
            if isinstance(node, ast.Assign):
                targets = node.targets
            elif isinstance(node, ast.AugAssign | ast.AnnAssign):
                targets = [node.target]
            for t in targets:
                if isinstance(t, ast.Subscript | ast.Attribute) and isinstance(t.value, ast.Name):
                    written.add(t.value.id)
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr in MUTATORS and isinstance(node.func.value, ast.Name)):
                written.add(node.func.value.id)
    for f, tree in _engine_modules():
        for name, value in _module_names(tree).items():
            if name == "__all__":
                continue
            if isinstance(value, ast.Call):
                called = ast.unparse(value.func)
                if called not in IMMUTABLE_CALLS:
                    found.append(f"{f.name}: {name} = {called}(...)")
            elif isinstance(value, ast.List | ast.Set | ast.ListComp | ast.SetComp):
                found.append(f"{f.name}: {name} is a mutable {type(value).__name__}")
            elif isinstance(value, ast.Dict | ast.DictComp) and name in written:
                found.append(f"{f.name}: the table {name} is written to")
    assert found == []


def test_the_step_cache_scope_is_set_only_by_a_with_block():
    tree = ast.parse((ENGINE / "_step_cache.py").read_text())
    setters = []
    for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
        for fn in (n for n in cls.body if isinstance(n, ast.FunctionDef)):
            for node in ast.walk(fn):
                if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                        and isinstance(node.func.value, ast.Name)
                        and node.func.value.id == "_ENCLOSING"):
                    setters.append((fn.name, node.func.attr))
    assert sorted(setters) == [("__enter__", "set"), ("__exit__", "reset")]
    outside = [node.lineno for node in ast.walk(tree)
               if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
               and node.value.id == "_ENCLOSING" and node.attr in ("set", "reset")]
    assert len(outside) == 2


def test_a_run_outside_any_block_leaves_a_cache_alone():
    contextvars.Context().run(_outside_any_block)  # outside the test session's block


def _outside_any_block():
    from hics_jax.engine import StepCache, StepChoice, enclosing_step_cache

    cache = StepCache()
    with cache:
        assert enclosing_step_cache() is cache
        inner = StepCache()
        with inner:
            assert enclosing_step_cache() is inner
        assert enclosing_step_cache() is cache
    fresh = enclosing_step_cache()
    assert fresh is not cache and fresh is not enclosing_step_cache()
    fresh.put(("k", "cfg", 0), StepChoice(1e-3, None, "pilot", 1e-3))
    assert cache.get(("k", "cfg", 0)) is None


def test_runs_in_a_block_share_its_cache_and_runs_outside_get_their_own():
    contextvars.Context().run(_runs_in_and_out)


def _runs_in_and_out():
    from hics_jax.engine import StepCache

    h.enable_x64()
    setup, sc = h.load_setup("bs19-passive"), h.ConstantSpeed(duration=0.5)
    cache = StepCache()
    with cache:
        first = h.simulate(setup, sc, 2, devices=1)
    kept = dict(cache._choices)
    assert len(kept) == 1 and first.step["rule"] == "pilot"
    outside = h.simulate(setup, sc, 2, devices=1)  # its own fresh cache: pilots again
    assert cache._choices == kept and outside.step["step"] == first.step["step"]
