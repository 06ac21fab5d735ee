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
    for name in ("coefficients", "multiply", "divide", "with_transfer", "blend", "list_spaces"):
        assert f"{name}(" in readme
    assert sorted(relight.__all__) == sorted(n for n in relight.__all__ if hasattr(relight, n))


def test_ruff_is_clean():
    res = subprocess.run([sys.executable, "-m", "ruff", "check", str(ROOT)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_import_leaves_the_environment_alone():
    code = "import os; before = dict(os.environ); import relight, relight.cli; print(before == dict(os.environ))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "True"
