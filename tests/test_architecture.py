"""The package's import graph has no circle and the core layers import only downwards.

The graph is read from the source with ``ast`` (module-level and function-level imports alike, so a
lazy import inside a function cannot hide a circle); see docs/architecture.md for the layers.
"""
import ast
import re
import pathlib

import rtmhempc

PKG = pathlib.Path(rtmhempc.__file__).parent

#: the core chain, lowest first: each module may import only modules to its left
CORE = ["model", "problem", "condense", "qp", "controllers"]


def _module_name(path):
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(node, module, is_pkg, known):
    """Package modules named by one ``import`` / ``from ... import`` node."""
    if isinstance(node, ast.Import):
        return {a.name for a in node.names if a.name in known}
    if node.level:
        base = module.split(".")
        base = base[:len(base) - node.level + (1 if is_pkg else 0)]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    out = set()
    for a in node.names:           # ``from . import design`` names a module, not the package
        if f"{target}.{a.name}" in known:
            out.add(f"{target}.{a.name}")
        elif target in known:
            out.add(target)
    return out


def import_graph():
    """``{module: set of package modules it imports}`` for every module of rtmhempc."""
    files = {_module_name(p): p for p in PKG.rglob("*.py")}
    graph = {}
    for mod, path in files.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                deps |= _resolve(node, mod, path.name == "__init__.py", files)
        graph[mod] = deps - {mod}
    return graph


def find_cycle(graph):
    """One import circle as a list of modules, or None."""
    state = {}

    def visit(node, stack):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt, stack)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node, [])
            if found:
                return found
    return None


def test_graph_is_read():
    g = import_graph()
    assert "rtmhempc.controllers" in g
    assert "rtmhempc.condense" in g["rtmhempc.controllers"]
    assert "rtmhempc.model" in g["rtmhempc.problem"]


def test_find_cycle_detects_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_circle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_core_layers_import_only_downwards():
    g = import_graph()
    for i, low in enumerate(CORE):
        above = {f"rtmhempc.{m}" for m in CORE[i + 1:]}
        bad = g[f"rtmhempc.{low}"] & above
        assert not bad, f"rtmhempc.{low} imports {sorted(bad)}, which lie above it"



def test_library_modules_do_not_import_the_package_root():
    """The root re-exports the library; a module below it that imports it closes a circle."""
    g = import_graph()
    below_root = set(g["rtmhempc"])
    users = sorted(m for m in below_root if "rtmhempc" in g[m])
    assert not users, f"{users} import the package root; import the module that owns the name"


def test_contract_tables_import_nothing_of_the_package():
    """rtmhempc.contract is the lowest layer: every side of the Python-C contract reads it."""
    assert import_graph()["rtmhempc.contract"] == set()


def _documented_defaults():
    text = (PKG.parent / "docs" / "architecture.md").read_text()
    table = text.split("## Defaults", 1)[1]
    rows = re.findall(r"^\| `([^`]+)`( on `\"[\w-]+\"`)? \| `([^`]+)` \|$", table, re.M)
    return [(name, on.strip()[4:-1] if on else None, ast.literal_eval(value)) for name, on, value in rows]


def test_documented_defaults_equal_the_code():
    import inspect

    from rtmhempc import controllers
    from rtmhempc.codegen import generator

    rows = _documented_defaults()
    assert len(rows) >= 9
    for name, on, value in rows:
        if name == "REANCHOR_AFTER":
            assert controllers.REANCHOR_AFTER == value
            continue
        func, arg = re.fullmatch(r"(\w+)\((\w+)=\)", name).groups()
        obj = {"generate": generator.generate,
               "SimultaneousController": controllers.SimultaneousController}[func]
        if on is not None:
            assert generator.SOFTEN_DEFAULT[ast.literal_eval(on)] == value, name
        else:
            assert inspect.signature(obj).parameters[arg].default == value, name
