"""Counterfactual replay (CRM): every sampled row replayed from each RM state, exactly as the transforms would step
it."""

from __future__ import annotations

import pytest
import torch
from torchrl.data import LazyTensorStorage, PrioritizedSampler, RandomSampler, SamplerWithoutReplacement
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_nrt import RewardMachine
from torchrl_nrt.errors import MissingEntryError, NRTError
from torchrl_nrt.replay import CounterfactualReplayBuffer, counterfactual_states
from torchrl_nrt.testing import ScriptedLabelEnv, scripted_conditions
from torchrl_nrt.transforms import (
    LabelingTransform,
    RewardMachineReward,
    RewardMachineStack,
    RewardMachineStateObservation,
    RewardMachineTransform,
)

from .test_stack import machine_and_table

STEPPED = ["rm_state", "rm_state_onehot", "shaped_reward", "terminated", "done", "rm_transition"]


def collect(rm, props, table, steps: int, seed: int, batch_size=()):
    gen = torch.Generator().manual_seed(seed)
    labels = torch.rand(steps, *batch_size, len(props), generator=gen) < 0.3
    scheduled = torch.rand(steps, *batch_size, generator=gen) < 0.05  # the env's own terminations
    stack = RewardMachineStack(
        rm, scripted_conditions(props), table, one_hot=True, write_labels=True, write_transition=True,
        write_env_terminated=True,
    )  # fmt: skip
    env = TransformedEnv(ScriptedLabelEnv(labels, scheduled, batch_size=batch_size, reward_ctrl=True), stack)
    return env.rollout(steps, break_when_any_done=False)


def stepped_by_the_transforms(rm, props, table, stored, u):
    """What the separate transforms write when the step of ``stored`` is taken from RM states ``u``."""
    stages = Compose(
        LabelingTransform(rm, scripted_conditions(props)),
        RewardMachineTransform(rm),
        RewardMachineReward(table),
        RewardMachineStateObservation(rm),
    )
    root = stored.exclude("next").clone().set("rm_state", u)
    nxt = stored["next"].select("observation", "reward", "reward_ctrl", "truncated").clone()
    env_terminated = stored["next", "env_terminated"]
    nxt.set("terminated", env_terminated.clone()).set("done", env_terminated | stored["next", "truncated"])
    return stages._step(root, nxt), stages[-1].eye[u]


@pytest.mark.parametrize("seed", range(8))
def test_counterfactual_rows_equal_the_transforms_stepped_from_each_state(seed):
    rm, props, table = machine_and_table(seed, "zero" if seed % 2 else "keep")
    data = collect(rm, props, table, 120, seed)
    rb = CounterfactualReplayBuffer(
        rm, table, storage=LazyTensorStorage(120), sampler=SamplerWithoutReplacement(), batch_size=120
    )
    rb.extend(data)
    batch = rb.sample()
    states = counterfactual_states(rm)
    k = len(states)
    assert batch.batch_size == (120 * k,) and rb.num_counterfactuals == k
    stored = data[batch["index"]]
    u = torch.tensor(states).repeat(120)
    assert (batch["rm_state"] == u).all()
    expected, onehot = stepped_by_the_transforms(rm, props, table, stored, u)
    for key in STEPPED:
        torch.testing.assert_close(batch["next", key], expected[key], rtol=0, atol=0, msg=key)
    torch.testing.assert_close(batch["rm_state_onehot"], onehot, rtol=0, atol=0)
    for key in ("observation", "reward", "reward_ctrl", "env_terminated", "rm_labels"):  # copied as stored
        assert (batch["next", key] == stored["next", key]).all(), key
    assert (batch["action"] == stored["action"]).all() and (batch["observation"] == stored["observation"]).all()
    # the row replayed from the state the agent was really in is the stored row itself (the one env's data
    # came through the stack's Python path, whose float64 reward agrees with the tensors to float32 rounding)
    real = batch["rm_state"] == stored["rm_state"]
    terminal = torch.tensor([rm.state_index(s) for s in rm.terminal_states], dtype=torch.int64)
    # a stored terminal start has no twin
    assert real.sum() == 120 - int(torch.isin(stored["rm_state"], terminal).sum())
    for key in STEPPED:
        torch.testing.assert_close(batch["next", key][real], stored["next", key][real], msg=key)


def test_batched_env_data_and_the_reachable_states_option():
    rm, props, table = machine_and_table(5, "keep")
    data = collect(rm, props, table, 40, 5, batch_size=(3,))  # [3, 40]
    rb = CounterfactualReplayBuffer(rm, table, states="reachable", storage=LazyTensorStorage(120), batch_size=16)
    rb.extend(data.reshape(-1))
    batch = rb.sample()
    assert batch.batch_size == (16 * len(counterfactual_states(rm, "reachable")),)
    assert set(batch["rm_state"].tolist()) <= set(counterfactual_states(rm, "reachable"))
    terminal = {rm.state_index(s) for s in rm.terminal_states}
    assert not terminal & set(batch["rm_state"].tolist())  # terminal states are never a starting point


def test_terminal_states_are_excluded_and_bad_states_refused():
    rm = RewardMachine.from_text(
        "0\n[2, 3]\n(0, 1, 'a', ConstantRewardFunction(0))\n(1, 2, 'b', ConstantRewardFunction(1))\n"
        "(1, 3, 'c', ConstantRewardFunction(-1))\n(4, 1, 'a', ConstantRewardFunction(0))"
    )
    assert counterfactual_states(rm) == [0, 1, 4] and counterfactual_states(rm, "reachable") == [0, 1]
    with pytest.raises(
        NRTError, match=r"non-terminal state indices of the machine \(0\.\.4, terminal: \[2, 3\]\), got \[0, 2\]"
    ):
        CounterfactualReplayBuffer(rm, states=[0, 2], storage=LazyTensorStorage(4))
    with pytest.raises(NRTError, match="'non_terminal' or 'reachable', got 'all'"):
        CounterfactualReplayBuffer(rm, states="all", storage=LazyTensorStorage(4))


