from __future__ import annotations

import warnings

import networkx as nx
import pytest
import torch

from torchrl_nrt import RewardMachine
from torchrl_nrt.errors import (
    OverlappingEdgesError,
    OverlappingEdgesWarning,
    RewardMachineError,
    UnknownPropositionError,
)

OVERLAP = "0\n[1, 2]\n(0, 1, 'a', ConstantRewardFunction(1))\n(0, 2, 'b', ConstantRewardFunction(-1))\n"


def test_overlap_is_a_warning_naming_both_formulas_and_a_witness():
    with pytest.warns(OverlappingEdgesWarning) as record:
        rm = RewardMachine.from_text(OVERLAP, source="m.rm")
    assert len(record) == 1
    assert str(record[0].message) == (
        "m.rm:4: edges leaving state 0 overlap: 'a' (line 3) and 'b' (line 4) both fire when exactly {a, b} hold; "
        "the earlier line wins"
    )
    # the earlier line wins
    assert rm.next_state(torch.tensor([0]), torch.tensor([[True, True]])).tolist() == [1]


def test_overlap_is_an_error_when_strict():
    with pytest.raises(OverlappingEdgesError, match=r"m\.rm:4: edges leaving state 0 overlap: 'a' \(line 3\) and 'b'"):
        RewardMachine.from_text(OVERLAP, source="m.rm", strict=True)


def test_exclusive_propositions_remove_the_overlap():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rm = RewardMachine.from_text(OVERLAP, exclusive=[("a", "b")], strict=True)
    assert rm.exclusive == (frozenset({"a", "b"}),)


def test_paper_nchain_overlaps_vanish_with_one_hot_checkpoints(nchain_rm):
    assert len(nchain_rm.overlaps()) == 4
    text = nchain_rm.to_text()
    strict = RewardMachine.from_text(text, strict=True, exclusive=[nchain_rm.propositions])
    assert strict == RewardMachine.from_text(text, exclusive=[nchain_rm.propositions])


def test_unknown_propositions():
    with pytest.raises(
        UnknownPropositionError, match=r"<text>:3: formula 'a & q' uses undeclared proposition\(s\) \['q'\]"
    ):
        RewardMachine.from_text("0\n[1]\n(0, 1, 'a&q', RewardControl())\n", propositions=["a", "b"])
    with pytest.raises(
        UnknownPropositionError, match=r"exclusive group \['a', 'z'\] names unknown proposition\(s\) \['z'\]"
    ):
        RewardMachine.from_text("0\n[1]\n(0, 1, 'a', RewardControl())\n", exclusive=[("a", "z")])


def test_declared_proposition_order_sets_the_bit_order():
    rm = RewardMachine.from_text("0\n[1]\n(0, 1, 'b', RewardControl())\n", propositions=["b", "a"])
    assert rm.propositions == ("b", "a")
    assert rm.next_state(torch.tensor([0, 0]), torch.tensor([[True, False], [False, True]])).tolist() == [1, 0]


def test_no_match_stays_with_reward_zero(cheetah_rm):
    u = torch.tensor([2])
    nothing = torch.zeros(1, 5, dtype=torch.bool)
    u_next, transition = cheetah_rm.step(u, nothing)
    # '!f' fires in state 2 when nothing holds: that edge, not the implicit stay
    assert (u_next.item(), transition.item()) == (2, 4)
    rm = RewardMachine.from_text("0\n[1]\n(0, 1, 'a', ConstantRewardFunction(5))\n")
    u_next, transition = rm.step(torch.tensor([0]), torch.tensor([[False]]))
    assert (u_next.item(), transition.item()) == (0, len(rm.edges) + 0)
    assert rm.transition_reward(transition).tolist() == [0.0]


def test_no_match_error_requires_complete_edges():
    with pytest.raises(RewardMachineError, match=r"no edge leaving state 0 fires when exactly \[\] hold"):
        RewardMachine.from_text("0\n[1]\n(0, 1, 'a', ConstantRewardFunction(5))\n", no_match="error")
    rm = RewardMachine.from_text(
        "0\n[1]\n(0, 0, '!a', RewardControl())\n(0, 1, 'a', RewardControl())\n", no_match="error"
    )
    assert rm.no_match == "error"


def test_properties_and_indices():
    rm = RewardMachine.from_text("3\n[9, 7]\n(3, 7, 'a', RewardControl())\n(3, 9, 'b&!a', RewardControl())\n")
    assert rm.states == (3, 7, 9)
    assert rm.terminal_states == (7, 9)
    assert (rm.initial_state, rm.initial_index) == (3, 0)
    assert rm.state_index(9) == 2
    assert rm.num_transitions == 2 + 3
    assert rm.transition_endpoints(1) == (3, 9)
    assert rm.transition_endpoints(2 + 1) == (7, 7)
    with pytest.raises(RewardMachineError, match=r"5 is not a state of this machine; states: \(3, 7, 9\)"):
        rm.state_index(5)


def test_transition_reward_reads_env_terms(cheetah_rm):
    t = torch.tensor([0, 9, 10])  # RewardControl, Constant(1000), stay
    ctrl = torch.tensor([-0.5, -0.5, -0.5])
    assert cheetah_rm.transition_reward(t, control=ctrl).tolist() == [-0.5, 1000.0, 0.0]


def test_to_networkx_keeps_multi_edges_and_attributes():
    rm = RewardMachine.from_text(
        "0\n[1, 2]\n(0, 1, 'a', ConstantRewardFunction(1))\n(0, 1, 'b&!a', ConstantRewardFunction(2))\n"
        "(0, 2, 'c&!a&!b', ConstantRewardFunction(-1))\n"
    )
    g = rm.to_networkx()
    assert isinstance(g, nx.MultiDiGraph)
    assert g.number_of_edges(0, 1) == 2
    assert g.nodes[0] == {"index": 0, "initial": True, "terminal": False}
    assert g.nodes[2]["terminal"] and g.nodes[1]["terminal"]
    assert g.edges[0, 1, "b & !a"]["reward"] == "ConstantRewardFunction(2.0)"
    assert g.graph == {"initial_state": 0, "propositions": ("a", "b", "c")}


def test_draw_writes_a_png(tmp_path, nchain_rm):
    out = nchain_rm.draw(tmp_path / "m.png")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 10_000


def test_equality_ignores_line_numbers():
    a = RewardMachine.from_text("0\n[1]\n(0, 1, 'a', RewardControl())\n")
    b = RewardMachine.from_text("\n\n0\n[1]\n\n(0, 1, 'a', RewardControl())\n")
    c = RewardMachine.from_text("0\n[1]\n(0, 1, 'a', RewardForward())\n")
    assert a == b and a != c
