"""The house rules of docs/architecture.md, checked on the code itself: module size, modules
per folder, no import cycle (type-checking imports included), dependencies one way."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).parents[1]
PACKAGES = ("hil", "testbench", "controllers", "fmus")
MAX_LINES, MAX_MODULES = 500, 13


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            if "_build" in path.parts:
                continue
            rel = path.relative_to(ROOT).with_suffix("")
            name = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
            out[name] = path
    return out


def _imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """Project modules that `name` imports anywhere in its file (functions, TYPE_CHECKING)."""
    found = set()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parent, base] if base else parent)
            subs = [f"{base}.{a.name}" for a in node.names]
            # `from pkg import child` needs the child; other names need the package itself
            targets = subs if all(t in modules for t in subs) else [*subs, base]
        else:
            continue
        for t in targets:
            while t and t not in modules:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def test_no_module_is_too_long() -> None:
    long = {n: len(p.read_text().splitlines()) for n, p in _modules().items()}
    assert {n: k for n, k in long.items() if k > MAX_LINES} == {}


def test_no_folder_holds_too_many_modules() -> None:
    folders: dict[Path, int] = {}
    for path in _modules().values():
        if path.name != "__init__.py":
            folders[path.parent] = folders.get(path.parent, 0) + 1
    assert {str(f): n for f, n in folders.items() if n > MAX_MODULES} == {}


def test_no_import_cycle() -> None:
    modules = _modules()
    graph = {n: _imports(p, n, modules) for n, p in modules.items()}
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(n: str, stack: list[str]) -> None:
        state[n] = 1
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                cycles.append([*stack[stack.index(m):], m] if m in stack else [n, m])
            elif m not in state:
                visit(m, [*stack, m])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    assert cycles == []


def test_dependencies_point_one_way() -> None:
    modules = _modules()
    wrong = []
    for name, path in modules.items():
        top = name.split(".")[0]
        for dep in _imports(path, name, modules):
            dep_top = dep.split(".")[0]
            if top == "hil" and dep_top != "hil":
                wrong.append((name, dep))  # hil is the ground floor
            if top == "controllers" and dep_top == "testbench":
                wrong.append((name, dep))
            if top == "controllers" and dep_top == "hil" and not dep.startswith(
                    ("hil.transports.", "hil.endpoint", "hil.errors", "hil.link")):
                wrong.append((name, dep))  # controllers use hil only through the endpoints
        text = path.read_text()
        if top == "testbench" and ("import pymavlink" in text or "from pymavlink" in text
                                   or "import cantools" in text or "from cantools" in text):
            wrong.append((name, "pymavlink/cantools"))
    assert wrong == []
