"""CheetahLoop: the env's reward is the loop machine's, step for step, on a real HalfCheetah trajectory."""

from __future__ import annotations

import pytest
import torch

from torchrl_nrt.envs import load_rm, make_env, make_stacked_env
from torchrl_nrt.envs.cheetah_loop import loops
from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.reward_table import RewardTable

LOOP_PAY = 500.0  # the task's pay per loop (machines/cheetah_loop.rm, Toro Icarte's t10)


def expected_rewards(x: list[float], ctrl: list[float], lower: float, upper: float) -> tuple[list[float], int]:
    """The loop task's reward written out by hand: past ``upper`` arms the loop, past ``lower`` then pays."""
    armed, out, count = False, [], 0
    for xi, ci in zip(x, ctrl, strict=True):
        if not armed:
            armed = xi > upper
            out.append(ci)
        elif xi < lower:
            armed, count = False, count + 1
            out.append(LOOP_PAY)
        else:
            out.append(ci)
    return out, count


def test_the_env_pays_each_loop_and_the_control_cost_otherwise():
    lower, upper, steps = -0.6, -0.03, 400  # a random cheetah drifts backwards: one loop within reach
    env = make_env("CheetahLoop", max_steps=steps, lower=lower, upper=upper, seed=0)
    torch.manual_seed(0)
    data = env.rollout(steps)
    x = data["next", "x_position"].tolist()
    rewards, count = expected_rewards(x, data["next", "reward_ctrl"].tolist(), lower, upper)
    assert count >= 1
    assert data["next", "reward"].squeeze(-1).tolist() == pytest.approx(rewards, abs=1e-6)
    # the agent's machine (default keys) and the task's (private keys) agree, and loops() counts the pay
    assert torch.equal(data["next", "rm_state"], data["next", "task_rm_state"])
    assert int(loops(data["rm_state"], data["next", "rm_state"]).sum()) == count
    assert not bool(data["next", "terminated"].any())  # no terminal state: only the time limit ends it
    env.close()


def test_a_stacked_env_translates_on_top_of_the_task_reward():
    rm = load_rm("CheetahLoop")
    env = make_stacked_env("CheetahLoop", RewardTable.from_machine(rm), max_steps=30, num_envs=2, seed=1)
    data = env.rollout(30)
    # the machine's own table on top of its own reward: shaped = 2 x reward
    assert torch.allclose(data["next", "shaped_reward"], 2 * data["next", "reward"])
    assert data["next", "task_rm_state"].shape == (2, 30)
    env.close()


def test_bad_thresholds_are_named():
    with pytest.raises(NRTError, match=r"CheetahLoop needs lower < upper, got lower=2.0, upper=-2.0"):
        make_env("CheetahLoop", lower=2.0, upper=-2.0)
    with pytest.raises(NRTError, match=r"'CheetahLoop' does not take option\(s\) \['control_penalty'\]"):
        make_env("CheetahLoop", control_penalty=False)  # the machine's control cost is the task's
