"""The service uses only relight's public names: no private module, function or attribute."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "relight_server"


def test_the_service_imports_only_public_names_of_relight():
    private = []
    for path in sorted(PACKAGE.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] == "relight":
                modules = node.module.split(".") + [alias.name for alias in node.names]
                private += [f"{path.name}:{node.lineno} {node.module}" for m in modules if m.startswith("_")]
            elif isinstance(node, ast.Import):
                private += [f"{path.name}:{node.lineno} {a.name}" for a in node.names if "._" in a.name]
            elif isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
                base = node.value
                while isinstance(base, ast.Attribute):
                    base = base.value
                if isinstance(base, ast.Name) and base.id in ("relight", "ocio"):
                    private.append(f"{path.name}:{node.lineno} .{node.attr}")
    assert not private, private
