"""The import graph of the project's files: no cycle, and the command-line layer on top.

Every ``import`` and ``from ... import`` of every .py file counts, at module level and inside functions
(an import inside a function is for an optional heavy dependency, not for hiding a cycle), and so do the
command modules that ``ocon_cli.main`` imports by name. The graph has one node per file; ``from pkg
import name`` is an edge to ``pkg/name.py`` when that file exists, else to ``pkg/__init__.py``.

The command-line layer is ``ocon_cli`` and every package's ``cli`` module: it imports the libraries,
never the other way, and ``ocon_cli/args.py`` (``CLIError``, imported by every ``cli`` module) imports
nothing of the project.
"""

from __future__ import annotations

import ast
from itertools import pairwise
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ocon_env", "ocon_net", "agents", "benchmarks", "ocon_viz", "ocon_cli")

# (importer, imported): one edge of a known cycle that is being removed, left out of the graph, each with a
# comment saying why (`# issue NN: being removed`); the test fails once the edge is gone, to drop the entry
KNOWN_CYCLE_EDGES: set[tuple[str, str]] = set()


def module_files() -> dict[str, Path]:
    """Dotted module name -> file, for every .py file of the project's packages."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The longest prefix of dotted ``name`` that is a project module (``pkg.mod.func`` -> ``pkg.mod``)."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        candidate = ".".join(parts[:k])
        if candidate in modules:
            return candidate
    return None


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> dict[str, int]:
    """The project modules that ``module`` (file ``path``) imports anywhere in the file -> the first line."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: dict[str, int] = {}
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            # `from pkg import sub` imports the submodule pkg.sub when there is one, else pkg itself
            names = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]
        else:
            continue
        for name in names:
            target = _resolve(name, modules)
            if target is not None and target != module:
                found[target] = min(found.get(target, node.lineno), node.lineno)
    return found


def command_modules() -> set[str]:
    """The command modules that ``ocon_cli.main`` imports by name (its table of commands)."""
    from ocon_cli.main import COMMANDS

    return {module for _, module, _ in COMMANDS}


def import_lines() -> dict[str, dict[str, int]]:
    """Module -> {imported module: line of its first import (0: by name, from ocon_cli.main's table)}."""
    modules = module_files()
    lines = {m: imports_of(m, p, modules) for m, p in modules.items()}
    for module in command_modules():
        lines["ocon_cli.main"].setdefault(module, 0)
    return lines


def import_graph() -> dict[str, set[str]]:
    return {m: set(imported) for m, imported in import_lines().items()}


def shortest_cycle(graph: dict[str, set[str]], start: str) -> list[str]:
    """A shortest path start -> ... -> start (breadth first), or [] when start is on no cycle."""
    parents: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph.get(v, ())):
                if w == start:  # walk back from v to start
                    path = [v]
                    while path[-1] != start:
                        path.append(parents[path[-1]])
                    return [*reversed(path), start]
                if w not in parents:
                    parents[w] = v
                    nxt.append(w)
        frontier = nxt
    return []


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one file (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def is_cli(module: str) -> bool:
    return module.split(".")[0] == "ocon_cli" or module.rsplit(".", 1)[-1] == "cli"


def test_no_import_cycle():
    lines = import_lines()
    graph = {m: set(imported) for m, imported in lines.items()}
    for importer, imported in KNOWN_CYCLE_EDGES:
        assert imported in graph[importer], f"{importer} no longer imports {imported}: drop the exception"
        graph[importer] = graph[importer] - {imported}
    report = []
    for component in cycles(graph):
        path = shortest_cycle(graph, component[0])
        steps = [f"{a} (line {lines[a][b]}) -> {b}" for a, b in pairwise(path)]
        report.append(f"{len(component)} files: {', '.join(component)}; for one: " + "; ".join(steps))
    assert not report, "import cycles between files:\n" + "\n".join(report)


def test_libraries_do_not_import_the_command_line():
    graph = import_graph()
    wrong = []
    for module, imported in sorted(graph.items()):
        top = module.split(".")[0]
        for target in sorted(imported):
            if not is_cli(target):
                continue
            if not is_cli(module):
                wrong.append(f"{module} (library) imports {target}")
            elif top != "ocon_cli" and target.split(".")[0] not in (top, "ocon_cli"):
                wrong.append(f"{module} imports another package's command module {target}")
            elif top != "ocon_cli" and target.split(".")[0] == "ocon_cli" and target != "ocon_cli.args":
                wrong.append(f"{module} imports {target}, which imports it (only ocon_cli.args is below it)")
    assert not wrong, "\n".join(wrong)


def test_cli_args_imports_nothing_of_the_project():
    assert import_graph()["ocon_cli.args"] == set()
