from __future__ import annotations

import functools
import random
import warnings

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import Compose, ParallelEnv, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.testing.mocking_classes import CountingBatchedEnv, CountingEnv

from torchrl_nrt import RewardMachine
from torchrl_nrt.errors import LabelError, MissingEntryError, NRTError, RewardTableError, UnknownPropositionError
from torchrl_nrt.rm.reference import ReferenceStepper
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.testing import ScriptedLabelEnv, scripted_conditions
from torchrl_nrt.transforms import (
    LabelingTransform,
    RewardMachineReward,
    RewardMachineTransform,
)

from . import envs_for_tests as E
from .strategies import random_machine

DEPTHS = [1, 2, 3, 4]  # labeler; + RM state; + RM reward; + one-hot


def count_up(env):
    return lambda td: td.set("action", env.full_action_spec["action"].one(td.shape))


# ---------------------------------------------------------------- specs, single envs
@pytest.mark.parametrize("depth", DEPTHS)
def test_specs_on_mock_env(depth):
    check_env_specs(E.counting_env_with_stack(depth=depth), break_when_any_done="both")


@pytest.mark.parametrize("depth", DEPTHS)
def test_specs_on_mock_batched_env(depth):
    env = TransformedEnv(
        CountingBatchedEnv(max_steps=torch.tensor([3, 5, 7]), batch_size=[3]),
        E.rm_stack(E.count_rm(), E.count_conditions(), depth),
    )
    check_env_specs(env, break_when_any_done="both")


@pytest.mark.parametrize("depth", DEPTHS)
def test_specs_on_real_gym_env(depth):
    check_env_specs(E.cheetah_with_stack(depth), break_when_any_done="both")


# ---------------------------------------------------------------- specs, batched envs
@pytest.mark.parametrize("cls", [SerialEnv, ParallelEnv])
def test_specs_inside_and_outside_batched_workers_mock(cls):
    inner = cls(2, functools.partial(E.counting_env_with_stack, 5))
    outer = TransformedEnv(cls(2, functools.partial(E.counting_env, 5)), E.rm_stack(E.count_rm(), E.count_conditions()))
    try:
        check_env_specs(inner, break_when_any_done="both")
        check_env_specs(outer, break_when_any_done="both")
    finally:
        inner.close()
        outer.close()


@pytest.mark.parametrize("cls", [SerialEnv, ParallelEnv])
def test_specs_inside_and_outside_batched_workers_gym(cls):
    rm = E.cheetah_rm()
    inner = cls(2, E.cheetah_with_stack)
    outer = TransformedEnv(
        cls(2, E.cheetah_base),
        Compose(StepCounter(50), *E.rm_stack(rm, E.CHEETAH_CONDITIONS, 4, RewardTable.from_machine(rm))),
    )
    try:
        check_env_specs(inner, break_when_any_done="both")
        check_env_specs(outer, break_when_any_done="both")
        data = outer.rollout(20, break_when_any_done=False)
        assert data["next", "rm_state"].shape == (2, 20)
        ctrl = data["next", "reward_ctrl"]
        assert torch.allclose(data["next", "shaped_reward"].squeeze(-1), data["next", "reward"].squeeze(-1) + ctrl)
    finally:
        inner.close()
        outer.close()


# ---------------------------------------------------------------- traces against the reference
def reference_states(rm, labels, scheduled):
    """Per env: RM state after every step, resetting on RM terminals and on scheduled terminations."""
    ref = ReferenceStepper(rm)
    terminal = {rm.state_index(s) for s in rm.terminal_states}
    steps, batch, _ = labels.shape
    out = torch.empty(steps, batch, dtype=torch.int64)
    for b in range(batch):
        u = rm.initial_index
        for t in range(steps):
            props = frozenset(p for p, on in zip(rm.propositions, labels[t, b].tolist(), strict=True) if on)
            u, _ = ref.step(u, props)
            out[t, b] = u
            if u in terminal or scheduled[t, b]:
                u = rm.initial_index
    return out