def test_missing_stored_entries_are_named():
    rm, props, table = machine_and_table(2, "keep")
    data = collect(rm, props, table, 10, 2)
    rb = CounterfactualReplayBuffer(rm, table, storage=LazyTensorStorage(10), batch_size=4)
    rb.extend(data.exclude(("next", "env_terminated")))
    with pytest.raises(MissingEntryError, match=r"needs the entry 'env_terminated'.*write_env_terminated=True"):
        rb.sample()


def _prioritised_available() -> bool:
    try:
        PrioritizedSampler(2, alpha=0.7, beta=0.5)
    except RuntimeError:  # TorchRL's C++ sum tree is not built for this torch
        return False
    return True


class WeightedSampler(RandomSampler):
    """Uniform draws reported with a weight per stored row (as a prioritised sampler reports them);
    records the priority updates. Stands in where TorchRL's C++ sum tree is not built for this torch."""

    def __init__(self) -> None:
        super().__init__()
        self.updates: list[tuple[torch.Tensor, torch.Tensor]] = []

    def sample(self, storage, batch_size):
        index, info = super().sample(storage, batch_size)
        return index, {**info, "priority_weight": 1.0 / (1.0 + index.to(torch.float32))}

    def update_priority(self, index, priority, *, storage=None):
        self.updates.append((torch.as_tensor(index).clone(), torch.as_tensor(priority).clone()))


def test_weights_and_indices_stay_with_their_rows_and_priorities_take_the_largest():
    rm, props, table = machine_and_table(4, "keep")
    data = collect(rm, props, table, 50, 4)
    sampler = WeightedSampler()
    rb = CounterfactualReplayBuffer(rm, table, storage=LazyTensorStorage(50), sampler=sampler, batch_size=8)
    rb.extend(data)
    batch = rb.sample()
    k = rb.num_counterfactuals
    index = batch["index"].reshape(8, k)
    assert (index == index[:, :1]).all()  # each stored row's index repeated over its K rows
    weight = batch["priority_weight"].reshape(8, k)
    assert (weight == 1.0 / (1.0 + index.to(torch.float32))).all()  # and its weight
    errors = torch.rand(8 * k, generator=torch.Generator().manual_seed(0))
    rb.update_tensordict_priority(batch.set("td_error", errors))
    (updated, priority), = sampler.updates
    expected: dict[int, float] = {}
    for i, e in zip(index[:, 0].tolist(), errors.reshape(8, k).amax(-1).tolist(), strict=True):
        expected[i] = max(expected.get(i, 0.0), e)  # a row drawn twice keeps its largest
    assert dict(zip(updated.tolist(), priority.tolist(), strict=True)) == pytest.approx(expected)


@pytest.mark.skipif(not _prioritised_available(), reason="TorchRL's C++ sum tree is not built for this torch")
def test_with_torchrl_prioritised_sampler():
    rm, props, table = machine_and_table(4, "keep")
    data = collect(rm, props, table, 50, 4)
    rb = CounterfactualReplayBuffer(
        rm, table, storage=LazyTensorStorage(50), sampler=PrioritizedSampler(50, alpha=0.7, beta=0.5), batch_size=8
    )
    rb.extend(data)
    batch = rb.sample()
    index = batch["index"].reshape(8, rb.num_counterfactuals)
    assert (index == index[:, :1]).all()
    weight = batch["priority_weight"].reshape(8, rb.num_counterfactuals)
    assert (weight == weight[:, :1]).all()
    rb.update_tensordict_priority(batch.set("td_error", torch.rand(batch.numel())))


def test_stack_declares_the_env_terminated_entry():
    rm, props, table = machine_and_table(1, "keep")
    gen = torch.Generator().manual_seed(0)
    env = TransformedEnv(
        ScriptedLabelEnv(torch.rand(30, len(props), generator=gen) < 0.3, torch.rand(30, generator=gen) < 0.1),
        RewardMachineStack(rm, scripted_conditions(props), table, write_labels=True, write_env_terminated=True),
    )
    check_env_specs(env, break_when_any_done="both")
    data = env.rollout(30, break_when_any_done=False)
    machine_ended = data["next", "terminated"] & ~data["next", "env_terminated"]
    terminal = torch.tensor([rm.state_index(s) for s in rm.terminal_states])
    assert (machine_ended.squeeze(-1) <= torch.isin(data["next", "rm_state"], terminal)).all()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_counterfactuals_on_cuda():
    rm, props, table = machine_and_table(3, "keep")
    data = collect(rm, props, table, 30, 3).to("cuda")
    rb = CounterfactualReplayBuffer(rm, table, storage=LazyTensorStorage(30, device="cuda"), batch_size=30)
    rb.extend(data)
    batch = rb.sample()
    assert batch["next", "rm_state"].device.type == "cuda"
    cpu = CounterfactualReplayBuffer(rm, table, storage=LazyTensorStorage(30), batch_size=30)
    torch.testing.assert_close(
        rb.counterfactuals(data)["next", "shaped_reward"].cpu(),
        cpu.counterfactuals(data.cpu())["next", "shaped_reward"],
    )
