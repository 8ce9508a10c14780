"""CheetahLoop: gymnasium's HalfCheetah paid by a loop machine, the task where counterfactual replay mattered most.

The half-cheetah loop task of Toro Icarte et al. (reward machines, JAIR 2022): proposition ``c``
holds when ``x_position > 2``, ``d`` when ``x_position < -2``; the machine
(``machines/cheetah_loop.rm``) pays 500 each time the robot, having passed x > 2, comes back past
x < -2, and the control cost on every other step. There is no terminal state: episodes end at the
time limit. The env's ``reward`` is the machine's own reward, computed by the project's fused RM
stack on private keys (``task_rm_state``), so a second machine (the same one, or another) can be
attached on the usual keys for the agent. Success: an episode with at least one loop (a step
paying the loop reward; :func:`loops`).

Examples:
    >>> from torchrl_nrt.envs import make_env
    >>> env = make_env("CheetahLoop", max_steps=20)
    >>> data = env.rollout(20)
    >>> data["next", "rm_state"].shape, data["next", "task_rm_state"].shape
    (torch.Size([20]), torch.Size([20]))
    >>> bool((data["next", "reward"].squeeze(-1) == data["next", "reward_ctrl"]).all())  # no loop yet
    True
    >>> env.close()
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.envs import EnvBase, TransformedEnv

from torchrl_nrt.envs.mujoco import _gym_env
from torchrl_nrt.envs.registry import Built, EnvSpec
from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.transforms import RewardMachineStack

__all__ = ["SPECS", "TASK_STATE_KEY", "loop_conditions", "loops"]

#: the entry of the machine state that defines the task reward (private to the task)
TASK_STATE_KEY = "task_rm_state"


def loop_conditions(lower: float = -2.0, upper: float = 2.0) -> dict[str, dict[str, Any]]:
    """Label conditions of the loop machine: ``c`` past ``upper``, ``d`` past ``lower``.

    Raises:
        NRTError: unless ``lower < upper``.
    """
    if not lower < upper:
        raise NRTError(f"CheetahLoop needs lower < upper, got lower={lower!r}, upper={upper!r}")
    return {"c": {"key": "x_position", "op": ">", "value": float(upper)},
            "d": {"key": "x_position", "op": "<", "value": float(lower)}}  # fmt: skip


def loops(rm_state: torch.Tensor, next_rm_state: torch.Tensor, initial: int = 0) -> torch.Tensor:
    """The loops completed on each step: 1 where the machine steps back into its ``initial`` state.

    On the loop machine that is the paying edge ``1 -> 0``; on any machine without accepting states
    it is what the recipes score as success (at least one loop in an episode).

    Examples:
        >>> loops(torch.tensor([0, 1, 1, 0]), torch.tensor([1, 1, 0, 0])).tolist()
        [0, 0, 1, 0]
    """
    return ((rm_state != initial) & (next_rm_state == initial)).long()


def _build(
    *,
    lower: float = -2.0,
    upper: float = 2.0,
    max_steps: int = 1000,
    num_envs: int = 1,
    seed: int | None = None,
    device: Any = None,
) -> Built:
    if max_steps < 1 or num_envs < 1:
        raise NRTError(f"max_steps and num_envs must be positive, got {max_steps!r} and {num_envs!r}")
    rm = _machine()
    conditions = loop_conditions(lower, upper)
    base: EnvBase = _gym_env("HalfCheetah-v5", max_steps, device, num_envs)
    task_reward = RewardMachineStack(
        rm, conditions, RewardTable.from_machine(rm),
        state_key=TASK_STATE_KEY, labels_key="task_rm_labels", transition_key="task_rm_transition",
        out_key="reward", add_env_reward=False,
    )  # fmt: skip
    env = TransformedEnv(base, task_reward)
    if seed is not None:
        env.set_seed(seed)
    return Built(env=env, rm=rm, conditions=conditions)


def _machine() -> RewardMachine:
    return SPECS[0].load_rm()


#: the env's record (registered by :mod:`torchrl_nrt.envs`)
SPECS = (
    EnvSpec("CheetahLoop", _build, "cheetah_loop.rm", exclusive=(("c", "d"),), simulator="HalfCheetah-v5"),
)
