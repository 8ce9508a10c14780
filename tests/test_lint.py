"""The lint rules of pyproject.toml's ``[tool.ruff]`` sections hold over the whole tree."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_reports_no_finding():
    """``ruff check`` (the test extra's version) on the package, recipes, benchmarks and tests: no finding."""
    run = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--no-cache", "--output-format", "concise", "."],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 0, f"ruff check found:\n{run.stdout}{run.stderr}"
