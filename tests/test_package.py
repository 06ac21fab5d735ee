import subprocess
import sys
from pathlib import Path

import relight

ROOT = Path(__file__).resolve().parents[1]


def test_import_stays_light():
    code = "import sys, relight; print(' '.join(sorted(m for m in ('colour', 'moderngl', 'matplotlib', 'numba', "
    code += "'fastapi', 'PyOpenColorIO', 'OpenImageIO', 'cv2') if m in sys.modules)))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == ""


def test_public_names_are_the_documented_ones():
    readme = (ROOT / "README.md").read_text()
    for name in ("coefficients", "multiply", "divide", "with_transfer", "blend", "spaces"):
        assert f"{name}(" in readme
    assert sorted(relight.__all__) == sorted(n for n in relight.__all__ if hasattr(relight, n))


def test_ruff_is_clean():
    res = subprocess.run([sys.executable, "-m", "ruff", "check", str(ROOT)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_import_leaves_the_environment_alone():
    code = "import os; before = dict(os.environ); import relight, relight.cli; print(before == dict(os.environ))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "True"


def test_nothing_imports_the_command_line():
    """The CLI is the outermost front: relight's modules, fronts included, import nothing from it."""
    import ast

    offenders = []
    package = ROOT / "relight"
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package)
        if rel.parts[0] in ("cli", "server"):  # the CLI itself; relight/server is moving to server/
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                module = node.module or ""
                if node.level:  # relative: resolve against the file's package
                    base = ["relight", *rel.parts[:-1]][: len(rel.parts) - node.level + 1]
                    module = ".".join([*base, *([module] if module else [])])
                names = [module] + [f"{module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            if any(n == "relight.cli" or n.startswith("relight.cli.") for n in names):
                offenders.append(f"{rel}:{node.lineno}")
    assert offenders == []
