"""The package's shape: no import cycle (module-level or in-function imports), only the executor layer
(twostage/parallel.py) starts worker processes, and modules stay readable in size."""
from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "twostage"
STARTERS = {"ProcessPoolExecutor", "ThreadPoolExecutor", "Pool", "LocalCluster", "Process", "fork", "get_context"}


def _modules() -> dict[str, Path]:
    mods = {}
    for f in PKG.rglob("*.py"):
        rel = f.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = f
    return mods


def _imports(mod: str, path: Path, known: set[str]) -> set[str]:
    """Package modules imported anywhere in ``path`` (``from a.b import c`` counts a.b.c if it is a module)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = mod.split(".")
                parts = parts if is_pkg else parts[:-1]
                parts = parts[:len(parts) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for n in names:
            while n and n not in known:
                n = n.rpartition(".")[0]
            if n and n != mod and n != "twostage":
                out.add(n)
    return out


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, comps, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return comps


def test_no_import_cycles():
    mods = _modules()
    graph = {m: _imports(m, p, set(mods)) & set(mods) for m, p in mods.items()}
    # a package's __init__ re-exporting its own modules is not a cycle of concerns
    for m in graph:
        graph[m] = {d for d in graph[m] if not (m.startswith(d + ".") and mods[d].name == "__init__.py")}
    assert _cycles(graph) == []


def _process_starters(tree: ast.AST) -> set[str]:
    """Names in the code (not docstrings) that start processes: pools, multiprocessing, Dask clusters."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] in ("multiprocessing", "distributed")}
        elif isinstance(node, ast.ImportFrom):
            if (node.module or "").split(".")[0] in ("multiprocessing", "distributed"):
                found.add(node.module)
            found |= {a.name for a in node.names if a.name in STARTERS}
        elif isinstance(node, ast.Name) and node.id in STARTERS:
            found.add(node.id)
        elif isinstance(node, ast.Attribute) and node.attr in STARTERS:
            found.add(node.attr)
    return found


def test_only_the_executor_layer_starts_processes():
    offenders = {mod: sorted(_process_starters(ast.parse(path.read_text(encoding="utf-8"))))
                 for mod, path in _modules().items() if mod != "twostage.parallel"}
    assert {m: names for m, names in offenders.items() if names} == {}


def test_no_module_is_huge():
    sizes = {m: len(p.read_text(encoding="utf-8").splitlines()) for m, p in _modules().items()}
    assert {m: n for m, n in sizes.items() if n > 1000} == {}
