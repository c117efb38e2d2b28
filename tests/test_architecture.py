"""ARCHITECTURE.md's rooms hold in the code: every import of a room (at module level or inside a
function, where a loop would otherwise hide) goes to a room its table row allows, no modules import
each other in a cycle, and the benchmarks use no private names and nothing of `tests`."""

from __future__ import annotations

import ast
import re
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ROOMS = ("contracts", "renderer", "device_profiles", "governors", "simulator", "service", "client", "fidelity")


def _may_import() -> dict[str, set[str]]:
    """The "may import" column of ARCHITECTURE.md's table, read from the file itself."""
    table: dict[str, set[str]] = {}
    for line in (ROOT / "ARCHITECTURE.md").read_text().splitlines():
        cells = [c.strip() for c in line.split("|")]
        if len(cells) < 5 or not (m := re.fullmatch(r"`(\w+)/`", cells[1])) or m.group(1) not in ROOMS:
            continue
        allowed = cells[3].split("**never")[0]
        table[m.group(1)] = ({r for r in ROOMS if r in allowed} if "every room" not in allowed else set(ROOMS))
    return table


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@lru_cache(maxsize=1)
def _modules() -> dict[str, Path]:
    return {_module(p): p for room in (*ROOMS, "bench") for p in (ROOT / room).rglob("*.py")}


def _imports(path: Path) -> list[tuple[str, list[str], int]]:
    """(module, names imported from it, line) of every import in the file, relative ones resolved."""
    name = _module(path)
    out = []
    for n in ast.walk(ast.parse(path.read_text())):
        if isinstance(n, ast.Import):
            out += [(a.name, [], n.lineno) for a in n.names]
        elif isinstance(n, ast.ImportFrom):
            base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
            mod = (".".join(base[:len(base) - (n.level - 1)] + ([n.module] if n.module else []))
                   if n.level else str(n.module))
            out.append((mod, [a.name for a in n.names], n.lineno))
    return out


def _project_targets(mod: str, names: list[str]) -> set[str]:
    """The project modules an import statement loads: the module itself (its longest known prefix)
    and any submodule it names (`from service import store`)."""
    mods = _modules()
    got = {f"{mod}.{x}" for x in names if f"{mod}.{x}" in mods}
    parts = mod.split(".")
    while parts and ".".join(parts) not in mods:
        parts.pop()
    return got | ({".".join(parts)} if parts else set())


def test_the_table_names_every_room() -> None:
    assert set(_may_import()) == set(ROOMS)


def test_every_room_imports_only_what_its_row_allows() -> None:
    table = _may_import()
    wrong = []
    for room in ROOMS:
        for path in sorted((ROOT / room).rglob("*.py")):
            for mod, _, line in _imports(path):
                top = mod.split(".")[0]
                if top in ROOMS and top != room and top not in table[room]:
                    wrong.append(f"{path.relative_to(ROOT)}:{line} imports {mod}")
    assert wrong == [], "\n".join(wrong)


def test_no_modules_import_each_other_in_a_cycle() -> None:
    mods = _modules()
    graph = {m: {t for mod, names, _ in _imports(p) for t in _project_targets(mod, names) if t != m}
             for m, p in mods.items()}
    # a cycle through a package's __init__ and its own submodules is how packages work: left out
    graph = {m: {t for t in ts if not (t == m.rsplit(".", 1)[0] or m == t.rsplit(".", 1)[0])}
             for m, ts in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while (w := stack.pop()) != v:
                comp.append(w)
            if comp:
                cycles.append(sorted([v, *comp]))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert cycles == []


def test_the_benchmarks_use_public_entry_points_only() -> None:
    wrong = []
    for path in sorted((ROOT / "bench").rglob("*.py")):
        for mod, names, line in _imports(path):
            private = [p for p in mod.split(".") if p.startswith("_") and not p.endswith("__")]
            if mod.split(".")[0] == "tests" or private:
                wrong.append(f"{path.name}:{line} imports {mod}")
            wrong += [f"{path.name}:{line} imports {mod}.{x}" for x in names
                      if x.startswith("_") and mod.split(".")[0] in ROOMS]
    assert wrong == [], "\n".join(wrong)