def random_streams(seed, steps, batch, num_props, p_end=0.04):
    gen = torch.Generator().manual_seed(seed)
    labels = torch.rand(steps, batch, num_props, generator=gen) < 0.3
    scheduled = torch.rand(steps, batch, generator=gen) < p_end
    return labels, scheduled


@pytest.mark.parametrize("seed", range(8))
def test_state_traces_match_reference_with_partial_resets(seed):
    rng = random.Random(seed)
    props = ["a", "b", "c", "d"][: rng.randint(1, 4)]
    rm = random_machine(rng, rng.randint(2, 6), props, rng.randint(2, 10))
    steps, batch = 250, 16
    labels, scheduled = random_streams(seed, steps, batch, len(props))
    env = TransformedEnv(
        ScriptedLabelEnv(labels, scheduled, batch_size=[batch]),
        Compose(LabelingTransform(rm, scripted_conditions(props)), RewardMachineTransform(rm)),
    )
    data = env.rollout(steps, break_when_any_done=False)
    got = data["next", "rm_state"].transpose(0, 1)
    assert torch.equal(got, reference_states(rm, labels, scheduled))
    done = data["next", "done"].squeeze(-1).transpose(0, 1)
    terminal = torch.tensor([s in rm.terminal_states for s in rm.states])
    assert torch.equal(done, scheduled | terminal[got])
    assert int(done.sum()) > 20  # many episodes, so partial resets really happened


def test_state_traces_match_reference_inside_serial_workers():
    rng = random.Random(11)
    rm = random_machine(rng, 5, ["a", "b", "c"], 9)
    steps, batch = 200, 4
    labels, scheduled = random_streams(11, steps, batch, 3)
    text = rm.to_text()
    env = SerialEnv(batch, [E.scripted_column_factory(labels, scheduled, text, b) for b in range(batch)])
    data = env.rollout(steps, break_when_any_done=False)
    env.close()
    assert torch.equal(data["next", "rm_state"].transpose(0, 1), reference_states(rm, labels, scheduled))


def test_transforms_run_in_a_collector():
    env = E.counting_env_with_stack(max_steps=7)
    collector = Collector(env, None, frames_per_batch=30, total_frames=60, auto_register_policy_transforms=False)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    batch = batches[0]
    for key in (("next", "rm_state"), ("next", "rm_labels"), ("next", "shaped_reward"), ("next", "rm_state_onehot")):
        assert key in batch.keys(include_nested=True)
    onehot = batch["next", "rm_state_onehot"]
    assert torch.equal(onehot.argmax(-1), batch["next", "rm_state"])


# ---------------------------------------------------------------- rewards
def episodes(data):
    """Split a [T] rollout into episodes (lists of step indices) at done flags."""
    done = data["next", "done"].squeeze(-1).tolist()
    out, current = [], []
    for t, d in enumerate(done):
        current.append(t)
        if d:
            out.append(current)
            current = []
    return out


@pytest.mark.parametrize("seed", range(4))
def test_shaping_telescopes_over_episodes(seed):
    rng = random.Random(seed)
    props = ["a", "b", "c"]
    rm = random_machine(rng, 5, props, 8)
    gamma = 0.9
    potentials = torch.rand(len(rm.states), generator=torch.Generator().manual_seed(seed)) * 10 - 5
    table = RewardTable.potential_shaping(rm, potentials, gamma)
    labels, scheduled = random_streams(seed, 400, 1, 3, p_end=0.03)
    env = TransformedEnv(
        ScriptedLabelEnv(labels[:, 0], scheduled[:, 0]),
        Compose(
            StepCounter(max_steps=25),
            LabelingTransform(rm, scripted_conditions(props)),
            RewardMachineTransform(rm),
            RewardMachineReward(table, add_env_reward=False),
        ),
    )
    data = env.rollout(400, break_when_any_done=False)
    checked = {"terminated": 0, "truncated": 0}
    for steps in episodes(data):
        shaped = data["next", "shaped_reward"].squeeze(-1)[steps].double()
        discounts = gamma ** torch.arange(len(steps), dtype=torch.float64)
        total = (discounts * shaped).sum()
        last = steps[-1]
        u0 = data["rm_state"][steps[0]]
        u_T = data["next", "rm_state"][last]
        terminated = bool(data["next", "terminated"][last])
        end = 0.0 if terminated else gamma ** len(steps) * potentials[u_T].double()
        assert torch.isclose(total, end - potentials[u0].double(), atol=1e-4)
        checked["terminated" if terminated else "truncated"] += 1
    assert checked["terminated"] > 0 and checked["truncated"] > 0


