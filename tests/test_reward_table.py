from __future__ import annotations

import pytest
import torch

from torchrl_nrt import RewardMachine
from torchrl_nrt.errors import RewardTableError
from torchrl_nrt.rm.reward_table import RewardTable, potentials_tensor

CHAIN = "0\n[3]\n(0, 1, 'a', ConstantRewardFunction(0))\n(1, 2, 'b', ConstantRewardFunction(0))\n(2, 3, 'c', ConstantRewardFunction(1))\n"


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
    assert RewardTable.from_machine(rm).reward(torch.tensor([2]), torch.tensor([3]), torch.tensor([2]), torch.tensor([True])).item() == 1.0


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
    with pytest.raises(RewardTableError, match="the reward table has 3 transitions and 2 states, the machine 7 transitions and 4 states"):
        RewardTable.from_machine(other).check_machine(rm)
