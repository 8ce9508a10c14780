"""RewardMachineStack: the four transforms fused; same results as the Compose, fewer entries."""

from __future__ import annotations

import functools
import random
import warnings

import pytest
import torch
from torchrl.envs import Compose, ParallelEnv, RewardSum, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.testing.mocking_classes import CountingBatchedEnv

from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.testing import ScriptedLabelEnv, scripted_conditions
from torchrl_nrt.transforms import RewardMachineStack

from . import envs_for_tests as E
from .strategies import random_machine

ENTRIES = ["rm_state", "rm_state_onehot", "shaped_reward", "terminated", "done"]


# ---------------------------------------------------------------- specs
def test_specs_on_mock_env():
    check_env_specs(E.counting_env_with_fused_stack(), break_when_any_done="both")


def test_specs_on_mock_batched_env():
    base = CountingBatchedEnv(max_steps=torch.tensor([3, 5, 7]), batch_size=[3])
    check_env_specs(TransformedEnv(base, E.fused_stack(E.count_rm(), E.count_conditions())), break_when_any_done="both")


def test_specs_on_real_gym_env():
    env = E.cheetah_with_fused_stack()
    check_env_specs(env, break_when_any_done="both")
    data = env.rollout(20)
    ctrl = data["next", "reward_ctrl"]
    assert torch.allclose(data["next", "shaped_reward"].squeeze(-1), data["next", "reward"].squeeze(-1) + ctrl)


@pytest.mark.parametrize("cls", [SerialEnv, ParallelEnv])
def test_specs_inside_and_outside_batched_workers(cls):
    rm = E.cheetah_rm()
    inner = cls(2, E.cheetah_with_fused_stack)
    outer = TransformedEnv(
        cls(2, E.cheetah_base),
        Compose(StepCounter(50), E.fused_stack(rm, E.CHEETAH_CONDITIONS, RewardTable.from_machine(rm))),
    )
    counting = cls(2, functools.partial(E.counting_env_with_fused_stack, 5))
    try:
        for env in (inner, outer, counting):
            check_env_specs(env, break_when_any_done="both")
        assert outer.rollout(20, break_when_any_done=False)["next", "rm_state"].shape == (2, 20)
    finally:
        for env in (inner, outer, counting):
            env.close()


def test_labels_and_transition_are_written_only_when_asked():
    rm, conditions = E.count_rm(), E.count_conditions()
    lean = TransformedEnv(E.counting_env(), E.fused_stack(rm, conditions)).rollout(5)
    assert "rm_labels" not in lean["next"].keys() and "rm_transition" not in lean["next"].keys()
    assert "rm_labels" not in lean.keys() and "rm_transition" not in lean.keys()
    full_env = TransformedEnv(E.counting_env(), E.fused_stack(rm, conditions, write_labels=True, write_transition=True))
    check_env_specs(full_env, break_when_any_done="both")
    full = full_env.rollout(5)
    assert full["next", "rm_labels"].dtype == torch.bool and full["next", "rm_transition"].dtype == torch.int64


