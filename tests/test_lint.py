from __future__ import annotations

import pytest

from torchrl_nrt import RewardMachine
from torchrl_nrt.envs import load_rm, machine_names


def machine(*edges, terminals="[9]"):
    lines = ["0", terminals, *(f"({a}, {b}, '{f}', ConstantRewardFunction({r}))" for a, b, f, r in edges)]
    return RewardMachine.from_text("\n".join(lines), source="m.rm")


def test_dead_end_names_the_state_and_its_first_line():
    rm = machine((0, 1, "a & !b", 0), (0, 9, "b", 1), (1, 1, "!a", 0), (1, 1, "a", 0))
    (finding,) = rm.lint()
    assert str(finding) == "m.rm:3: state 1 is a dead end: no terminal state can be reached from it [dead-end]"
    assert finding.state == 1 and not finding.error


def test_every_stuck_state_is_a_dead_end():
    rm = machine((0, 1, "a", 0), (0, 9, "b", 1), (1, 2, "a", 0), (2, 2, "!a", 0), (2, 1, "a", 0))
    assert [f.state for f in rm.lint() if f.kind == "dead-end"] == [1, 2]


def test_continuing_machines_have_no_dead_ends():
    rm = machine((0, 1, "a", 0), (1, 0, "a", 1), terminals="[]")
    assert [f for f in rm.lint() if f.kind == "dead-end"] == []


def test_unknown_proposition_is_an_error():
    rm = machine((0, 0, "!a", 0), (0, 9, "a", 1))
    (finding,) = rm.lint(propositions=["b"])
    assert finding.error and finding.kind == "unknown-proposition" and finding.line == 3
    assert finding.message == "proposition 'a' is not produced by the labeler (it produces ['b'])"


@pytest.mark.parametrize("name", machine_names())
def test_shipped_machines_have_no_findings(name):
    assert load_rm(name).lint() == []
