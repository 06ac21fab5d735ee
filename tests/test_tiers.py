"""The folders are the tiers: import-linter's contracts in pyproject.toml, run as `lint-imports` would."""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_tier_contracts_are_kept():
    exe = shutil.which("lint-imports")
    if exe is None:
        pytest.skip("import-linter is not installed (pip install '.[test]')")
    res = subprocess.run([exe, "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert "0 broken" in res.stdout


def test_relight_top_level_stays_small():
    modules = sorted(p.name for p in (ROOT / "relight").glob("*.py"))
    assert len(modules) <= 8, modules
