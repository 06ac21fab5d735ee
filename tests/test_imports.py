"""No import circles among the project's modules: ``relight/`` and, when it exists, the service in ``server/``.

The modules are parsed, not imported: every ``import`` and ``from ... import`` counts, at module level and
inside functions, classes or ``if`` blocks alike (a function-level import is a circle that waits for the
first call). Relative imports are resolved; ``from . import x`` is an import of the submodule ``x`` when
there is one, else of the package; an import of a package is an import of its ``__init__``;
``importlib.import_module("...")`` and ``__import__("...")`` with a literal name count too. Importing a
submodule is not counted as an import of the packages above it (they are already being imported when it
runs). A strongly connected component of more than one module is a circle, and each is reported with
the import lines that make it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The project's source trees, each (folder, the folder its modules are imported from): the library, and
#: the HTTP service's own distribution (``server/``, its package inside) when it is there.
SOURCE_TREES = (("relight", "."), ("server", "server"))


def module_name(path: Path, import_root: Path) -> str:
    """The dotted name of a source file imported from ``import_root`` (``a/b/__init__.py`` is ``a.b``)."""
    parts = list(path.relative_to(import_root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_modules(root: Path = ROOT, trees=SOURCE_TREES) -> dict[str, Path]:
    """Dotted name -> file, for every module in a package of the source trees that exist (loose files at
    an import root, such as a distribution's ``setup.py``, are scripts, not modules of the project)."""
    modules = {}
    for tree, import_root in trees:
        for path in sorted((root / tree).rglob("*.py")):
            if "__pycache__" in path.parts or path.parent == root / import_root:
                continue
            name = module_name(path, root / import_root)
            if name not in modules or path.name == "__init__.py":  # a package shadows x.py, as in Python
                modules[name] = path
    return modules


def _imported_names(tree: ast.AST, name: str, is_package: bool):
    """(dotted target, line) for every import in a module, the names of ``from`` imports as candidates."""
    package = name.split(".") if is_package else name.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, (), node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module
            yield target, tuple(alias.name for alias in node.names), node.lineno
        elif (
            isinstance(node, ast.Call)
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
            and (
                (isinstance(node.func, ast.Name) and node.func.id in ("__import__", "import_module"))
                or (isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
            )
        ):
            yield node.args[0].value, (), node.lineno


def import_graph(modules: dict[str, Path]) -> dict[str, dict[str, list[int]]]:
    """module -> {imported project module: [line numbers]}; imports of other distributions are left out."""
    graph: dict[str, dict[str, list[int]]] = {name: {} for name in modules}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for target, names, line in _imported_names(tree, name, path.name == "__init__.py"):
            hits = [f"{target}.{n}" for n in names if f"{target}.{n}" in modules]  # from pkg import submodule
            if len(hits) < len(names) or not names:  # names that are not submodules: the module (or package)
                parts = target.split(".")
                while parts and ".".join(parts) not in modules:
                    parts.pop()  # import a.b.c of a non-module c: the deepest module it names
                if parts:
                    hits.append(".".join(parts))
            for hit in hits:
                if hit != name:
                    graph[name].setdefault(hit, []).append(line)
    return graph


def strongly_connected(graph: dict[str, dict]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted, largest first."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found, key=lambda c: (-len(c), c))


def describe(component: list[str], graph, modules: dict[str, Path], root: Path = ROOT) -> str:
    """The component's modules and every import between them, with file and line."""
    members = set(component)
    lines = [f"{len(component)} modules in a circle: {', '.join(component)}"]
    for source in component:
        for target, at in sorted(graph[source].items()):
            if target in members:
                where = modules[source].relative_to(root) if modules[source].is_relative_to(root) else modules[source]
                lines.append(f"    {source} -> {target}  ({where}:{', '.join(map(str, at))})")
    return "\n".join(lines)


def circles(root: Path = ROOT, trees=SOURCE_TREES) -> str:
    """A report of every import circle under the source trees; empty when there is none."""
    modules = project_modules(root, trees)
    graph = import_graph(modules)
    return "\n".join(describe(c, graph, modules, root) for c in strongly_connected(graph))


def test_no_import_circles():
    report = circles()
    if report:
        pytest.fail("import circles among the project's modules:\n" + report, pytrace=False)


def test_the_check_finds_circles(tmp_path):
    """The check itself: function-level, relative and ``from . import`` circles are found; a DAG is not."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "from .a import f\n",
        "a.py": "def f():\n    from .sub import b\n    return b\n",  # a -> pkg.sub.b, inside a function
        "sub/__init__.py": "",
        "sub/b.py": "from .. import c\n",  # pkg.sub.b -> pkg.c (a submodule)
        "c.py": "import pkg.a as again\n",  # pkg.c -> pkg.a: a, b, c form a circle
        "d.py": "from . import f\nfrom pkg.sub import b\n",  # d -> pkg (its __init__), d -> b: no circle
        "e.py": "import importlib\n\ndef g():\n    return importlib.import_module('pkg.d')\n",
    }
    for rel, text in files.items():
        (pkg / rel).write_text(text)
    modules = project_modules(tmp_path, (("pkg", "."),))
    assert set(modules) == {"pkg", "pkg.a", "pkg.sub", "pkg.sub.b", "pkg.c", "pkg.d", "pkg.e"}
    graph = import_graph(modules)
    assert graph["pkg.d"] == {"pkg": [1], "pkg.sub.b": [2]} and graph["pkg.e"] == {"pkg.d": [4]}
    assert strongly_connected(graph) == [["pkg.a", "pkg.c", "pkg.sub.b"]]
    report = circles(tmp_path, (("pkg", "."),))
    assert "3 modules in a circle: pkg.a, pkg.c, pkg.sub.b" in report
    assert "pkg.a -> pkg.sub.b  (pkg/a.py:2)" in report and "pkg.c -> pkg.a  (pkg/c.py:1)" in report
    (pkg / "c.py").write_text("")
    assert circles(tmp_path, (("pkg", "."),)) == ""
