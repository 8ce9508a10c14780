from __future__ import annotations

import json
import subprocess
import sys

import pytest

from .conftest import DATA


def nrt(*args):
    return subprocess.run([sys.executable, "-m", "torchrl_nrt.cli", *args], capture_output=True, text=True, timeout=120)


def test_check_prints_the_summary():
    result = nrt("check", str(DATA / "halfcheetah_a3.rm"))
    assert result.returncode == 0, result.stderr
    assert "initial state:   0" in result.stdout
    assert "terminal states: [5]" in result.stdout
    assert "propositions:    ['a', 'c', 'e', 'f', 'g']" in result.stdout
    assert "edges:           10" in result.stdout


def test_check_json():
    result = nrt("check", str(DATA / "nchain_a22.rm"), "--json")
    assert result.returncode == 0
    info = json.loads(result.stdout)
    assert info == {
        "initial_state": 0,
        "states": [0, 1, 2, 3, 4, 5],
        "terminal_states": [5],
        "propositions": ["a", "b", "c", "d", "g", "grab"],
        "num_edges": 14,
    }
    assert result.stderr.count("warning: ") == 4  # the paper's overlaps, reported not fatal


def test_check_strict_fails_on_overlaps_and_exclusive_fixes_it():
    result = nrt("check", str(DATA / "nchain_a22.rm"), "--strict")
    assert result.returncode == 1
    assert "nchain_a22.rm:6: edges leaving state 0 overlap: 'a' (line 5) and 'c' (line 6)" in result.stderr
    ok = nrt("check", str(DATA / "nchain_a22.rm"), "--strict", "--exclusive", "a,b,c,d,g,grab")
    assert ok.returncode == 0, ok.stderr


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0\n[1]\n(0, 1, 'a', Nope())\n", "bad.rm:3: unknown reward function 'Nope'"),
        ("0\n[1]\n(0, 1, 'a&(b', RewardControl())\n", "bad.rm:3: unbalanced '('"),
    ],
)
def test_check_bad_file_exits_1_with_the_line(tmp_path, text, message):
    path = tmp_path / "bad.rm"
    path.write_text(text)
    result = nrt("check", str(path))
    assert result.returncode == 1
    assert result.stdout == ""
    assert message in result.stderr


def test_check_missing_file(tmp_path):
    result = nrt("check", str(tmp_path / "absent.rm"))
    assert result.returncode == 1
    assert "absent.rm" in result.stderr


def test_draw_writes_png(tmp_path):
    out = tmp_path / "m.png"
    result = nrt("draw", str(DATA / "halfcheetah_a3.rm"), "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert out.read_bytes()[:4] == b"\x89PNG"