# ---------------------------------------------------------------- equal to the four-transform Compose
def machine_and_table(seed: int, terminal_potential: str):
    rng = random.Random(seed)
    props = ["a", "b", "c", "d"][: rng.randint(1, 4)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # random machines may overlap; the earlier edge wins in both
        rm = random_machine(rng, rng.randint(2, 6), props, rng.randint(2, 10))
    potentials = torch.rand(len(rm.states), generator=torch.Generator().manual_seed(seed)) * 10 - 5
    shaped = RewardTable.potential_shaping(rm, potentials, 0.9, keep_machine_rewards=True)
    table = RewardTable(
        shaped.coefficients, torch.rand(rm.num_transitions) < 0.7, shaped.potentials, 0.9, terminal_potential
    )
    if seed % 2:  # the env's own terminations outside the machine's terminal states pay a penalty
        table = table.with_failure_penalty(rm, 2.5)
    return rm, props, table


def rollout_both(rm, props, table, labels, scheduled, batch_size, *, scalar=True, written=True):
    conditions = scripted_conditions(props)
    compose = Compose(*E.rm_stack(rm, conditions, 4, table))
    fused = RewardMachineStack(
        rm, conditions, table, one_hot=True, write_labels=written, write_transition=written, scalar_path=scalar
    )
    assert fused.uses_scalar_path is scalar  # plain comparisons on a table-mode machine: it applies when asked
    out = []
    for stack in (compose, fused):
        env = TransformedEnv(ScriptedLabelEnv(labels, scheduled, batch_size=batch_size, reward_ctrl=True), stack)
        out.append(env.rollout(labels.shape[0], break_when_any_done=False))
    return out


@pytest.mark.parametrize("written", [False, True], ids=["entries-local", "entries-written"])
@pytest.mark.parametrize("terminal_potential", ["zero", "keep"])
@pytest.mark.parametrize("seed", range(6))
def test_fused_single_env_equals_the_compose(seed, terminal_potential, written):
    rm, props, table = machine_and_table(seed, terminal_potential)
    gen = torch.Generator().manual_seed(seed)
    labels = torch.rand(300, len(props), generator=gen) < 0.3
    scheduled = torch.rand(300, generator=gen) < 0.04
    expected, got = rollout_both(rm, props, table, labels, scheduled, [], written=written)
    assert int(expected["next", "done"].sum()) > 5  # several episodes: resets happened
    for key in [*ENTRIES, "rm_labels", "rm_transition"] if written else ENTRIES:
        torch.testing.assert_close(got["next", key], expected["next", key], msg=key)
    torch.testing.assert_close(got["rm_state"], expected["rm_state"])


@pytest.mark.parametrize("seed", range(6))
def test_scalar_path_reward_is_the_tables_bit_for_bit_without_env_terms(seed):
    rm, props, table = machine_and_table(seed, "zero" if seed % 2 else "keep")
    coefficients = table.coefficients.clone()
    coefficients[:, 1:] = 0.0  # no control or forward terms: the reward is the table's constants alone
    shaping = torch.ones_like(table.shaping)  # every transition shaped: staying pays (γ - 1)·φ(u) != 0
    table = RewardTable(
        coefficients, shaping, table.potentials, table.gamma, table.terminal_potential,
        table.failure_penalty, table.terminal,
    )
    gen = torch.Generator().manual_seed(seed)
    labels = torch.rand(300, len(props), generator=gen) < 0.3
    scheduled = torch.rand(300, generator=gen) < 0.04
    (scalar,) = rollout_both(rm, props, table, labels, scheduled, [])[1:]
    (tensor,) = rollout_both(rm, props, table, labels, scheduled, [], scalar=False)[1:]
    assert torch.equal(scalar["next", "shaped_reward"], tensor["next", "shaped_reward"])
    assert int(scalar["next", "done"].sum()) > 5 and scalar["next", "shaped_reward"].abs().sum() > 0


@pytest.mark.parametrize("seed", range(6))
def test_batched_reward_from_the_tables_constants_is_the_formulas_bit_for_bit(seed):
    """Without the env's terms the batched stack reads each step's reward from the table's [T, 2] constants:
    the same numbers as RewardTable.reward (the four-transform Compose), to the bit."""
    rm, props, table = machine_and_table(seed, "zero" if seed % 2 else "keep")
    coefficients = table.coefficients.clone()
    coefficients[:, 1:] = 0.0
    table = RewardTable(
        coefficients, torch.ones_like(table.shaping), table.potentials, table.gamma, table.terminal_potential,
        table.failure_penalty, table.terminal,
    )  # fmt: skip
    assert RewardMachineStack(rm, scripted_conditions(props), table).step_rewards.shape == (rm.num_transitions, 2)
    gen = torch.Generator().manual_seed(200 + seed)
    labels = torch.rand(200, 8, len(props), generator=gen) < 0.3
    scheduled = torch.rand(200, 8, generator=gen) < 0.04
    expected, got = rollout_both(rm, props, table, labels, scheduled, [8])
    assert int(got["next", "terminated"].sum()) > 5 and got["next", "shaped_reward"].abs().sum() > 0
    assert torch.equal(got["next", "shaped_reward"], expected["next", "shaped_reward"])
    coefficients[:, 1] = 0.5  # a control term: the reward needs the env's entry, so the formula's path
    with_control = RewardTable(coefficients, table.shaping, table.potentials, table.gamma, table.terminal_potential)
    assert RewardMachineStack(rm, scripted_conditions(props), with_control).step_rewards is None


@pytest.mark.parametrize("seed", range(4))
def test_fused_batched_and_tensor_path_equal_the_compose_with_partial_resets(seed):
    rm, props, table = machine_and_table(seed, "zero" if seed % 2 else "keep")
    gen = torch.Generator().manual_seed(100 + seed)
    labels = torch.rand(200, 8, len(props), generator=gen) < 0.3
    scheduled = torch.rand(200, 8, generator=gen) < 0.04
    expected, got = rollout_both(rm, props, table, labels, scheduled, [8])
    for key in [*ENTRIES, "rm_labels", "rm_transition"]:
        torch.testing.assert_close(got["next", key], expected["next", key], msg=key)
    single = (labels[:, 0], scheduled[:, 0])
    expected, got = rollout_both(rm, props, table, *single, [], scalar=False)
    for key in ENTRIES:
        torch.testing.assert_close(got["next", key], expected["next", key], msg=key)


@pytest.mark.parametrize("scalar", [True, False], ids=["scalar-path", "tensor-path"])
def test_transforms_appended_or_inserted_into_the_stack_run_in_place(scalar):
    # TransformedEnv(env, stack) makes the stack the env's Compose: append/insert_transform add to it
    rm, props, table = machine_and_table(3, "zero")
    gen = torch.Generator().manual_seed(7)
    labels = torch.rand(120, len(props), generator=gen) < 0.3
    scheduled = torch.rand(120, generator=gen) < 0.04
    conditions = scripted_conditions(props)

    def extras():
        return (
            RewardSum(in_keys=["reward"], out_keys=["env_return"]),
            RewardSum(in_keys=["shaped_reward"], out_keys=["shaped_return"]),
        )

    first, last = extras()
    expected_env = TransformedEnv(
        ScriptedLabelEnv(labels, scheduled), Compose(first, *E.rm_stack(rm, conditions, 4, table), last)
    )
    fused = RewardMachineStack(rm, conditions, table, one_hot=True, scalar_path=scalar)
    env = TransformedEnv(ScriptedLabelEnv(labels, scheduled), fused)
    first, last = extras()
    env.append_transform(last)  # reads "shaped_reward": must run after the fused step
    env.insert_transform(0, first)
    assert env.transform is fused and len(fused) == 6
    expected, got = (e.rollout(120, break_when_any_done=False) for e in (expected_env, env))
    check_env_specs(env, break_when_any_done="both")
    assert float(got["next", "shaped_return"].abs().sum()) > 0
    for key in [*ENTRIES, "shaped_return", "env_return"]:
        torch.testing.assert_close(got["next", key], expected["next", key], msg=key)
    env.transform.pop()  # the split of added transforms is recomputed after a change
    assert "shaped_return" not in env.rollout(5)["next"].keys() and "env_return" in env.rollout(5)["next"].keys()


def test_removing_a_stage_of_the_stack_is_an_error():
    from torchrl_nrt.errors import NRTError

    env = E.counting_env_with_fused_stack()
    env.transform.pop()  # the one-hot stage
    with pytest.raises(NRTError, match=r"RewardMachineStack: its own stages \['LabelingTransform', "
                       r"'RewardMachineTransform', 'RewardMachineReward', 'RewardMachineStateObservation'\] "
                       r"must stay together and in order, got "
                       r"\['LabelingTransform', 'RewardMachineTransform', 'RewardMachineReward'\]"):
        env.rollout(3)


def test_a_table_for_another_machine_is_refused():
    from torchrl_nrt.errors import RewardTableError

    rm = E.count_rm()
    other = RewardTable.from_machine(E.cheetah_rm())
    with pytest.raises(
        RewardTableError,
        match=r"the reward table has \d+ transitions and 6 states, the machine 5 transitions and 3 states",
    ):
        RewardMachineStack(rm, E.count_conditions(), other)


def test_scalar_labels_equal_the_tensor_labeler_on_every_dtype():
    """Thresholds between two float32 values, fractional thresholds on integers, bools: same bits."""
    from tensordict import TensorDict

    from torchrl_nrt.transforms import LabelingTransform
    from torchrl_nrt.transforms._scalar import ScalarLabeler

    thr = 2.00000015  # not a float32: rounds up to 2.00000024, which is > thr in float64
    conditions = {
        "a": {"key": "f32", "op": ">", "value": thr},
        "b": {"key": "f32", "op": "<=", "value": thr},
        "c": {"key": "f64", "op": ">=", "value": thr},
        "d": {"key": "i64", "op": "<", "value": 2.5},
        "e": {"key": "i64", "op": "==", "value": 3},
        "f": {"key": "flag", "op": ">", "value": 0.5},
        "g": {"key": "vec", "index": 1, "op": "!=", "value": -1.0},
    }
    labeler = LabelingTransform(list(conditions), conditions)
    scalar = ScalarLabeler(labeler.conditions)
    f32 = torch.tensor([2.0, 2.0000002, 1.9999999, thr], dtype=torch.float32)
    for x32 in f32:
        for x64, n, flag in [(thr, 2, True), (2.0, 3, False), (2.0000002, -7, True)]:
            td = TensorDict(
                {"f32": x32, "f64": torch.tensor(x64, dtype=torch.float64), "i64": torch.tensor(n),
                 "flag": torch.tensor(flag), "vec": torch.tensor([0.0, -1.0 if flag else 4.0])},
                batch_size=[],
            )
            expected = labeler.label(None, td)
            bits = sum(1 << i for i, hit in enumerate(expected.tolist()) if hit)
            assert scalar.bits(td) == bits, (x32, x64, n, flag)


def test_scalar_labeler_reports_missing_and_misshapen_entries():
    from tensordict import TensorDict

    from torchrl_nrt.errors import LabelError, MissingEntryError
    from torchrl_nrt.transforms._scalar import ScalarLabeler
    from torchrl_nrt.transforms.conditions import condition_from_dict

    scalar = ScalarLabeler([condition_from_dict({"key": "x", "op": ">", "value": 1.0})])
    with pytest.raises(
        MissingEntryError, match=r"LabelingTransform needs the entry 'x', which is missing; present: \['y'\]"
    ):
        scalar.bits(TensorDict({"y": torch.zeros(())}, []))
    with pytest.raises(
        LabelError, match=r"entry 'x' has shape \(3,\), expected \(\) \(or give an 'index' into its last dim\)"
    ):
        scalar.bits(TensorDict({"x": torch.zeros(3)}, []))
