"""The packages' layering, checked: ``bench -> orchestrator -> agents -> bus``, each importing
only its own layer and those below it, and no import cycle between modules.

Every module of :data:`CHECKED` is parsed with :mod:`ast`; every import counts, wherever it is
written (module level, inside a function, under ``if TYPE_CHECKING:``), and so does a call of
``importlib.import_module`` or ``__import__`` with a constant name. ``tests`` sits above all of
them (it may import anything, nothing may import it) and is not checked itself.

``python -m tests.layers`` (a step of ``make lint``) prints every violation and exits 1 when
there is one (``python -m tests.layers ROOT`` checks the packages under another folder); ``tests/test_layers.py`` runs the same check and plants violations to show it
fails.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CHECKED", "LAYERS", "Import", "check", "find_imports", "import_cycles", "main"]

LAYERS = ("bus", "agents", "orchestrator", "bench", "tests")
"""Top-level packages, lowest first: a module may import its own layer and those before it."""

CHECKED = ("bus", "agents", "orchestrator", "bench")
"""The packages whose modules are parsed."""

ROOT = Path(__file__).resolve().parents[1]
"""The repository: the folder holding the packages."""


@dataclass(frozen=True, slots=True)
class Import:
    """``importer`` (a module, ``agents.runtime``) imports ``imported`` (a module or package of
    the project, ``agents.scenario``) at ``line`` of ``file``."""

    importer: str
    imported: str
    file: Path
    line: int

    def where(self, root: Path) -> str:
        return f"{self.file.relative_to(root)}:{self.line}"


def module_name(root: Path, file: Path) -> str:
    """The dotted name of ``file`` under ``root`` (``agents/scenario/__init__.py`` is
    ``agents.scenario``)."""
    parts = list(file.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_module(root: Path, dotted: str) -> bool:
    path = root.joinpath(*dotted.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _absolute(importer: str, is_package: bool, module: str | None, level: int) -> str:
    """The absolute name of ``from <level dots><module> import ...`` written in ``importer``."""
    if level == 0:
        return module or ""
    base = importer.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join([*base, module] if module else base)


def _dynamic_name(node: ast.Call) -> str | None:
    """The constant module name of ``importlib.import_module("x")`` or ``__import__("x")``."""
    func = node.func
    named = (isinstance(func, ast.Attribute) and func.attr == "import_module") or (
        isinstance(func, ast.Name) and func.id in ("import_module", "__import__")
    )
    if named and node.args and isinstance(node.args[0], ast.Constant):
        value = node.args[0].value
        return value if isinstance(value, str) else None
    return None


def find_imports(root: Path, file: Path) -> Iterator[Import]:
    """Every import of a project package (:data:`LAYERS`) written anywhere in ``file``."""
    importer = module_name(root, file)
    is_package = file.name == "__init__.py"
    tree = ast.parse(file.read_text(encoding="utf-8"), filename=str(file))
    for node in ast.walk(tree):
        names: list[str] = []
        if not isinstance(node, ast.Import | ast.ImportFrom | ast.Call):
            continue
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(importer, is_package, node.module, node.level)
            for alias in node.names:  # ``from a import b``: b is a module of a, or a name in a
                sub = f"{base}.{alias.name}"
                names.append(sub if alias.name != "*" and _is_module(root, sub) else base)
        else:
            dynamic = _dynamic_name(node)
            names = [dynamic] if dynamic else []
        for name in dict.fromkeys(names):  # ``from a import b, c``: a once
            if name.split(".")[0] in LAYERS:
                yield Import(importer, name, file, node.lineno)


def upward(imports: Iterable[Import]) -> list[Import]:
    """The imports of a package above the importer's (:data:`LAYERS`)."""

    def rank(module: str) -> int:
        return LAYERS.index(module.split(".")[0])

    return [i for i in imports if rank(i.imported) > rank(i.importer)]


def import_cycles(imports: Iterable[Import]) -> list[list[str]]:
    """The modules that import each other, directly or through others: every strongly connected
    component of the import graph with more than one module (or a module importing itself),
    each sorted, in sorted order (Tarjan's algorithm)."""
    graph: dict[str, set[str]] = {}
    for i in imports:
        graph.setdefault(i.importer, set()).add(i.imported)
        graph.setdefault(i.imported, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph[node]):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component: list[str] = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1 or node in graph[node]:
                found.append(sorted(component))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(graph) + 100))
    try:
        for node in sorted(graph):
            if node not in index:
                visit(node)
    finally:
        sys.setrecursionlimit(limit)
    return sorted(found)


def modules(root: Path, packages: Sequence[str] = CHECKED) -> list[Path]:
    """Every ``.py`` file of ``packages`` under ``root``, sorted."""
    return sorted(file for package in packages for file in (root / package).rglob("*.py"))


def check(root: Path = ROOT, packages: Sequence[str] = CHECKED) -> list[str]:
    """One line per violation in the modules of ``packages`` under ``root``: each upward import
    (``file:line: importer imports imported (upward: ...)``), then each import cycle."""
    imports = [i for file in modules(root, packages) for i in find_imports(root, file)]
    problems = [
        f"{i.where(root)}: {i.importer} imports {i.imported}, an upward import"
        f" (layers, top first: {', '.join(reversed(LAYERS))})"
        for i in upward(imports)
    ]
    problems += [f"import cycle: {' <-> '.join(cycle)}" for cycle in import_cycles(imports)]
    return problems


def main(argv: Sequence[str] = ()) -> int:
    """``python -m tests.layers [ROOT]``: check the repository (or ``ROOT``); 1 on a violation."""
    problems = check(Path(argv[0]) if argv else ROOT)
    for problem in problems:
        print(problem)
    if problems:
        print(f"{len(problems)} layering violation(s)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
