from __future__ import annotations

import pytest

from torchrl_nrt import RewardMachine
from torchrl_nrt.errors import RewardMachineSyntaxError
from torchrl_nrt.rm.reward_functions import ConstantReward, RewardControl

from .conftest import DATA, load


def test_paper_nchain_machine_loads_verbatim(nchain_rm):
    rm = nchain_rm
    assert rm.initial_state == 0
    assert rm.states == (0, 1, 2, 3, 4, 5)
    assert rm.terminal_states == (5,)
    assert rm.propositions == ("a", "b", "c", "d", "g", "grab")
    assert len(rm.edges) == 14
    grab = rm.edges[7]
    assert (grab.source, grab.target, grab.formula.to_text(), grab.reward) == (2, 5, "grab", ConstantReward(-7.48))
    assert grab.line == 11  # the text starts with a blank line


def test_paper_halfcheetah_machine_loads_verbatim(cheetah_rm):
    rm = cheetah_rm
    assert rm.propositions == ("a", "c", "e", "f", "g")
    assert [e.reward for e in rm.edges[:-1]] == [RewardControl()] * 9
    assert rm.edges[-1].reward == ConstantReward(1000.0)
    assert rm.overlaps() == []


def test_toro_icarte_style_file(office_rm):
    assert office_rm.propositions == ("e", "f", "g", "n")
    assert office_rm.edges[1].formula.to_text() == "e & !n"


@pytest.mark.parametrize("name", ["nchain_a22.rm", "halfcheetah_a3.rm", "office_toro.rm"])
def test_to_text_round_trips(name):
    rm = load(name)
    assert load_text(rm.to_text()) == rm


def load_text(text):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return RewardMachine.from_text(text)


def test_comments_blank_lines_and_spaces():
    rm = RewardMachine.from_text(
        "# a machine\n\n  0   # initial\n [ 2 , ] # terminals\n\n( 0 ,1,' a ', ConstantRewardFunction( 1 ))  # go\n"
        "(1, 2, \"b\", RewardForward())\n"
    )
    assert rm.terminal_states == (2,)
    assert [e.line for e in rm.edges] == [6, 7]


def test_continuing_machine():
    rm = RewardMachine.from_text("0\n[]\n(0, 0, 'True', ConstantRewardFunction(1))\n")
    assert rm.terminal_states == ()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0\n[1]\n(0, 1, 'a', ConstantRewardFunction(1)\n", r"m\.rm:3: unbalanced parentheses: \"\(0, 1, 'a', Const"),
        ("0\n[1]\n(0, 1, a, ConstantRewardFunction(1))\n", r"m\.rm:3: expected an edge"),
        ("0\n[1]\n(0, 1, '(a', ConstantRewardFunction(1))\n", r"m\.rm:3: unbalanced '\(' at column 0 in formula '\(a'"),
        ("0\n[1]\n(0, 1, 'a', RewardSomething())\n", r"m\.rm:3: unknown reward function 'RewardSomething'"),
        (
            "0\n[1]\n(0, 1, 'a', ConstantRewardFunction(x))\n",
            r"m\.rm:3: ConstantRewardFunction takes one number, got 'x'",
        ),
        ("0\n[1]\n(0, 1, 'a', RewardControl(2))\n", r"m\.rm:3: RewardControl\(\) takes no arguments, got '2'"),
        ("0\n[1]\n(x, 1, 'a', RewardControl())\n", r"m\.rm:3: source state must be a non-negative integer, got 'x'"),
        ("zero\n[1]\n", r"m\.rm:1: initial state must be a non-negative integer, got 'zero'"),
        ("0\n5\n", r"m\.rm:2: expected the terminal states as a list such as '\[5\]' or '\[\]'"),
        ("0\n", r"m\.rm: a reward machine needs an initial-state line and a terminal-states line"),
        (
            "0\n[1]\n(0, 1, 'a', RewardControl())\n(1, 0, 'b', RewardControl())\n",
            r"m\.rm:4: edge leaves terminal state 1",
        ),
        ("1\n[1]\n", r"m\.rm:1: the initial state 1 is also terminal"),
    ],
)
def test_errors_name_the_line(text, message):
    with pytest.raises(RewardMachineSyntaxError, match=message):
        RewardMachine.from_text(text, source="m.rm")


def test_from_file_names_the_path(tmp_path):
    path = tmp_path / "bad.rm"
    path.write_text("0\n[1]\n(0, 1, 'a &', RewardControl())\n")
    with pytest.raises(RewardMachineSyntaxError, match=r"bad\.rm:3: formula ends where an operand was expected"):
        RewardMachine.from_file(path)
    assert (DATA / "nchain_a22.rm").exists()
