"""GymCopies gives what TorchRL's GymWrapper around gymnasium's SyncVectorEnv (auto-reset off) gives."""

from __future__ import annotations

import functools

import gymnasium
import pytest
import torch
from torchrl.data import Unbounded
from torchrl.envs import GymWrapper, default_info_dict_reader
from torchrl.envs.utils import check_env_specs

from torchrl_nrt.envs.gym_copies import GymCopies
from torchrl_nrt.envs.mujoco import INFO_KEYS
from torchrl_nrt.errors import NRTError


def reference(env_id: str, n: int, max_steps: int) -> GymWrapper:
    vector = gymnasium.vector.SyncVectorEnv(
        [functools.partial(gymnasium.make, env_id, max_episode_steps=max_steps)] * n,
        autoreset_mode=gymnasium.vector.AutoresetMode.DISABLED,
    )
    env = GymWrapper(vector)
    env.set_info_dict_reader(
        default_info_dict_reader(list(INFO_KEYS), spec=[Unbounded((n,), dtype=d) for d in INFO_KEYS.values()])
    )
    return env


def play(env, actions: torch.Tensor) -> torch.Tensor:
    """Steps ``actions`` with TorchRL's step_and_maybe_reset (finished copies reset one by one)."""
    data, rows = env.reset(), []
    for action in actions:
        data["action"] = action
        step, data = env.step_and_maybe_reset(data)
        rows.append(step.clone())
    return torch.stack(rows)


@pytest.mark.parametrize("env_id", ["Ant-v5", "Hopper-v5"])
def test_copies_replay_the_wrapped_vector_env_exactly(env_id):
    n, max_steps = 3, 30
    ours = GymCopies(env_id, n, max_episode_steps=max_steps, info_keys=INFO_KEYS)
    theirs = reference(env_id, n, max_steps)
    check_env_specs(ours)
    for spec in ("observation_spec", "action_spec", "reward_spec", "done_spec"):
        assert getattr(ours, spec) == getattr(theirs, spec), spec
    ours.set_seed(11)
    theirs.set_seed(11)
    low, high = ours.action_spec.space.low, ours.action_spec.space.high
    actions = low + (high - low) * torch.rand(120, *ours.action_spec.shape, generator=torch.Generator().manual_seed(0))
    a, b = play(ours, actions), play(theirs, actions)
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert torch.equal(a[key], b[key]), key
    # the episodes ended (falls, the time limit) and the copies were reset one by one
    done = a["next", "done"].squeeze(-1)
    assert int(a["next", "truncated"].sum()) >= n and bool((done.any(-1) & ~done.all(-1)).any())
    # each copy plays its own seed
    assert not torch.equal(a["observation"][0, 0], a["observation"][0, 1])
    ours.close()
    theirs.close()


def test_bad_input_is_named():
    with pytest.raises(NRTError, match=r"GymCopies\('Ant-v5'\): num_envs must be positive, got 0"):
        GymCopies("Ant-v5", 0)
    with pytest.raises(
        NRTError, match=r"GymCopies\('CartPole-v1'\): the action space must be a Box, got Discrete\(2\)"
    ):
        GymCopies("CartPole-v1", 2)