def test_reward_written_in_place_or_alone():
    rm = E.count_rm()
    base = E.rm_stack(rm, E.count_conditions(), 2)
    table = RewardTable.from_machine(rm)
    env = TransformedEnv(CountingEnv(max_steps=10), Compose(*base, RewardMachineReward(table, out_key="reward")))
    check_env_specs(env, break_when_any_done="both")
    data = env.rollout(10, count_up(env))
    # CountingEnv pays 0; the machine adds 10 on reaching state 2
    assert data["next", "reward"].squeeze(-1).tolist() == [0.0, 0.0, 0.0, 10.0]
    assert "shaped_reward" not in data["next"].keys()


def test_terminal_rm_state_sets_terminated_not_truncated():
    env = E.counting_env_with_stack(max_steps=10, depth=2)
    data = env.rollout(10, count_up(env))
    assert data["next", "terminated"].squeeze(-1).tolist() == [False, False, False, True]
    assert "truncated" not in data["next"].keys()  # CountingEnv has none, and the RM writes none


def test_step_on_reset_takes_the_reset_transition():
    rm = RewardMachine.from_text("0\n[]\n(0, 1, '!a', ConstantRewardFunction(0))\n")
    env = TransformedEnv(
        ScriptedLabelEnv(torch.ones(5, 1, dtype=torch.bool)),
        Compose(
            LabelingTransform(rm, scripted_conditions(rm.propositions)), RewardMachineTransform(rm, step_on_reset=True)
        ),
    )
    assert env.reset()["rm_state"].item() == 1  # reset labels hold nothing, so '!a' fires


def test_explicit_reset_keeps_non_reset_envs():
    rm = RewardMachine.from_text("0\n[]\n(0, 1, 'a', ConstantRewardFunction(0))\n")
    env = TransformedEnv(
        ScriptedLabelEnv(torch.ones(5, 2, 1, dtype=torch.bool), batch_size=[2]),
        Compose(LabelingTransform(rm, scripted_conditions(rm.propositions)), RewardMachineTransform(rm)),
    )
    td = env.reset()
    td = env.step(env.rand_action(td))["next"].clone()
    assert td["rm_state"].tolist() == [1, 1]
    td["_reset"] = torch.tensor([[True], [False]])
    out = env.reset(td)
    assert out["rm_state"].tolist() == [0, 1]


# ---------------------------------------------------------------- errors
def test_labeler_errors_are_typed_and_pinned():
    rm = E.count_rm()
    with pytest.raises(
        UnknownPropositionError,
        match=r"condition\(s\) for unknown proposition\(s\) \['six'\]; propositions: \['four', 'two'\]",
    ):
        LabelingTransform(rm, {**E.count_conditions(), "six": {"key": "observation", "op": ">", "value": 6}})
    with pytest.raises(UnknownPropositionError, match=r"no condition for proposition\(s\) \['two'\]"):
        LabelingTransform(rm, {"four": E.count_conditions()["four"]})
    with pytest.raises(NRTError, match=r"proposition 'two': unknown comparison '=>' for key 'observation'"):
        LabelingTransform(rm, {**E.count_conditions(), "two": {"key": "observation", "op": "=>", "value": 2}})
    with pytest.raises(NRTError, match=r"proposition 'two': unknown field\(s\) \['threshold'\]"):
        LabelingTransform(rm, {**E.count_conditions(), "two": {"key": "observation", "op": ">", "threshold": 2}})
    bad_key = LabelingTransform(rm, {**E.count_conditions(), "two": {"key": "x_position", "op": ">", "value": 2}})
    with pytest.raises(
        MissingEntryError, match=r"LabelingTransform reads \['x_position'\], which the env does not provide"
    ):
        _ = TransformedEnv(CountingEnv(), bad_key).observation_spec


