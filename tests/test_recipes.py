from __future__ import annotations

import subprocess
import sys
from pathlib import Path

RECIPES = Path(__file__).resolve().parent.parent / "recipes"


def test_demo_walks_the_machine_to_the_goal():
    result = subprocess.run(
        [sys.executable, str(RECIPES / "demo_rm.py"), "--steps", "700"], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    visited = [int(line.split()[2]) for line in lines if line[:5].strip().isdigit()]
    assert visited[1:] == [1, 2, 3, 4, 5]  # every checkpoint, in order, then the goal
    assert "final RM state: 5, terminated: True" in result.stdout
