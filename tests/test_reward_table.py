from __future__ import annotations

import pytest
import torch

from torchrl_nrt import RewardMachine
from torchrl_nrt.errors import RewardTableError
from torchrl_nrt.rm.reward_table import RewardTable, potentials_tensor

CHAIN = (
    "0\n[3]\n(0, 1, 'a', ConstantRewardFunction(0))\n(1, 2, 'b', ConstantRewardFunction(0))\n"
    "(2, 3, 'c', ConstantRewardFunction(1))\n"
)


def test_shaping_values_follow_eq4():
    rm = RewardMachine.from_text(CHAIN)
    table = RewardTable.potential_shaping(rm, {0: 1.0, 1: 2.0, 2: 4.0, 3: 8.0}, gamma=0.9)
    u = torch.tensor([0, 1, 2, 1, 2])
    u_next = torch.tensor([1, 1, 3, 2, 2])
    transition = torch.tensor([0, 3 + 1, 2, 1, 3 + 2])
    terminated = torch.tensor([False, False, True, False, True])
    got = table.reward(u, u_next, transition, terminated)
    # 0.9*2-1, (0.9-1)*2, goal: -4 (phi(terminal)=0 on termination), 0.9*4-2, env termination in u=2: -4
    assert torch.allclose(got, torch.tensor([0.8, -0.2, -4.0, 1.6, -4.0]))


def test_machine_rewards_are_kept_on_request():
    rm = RewardMachine.from_text(CHAIN)
    table = RewardTable.potential_shaping(rm, [0.0, 0.0, 0.0, 0.0], gamma=1.0, keep_machine_rewards=True)
    assert table.reward(torch.tensor([2]), torch.tensor([3]), torch.tensor([2]), torch.tensor([True])).item() == 1.0
    assert (
        RewardTable.from_machine(rm)
        .reward(torch.tensor([2]), torch.tensor([3]), torch.tensor([2]), torch.tensor([True]))
        .item()
        == 1.0
    )


def test_potentials_errors_name_the_states():
    rm = RewardMachine.from_text(CHAIN)
    with pytest.raises(RewardTableError, match=r"missing \[3\], unknown \[7\]"):
        potentials_tensor(rm, {0: 1.0, 1: 1.0, 2: 1.0, 7: 1.0})
    with pytest.raises(RewardTableError, match=r"expected 4 potentials \(one per state \(0, 1, 2, 3\)\), got 2"):
        potentials_tensor(rm, [1.0, 2.0])
    with pytest.raises(RewardTableError, match="potentials must be finite"):
        potentials_tensor(rm, [1.0, float("nan"), 0.0, 0.0])
    with pytest.raises(RewardTableError, match=r"gamma must lie in \[0, 1\], got 1.5"):
        RewardTable.potential_shaping(rm, [0.0] * 4, gamma=1.5)


def test_table_size_check():
    rm = RewardMachine.from_text(CHAIN)
    other = RewardMachine.from_text("0\n[1]\n(0, 1, 'a', RewardControl())\n")
    with pytest.raises(
        RewardTableError,
        match="the reward table has 3 transitions and 2 states, the machine 7 transitions and 4 states",
    ):
        RewardTable.from_machine(other).check_machine(rm)


@pytest.mark.parametrize("terminal_potential", ["zero", "keep"])
def test_failure_penalty_is_paid_only_when_the_env_ends_outside_the_terminal_states(terminal_potential):
    rm = RewardMachine.from_text(CHAIN)
    potentials = torch.tensor([0.0, 2.0, 4.0, 8.0])
    plain = RewardTable(torch.zeros(7, 3), torch.ones(7, dtype=torch.bool), potentials, 1.0, terminal_potential)
    table = plain.with_failure_penalty(rm, 10.0)
    u, u_next = torch.tensor([0, 1, 2, 2, 1]), torch.tensor([1, 1, 3, 2, 2])
    transition = torch.tensor([0, 3 + 1, 2, 3 + 2, 1])
    terminated = torch.tensor([False, True, True, False, True])  # step, fall in u1, goal, step, fall on a checkpoint
    expected = plain.reward(u, u_next, transition, terminated) - 10.0 * torch.tensor([0.0, 1.0, 0.0, 0.0, 1.0])
    torch.testing.assert_close(table.reward(u, u_next, transition, terminated), expected)
    # the same over the JSON round trip, and the telescoped sum of an episode that falls in u2
    again = RewardTable.from_json(table.to_json(rm))
    assert again.failure_penalty == 10.0 and again.terminal.tolist() == [False, False, False, True]
    ep_u, ep_next = torch.tensor([0, 1, 2]), torch.tensor([1, 2, 2])
    ep_t, ep_term = torch.tensor([0, 1, 3 + 2]), torch.tensor([False, False, True])
    total = float(again.reward(ep_u, ep_next, ep_t, ep_term).sum())
    assert total == pytest.approx((0.0 if terminal_potential == "zero" else 4.0) - 0.0 - 10.0)


def test_failure_penalty_errors():
    rm = RewardMachine.from_text(CHAIN)
    table = RewardTable.from_machine(rm)
    with pytest.raises(RewardTableError, match=r"failure_penalty must be a finite number >= 0, got -1.0"):
        table.with_failure_penalty(rm, -1.0)
    with pytest.raises(RewardTableError, match=r"failure_penalty needs the machine's terminal states \(terminal=...\)"):
        RewardTable(table.coefficients, table.shaping, table.potentials, 1.0, "keep", 2.0)
    with pytest.raises(RewardTableError, match=r"terminal must have shape \(4,\) \(one per state\), got \(2,\)"):
        RewardTable(table.coefficients, table.shaping, table.potentials, 1.0, "keep", 2.0, [True, False])
    other = RewardMachine.from_text(
        CHAIN.replace("[3]", "[2, 3]").replace(
            "(2, 3, 'c', ConstantRewardFunction(1))\n", "(1, 3, 'c', ConstantRewardFunction(1))\n"
        )
    )
    with pytest.raises(
        RewardTableError,
        match=r"failure_penalty counts states \[3\] as terminal, the machine's terminal states are \[2, 3\]",
    ):
        table.with_failure_penalty(rm, 1.0).check_machine(other)
