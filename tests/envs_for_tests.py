"""Env factories used by the transform tests (module level, so spawned workers can pickle them)."""

from __future__ import annotations

import functools
import warnings

import torch
from torchrl.data import Unbounded
from torchrl.envs import Compose, GymEnv, StepCounter, TransformedEnv
from torchrl.envs.libs.gym import default_info_dict_reader
from torchrl.testing.mocking_classes import CountingEnv

from torchrl_nrt import RewardMachine
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.testing import ScriptedLabelEnv, scripted_conditions
from torchrl_nrt.transforms import (
    LabelingTransform,
    RewardMachineReward,
    RewardMachineStack,
    RewardMachineStateObservation,
    RewardMachineTransform,
)

COUNT_RM = "0\n[2]\n(0, 1, 'two', ConstantRewardFunction(0))\n(1, 2, 'four', ConstantRewardFunction(10))\n"
CHEETAH_CONDITIONS = {
    p: {"key": "x_position", "op": ">", "value": v} for p, v in zip("cefga", [2, 4, 6, 8, 10], strict=True)
}


def count_rm() -> RewardMachine:
    return RewardMachine.from_text(COUNT_RM)


def count_conditions() -> dict:
    return {
        "two": {"key": "observation", "index": 0, "op": ">=", "value": 2},
        "four": {"key": "observation", "index": 0, "op": ">=", "value": 4},
    }


def rm_stack(rm: RewardMachine, conditions: dict, depth: int = 4, table: RewardTable | None = None) -> Compose:
    """The first ``depth`` transforms of labeler, RM state, RM reward, one-hot."""
    table = table if table is not None else RewardTable.potential_shaping(rm, torch.linspace(1, 2, len(rm.states)), 0.9)
    parts = [
        LabelingTransform(rm, conditions),
        RewardMachineTransform(rm),
        RewardMachineReward(table),
        RewardMachineStateObservation(rm),
    ]
    return Compose(*parts[:depth])


def counting_env(max_steps: int = 6) -> CountingEnv:
    return CountingEnv(max_steps=max_steps)


def counting_env_with_stack(max_steps: int = 6, depth: int = 4) -> TransformedEnv:
    return TransformedEnv(CountingEnv(max_steps=max_steps), rm_stack(count_rm(), count_conditions(), depth))


def cheetah_base() -> GymEnv:
    env = GymEnv("HalfCheetah-v5")
    env.set_info_dict_reader(
        default_info_dict_reader(
            ["x_position", "reward_ctrl"], spec=[Unbounded((), dtype=torch.float64), Unbounded((), dtype=torch.float32)]
        )
    )
    return env


def cheetah_rm() -> RewardMachine:
    from pathlib import Path

    return RewardMachine.from_file(Path(__file__).parent / "data" / "halfcheetah_a3.rm")


def cheetah_with_stack(depth: int = 4) -> TransformedEnv:
    rm = cheetah_rm()
    return TransformedEnv(
        cheetah_base(), Compose(StepCounter(50), *rm_stack(rm, CHEETAH_CONDITIONS, depth, RewardTable.from_machine(rm)))
    )


def scripted_column(labels: torch.Tensor, terminated: torch.Tensor, rm_text: str, column: int) -> TransformedEnv:
    """One unbatched scripted env (column ``column`` of the streams) with the RM stack inside."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # random machines overlap; the earlier edge wins, as in the reference
        rm = RewardMachine.from_text(rm_text)
    env = ScriptedLabelEnv(labels[:, column], terminated[:, column])
    return TransformedEnv(env, rm_stack(rm, scripted_conditions(rm.propositions), 2))


def scripted_column_factory(labels, terminated, rm_text, column):
    return functools.partial(scripted_column, labels, terminated, rm_text, column)


def scripted_base_column(labels: torch.Tensor, terminated: torch.Tensor, column: int) -> ScriptedLabelEnv:
    return ScriptedLabelEnv(labels[:, column], terminated[:, column])


def fused_stack(rm: RewardMachine, conditions: dict, table: RewardTable | None = None, **kwargs) -> RewardMachineStack:
    """The four stages of :func:`rm_stack` as one :class:`RewardMachineStack` (same default table, one-hot on)."""
    table = table if table is not None else RewardTable.potential_shaping(rm, torch.linspace(1, 2, len(rm.states)), 0.9)
    return RewardMachineStack(rm, conditions, table, **{"one_hot": True, **kwargs})


def counting_env_with_fused_stack(max_steps: int = 6) -> TransformedEnv:
    return TransformedEnv(CountingEnv(max_steps=max_steps), fused_stack(count_rm(), count_conditions()))


def cheetah_with_fused_stack() -> TransformedEnv:
    rm = cheetah_rm()
    return TransformedEnv(
        cheetah_base(), Compose(StepCounter(50), fused_stack(rm, CHEETAH_CONDITIONS, RewardTable.from_machine(rm)))
    )
