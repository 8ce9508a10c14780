from __future__ import annotations

import json

import pytest

from .conftest import DATA
from .nrt_cli import nrt, nrt_process


def test_check_prints_the_summary():  # the command as a program: its own process, exit status 0
    result = nrt_process("check", str(DATA / "halfcheetah_a3.rm"))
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
        "findings": [],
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


def test_check_missing_file(tmp_path):  # its own process, exit status 1
    result = nrt_process("check", str(tmp_path / "absent.rm"))
    assert result.returncode == 1
    assert result.stderr.strip() == f"error: no such file: {tmp_path / 'absent.rm'}"


def test_draw_writes_png(tmp_path):
    out = tmp_path / "m.png"
    result = nrt("draw", str(DATA / "halfcheetah_a3.rm"), "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert out.read_bytes()[:4] == b"\x89PNG"


LINTED = "\n".join([
    "0",
    "[2, 4]",
    "(0, 0, '!a', ConstantRewardFunction(0))",
    "(0, 1, 'a', ConstantRewardFunction(0))",
    "(1, 1, '!bb', ConstantRewardFunction(0))",  # line 5: a typo for '!b'
    "(1, 2, 'b', ConstantRewardFunction(1))",
    "(3, 2, 'b', ConstantRewardFunction(1))",  # line 7: state 3 has no way in
])


def test_check_lints_are_warnings_then_errors_with_strict(tmp_path):
    path = tmp_path / "m.rm"
    path.write_text(LINTED)
    result = nrt("check", str(path), "--exclusive", "b,bb")
    assert result.returncode == 0, result.stderr
    assert f"warning: {path}:7: state 3 is unreachable from the initial state 0 [unreachable-state]" in result.stderr
    assert (
        f"warning: {path}:2: terminal state 4 is listed but no edge enters it [terminal-never-entered]" in result.stderr
    )
    assert (
        f"warning: {path}:5: proposition 'bb' occurs in one formula only (a typo?) [single-use-proposition]"
        in result.stderr
    )
    typo_free = tmp_path / "typo_free.rm"
    typo_free.write_text(LINTED.replace("'!bb'", "'!b'"))  # no overlap left for --strict to refuse first
    assert nrt("check", str(typo_free)).returncode == 0
    strict = nrt("check", str(typo_free), "--strict")
    assert strict.returncode == 1
    assert f"error: {typo_free}:7: state 3 is unreachable from the initial state 0 [unreachable-state]" in strict.stderr


def test_check_json_reports_findings_and_refusals(tmp_path):
    path = tmp_path / "m.rm"
    path.write_text(LINTED)
    info = json.loads(nrt("check", str(path), "--json", "--exclusive", "b,bb").stdout)
    kinds = [(f["kind"], f["line"], f["state"], f["proposition"]) for f in info["findings"]]
    assert kinds == [
        ("unreachable-state", 7, 3, None),
        ("unreachable-state", None, 4, None),
        ("terminal-never-entered", 2, 4, None),
        ("single-use-proposition", 5, None, "bb"),
    ]
    bad = tmp_path / "bad.rm"
    bad.write_text("0\n[1]\n(0, 1, 'a', Nope())\n")
    refused = nrt("check", str(bad), "--json")
    assert refused.returncode == 1
    error = json.loads(refused.stdout)
    assert error["line"] == 3 and error["error"].startswith(f"{bad}:3: unknown reward function 'Nope'")
    missing = nrt("check", str(tmp_path / "absent.rm"), "--json")
    assert json.loads(missing.stdout) == {"error": f"no such file: {tmp_path / 'absent.rm'}", "line": None}
    assert missing.returncode == 1


def test_check_env_propositions_must_cover_the_machine(tmp_path):
    path = tmp_path / "m.rm"
    path.write_text("0\n[2]\n(0, 0, '!A', ConstantRewardFunction(0))\n(0, 1, 'A', ConstantRewardFunction(0))\n"
                    "(1, 1, '!Z', ConstantRewardFunction(0))\n(1, 2, 'Z', ConstantRewardFunction(1))\n")
    result = nrt("check", str(path), "--env", "NChain-F")
    assert result.returncode == 1
    assert (
        f"error: {path}:5: proposition 'Z' is not produced by the labeler (it produces ['A', 'B', 'C', 'D', 'E', 'F'])"
        in result.stderr
    )
    assert (
        nrt("check", str(DATA.parent.parent / "torchrl_nrt/envs/machines/nchain_f.rm"), "--env", "NChain-F").returncode
        == 0
    )