def test_label_function_output_is_checked():
    rm = E.count_rm()
    labeler = LabelingTransform(rm, fn=lambda td, nxt: torch.zeros(3))
    env = TransformedEnv(CountingEnv(), labeler)
    with pytest.raises(LabelError, match=r"must return a bool tensor of shape \(2,\), got \(torch\.float32, \(3,\)\)"):
        env.reset()


def test_label_function_sees_action_and_next_observation():
    rm = E.count_rm()

    def fn(td, nxt):
        obs = nxt["observation"][..., 0]
        acted = td["action"].any(-1) if td is not None else torch.zeros_like(obs, dtype=torch.bool)
        return torch.stack([obs >= 4, acted & (obs >= 2)], dim=-1)

    env = TransformedEnv(
        CountingEnv(max_steps=10),
        Compose(LabelingTransform(rm, fn=fn, in_keys=["observation", "action"]), RewardMachineTransform(rm)),
    )
    check_env_specs(env, break_when_any_done="both")
    assert env.rollout(10, count_up(env))["next", "rm_state"].tolist() == [0, 1, 1, 2]


def test_missing_reward_term_is_reported():
    rm = E.cheetah_rm()
    env = TransformedEnv(CountingEnv(), Compose(
        LabelingTransform(rm, {p: {"key": "observation", "index": 0, "op": ">", "value": 1} for p in rm.propositions}),
        RewardMachineTransform(rm),
        RewardMachineReward(RewardTable.from_machine(rm)),
    ))
    with pytest.raises(
        MissingEntryError, match=r"the table uses the env's reward term 'reward_ctrl', which the env does not provide"
    ):
        _ = env.observation_spec


def test_reward_table_must_fit_the_machine():
    rm = E.count_rm()
    other = E.cheetah_rm()
    env = TransformedEnv(
        CountingEnv(),
        Compose(*E.rm_stack(rm, E.count_conditions(), 2), RewardMachineReward(RewardTable.from_machine(other))),
    )
    with pytest.raises(
        RewardTableError,
        match="the reward table has 16 transitions and 6 states, the tracked machine 5 transitions and 3 states",
    ):
        _ = env.observation_spec


def test_rm_state_without_labeler_is_reported():
    env = TransformedEnv(CountingEnv(), RewardMachineTransform(E.count_rm()))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(
            MissingEntryError, match=r"RewardMachineTransform needs the entry 'rm_labels', which is missing"
        ):
            env.rollout(3)


def test_forward_of_state_tracking_is_refused():
    with pytest.raises(NotImplementedError, match="only runs inside a TransformedEnv"):
        RewardMachineTransform(E.count_rm())(None)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_stack_runs_on_cuda():
    env = TransformedEnv(CountingEnv(max_steps=10).to("cuda"), E.rm_stack(E.count_rm(), E.count_conditions()))
    check_env_specs(env, break_when_any_done="both")
    data = env.rollout(10, count_up(env))
    assert data["next", "rm_state"].device.type == "cuda"
    assert data["next", "rm_state"].tolist() == [0, 1, 1, 2]


def test_integer_entries_compare_with_fractional_thresholds_exactly():
    """An int64 entry against 2.5 (and past float32's exact range): compared in float64, grouped or not."""
    from tensordict import TensorDict

    from torchrl_nrt.transforms.conditions import condition_from_dict

    conditions = {"low": {"key": "n", "op": "<", "value": 2.5}, "big": {"key": "n", "op": ">", "value": 16777216}}
    td = TensorDict({"n": torch.tensor([2, 3, 16777217])}, [3])
    labels = LabelingTransform(["low", "big"], conditions).label(None, td)
    assert labels.tolist() == [[True, False], [False, False], [False, True]]
    for i, p in enumerate(["low", "big"]):
        assert condition_from_dict(conditions[p]).evaluate(td).tolist() == labels[:, i].tolist()
