"""Sparse MuJoCo tasks (paper section 5.2, A.4.3): reach a goal x position, paid 1000 there.

Names: ``SparseHalfCheetah``, ``SparseHopper``, ``SparseAnt`` (gymnasium ``*-v5``) and
``SparseCheetahDMC`` (dm-control's cheetah: the same machine on another simulator). Each keeps the
robot's dynamics and its own failure terminations (Hopper and Ant end when unhealthy), replaces
the reward with 1000 on passing the goal (the episode ends there) plus, by default, the control
penalty every step, and reads ``x_position`` (and ``reward_ctrl``) into the tensordict. The
labels are the machine's checkpoints: with four (the A.3 machine), proposition ``c, e, f, g`` when
``x_position`` exceeds the 1st..4th checkpoint, ``a`` when it exceeds the goal; another count
numbers them ``c1 .. cn`` (:func:`checkpoint_machine`).

Per-robot defaults (:data:`DEFAULTS`): HalfCheetah keeps the paper's goal (10) with checkpoints 1, 3,
5, 7 (the paper's A.3 positions are 2, 4, 6, 8: ``checkpoints=(2, 4, 6, 8)``); Ant has eight, every
half metre from 0.5 to 4, and the goal at 5 (the A.3 machine: ``checkpoints=(1, 2, 3, 4)``); Hopper
0.15, 0.5, 1, 1.75 and the goal at 2.5; the DMC cheetah keeps A.3's positions. Every position is an
option. ``docs/envs.md`` gives the measurements behind these choices. SparseAnt's observation has
Ant-v5's 105 entries by default; ``contact_forces=False`` leaves out the 78 contact forces (the 27
positions and velocities; gymnasium's ``include_cfrc_ext_in_observation=False``): what the agent
sees, not the task.

``num_envs`` > 1 runs that many copies of the task in the calling process
(:class:`~torchrl_nrt.envs.gym_copies.GymCopies`: the entries of TorchRL's ``GymWrapper`` around
gymnasium's ``SyncVectorEnv`` with its auto-reset off, so TorchRL resets each finished copy on its own;
dm-control's cheetah through TorchRL's ``SerialEnv``): the env's batch size is ``[num_envs]`` and
every entry, the RM state included, gains that leading dim. ``num_workers`` > 1 runs worker
processes instead (TorchRL's ``ParallelEnv``).

Examples:
    >>> from torchrl_nrt.envs import make_env
    >>> env = make_env("SparseHalfCheetah")
    >>> sorted(k for k in env.observation_spec.keys() if isinstance(k, str))
    ['observation', 'reward_ctrl', 'rm_labels', 'rm_state', 'rm_transition', 'x_position']
    >>> env.close()
    >>> batched = make_env("SparseAnt", num_envs=2)
    >>> batched.batch_size, batched.rollout(3)["next", "rm_state"].shape
    (torch.Size([2]), torch.Size([2, 3]))
    >>> batched.close()
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torchrl.data import Unbounded
from torchrl.envs import CatTensors, EnvBase, GymEnv, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.libs.dm_control import DMControlEnv
from torchrl.envs.libs.gym import default_info_dict_reader

from torchrl_nrt.envs.gym_copies import GymCopies
from torchrl_nrt.envs.registry import Built, EnvSpec
from torchrl_nrt.envs.sparse_goal import SparseGoalReward
from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.machine import RewardMachine

__all__ = [
    "CHECKPOINT_PROPOSITIONS",
    "DEFAULTS",
    "SPECS",
    "checkpoint_conditions",
    "checkpoint_machine",
    "checkpoint_propositions",
]

#: the A.3 machine's propositions for the 1st..4th checkpoint and the goal
CHECKPOINT_PROPOSITIONS = ("c", "e", "f", "g", "a")

#: name -> (simulator id, default checkpoints, default goal)
DEFAULTS: dict[str, tuple[str, tuple[float, ...], float]] = {
    "SparseHalfCheetah": ("HalfCheetah-v5", (1.0, 3.0, 5.0, 7.0), 10.0),  # A.3: (2, 4, 6, 8); see above
    "SparseHopper": ("Hopper-v5", (0.15, 0.5, 1.0, 1.75), 2.5),
    "SparseAnt": ("Ant-v5", (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0), 5.0),  # A.3's chain: (1, 2, 3, 4)
    "SparseCheetahDMC": ("cheetah", (2.0, 4.0, 6.0, 8.0), 10.0),
}


def checkpoint_propositions(n: int) -> tuple[str, ...]:
    """The propositions of an ``n``-checkpoint machine, checkpoints first and the goal ``a`` last.

    Four checkpoints keep the A.3 machine's names (``c, e, f, g``); any other count numbers them
    ``c1 .. cn``.

    Examples:
        >>> checkpoint_propositions(4), checkpoint_propositions(2)
        (('c', 'e', 'f', 'g', 'a'), ('c1', 'c2', 'a'))
    """
    if n < 1:
        raise NRTError(f"a sparse MuJoCo machine needs at least one checkpoint, got {n!r}")
    return CHECKPOINT_PROPOSITIONS if n == 4 else (*(f"c{i}" for i in range(1, n + 1)), "a")


def checkpoint_conditions(checkpoints: Sequence[float], goal: float) -> dict[str, dict[str, Any]]:
    """Label conditions of the checkpoint machine: ``x_position`` past each checkpoint and past the goal.

    Raises:
        NRTError: unless the checkpoints (at least one) increase and all lie before the goal.
    """
    points = [float(x) for x in checkpoints]
    if not points or any(b <= a for a, b in zip(points, points[1:], strict=False)) or points[-1] >= goal:
        raise NRTError(
            "the checkpoint machine needs increasing checkpoints before the goal, "
            f"got checkpoints={tuple(checkpoints)!r}, goal={goal!r}"
        )
    names = checkpoint_propositions(len(points))
    return {p: {"key": "x_position", "op": ">", "value": x} for p, x in zip(names, [*points, goal], strict=True)}


def checkpoint_machine(
    name: str, checkpoints: Sequence[float] | None = None, goal_reward: float = 1000.0
) -> RewardMachine:
    """The machine of sparse task ``name`` with ``checkpoints`` (``None``: the task's defaults).

    A chain: state ``i`` moves to ``i + 1`` when ``x`` passes checkpoint ``i + 1`` (control cost on
    every edge), the last inner state ends in the terminal state on the goal, paying ``goal_reward``.
    The defaults give the task's shipped machine (``load_rm(name)``: the A.3 machine of four
    checkpoints, or SparseAnt's eight-checkpoint chain). The one home of the machine for the env and
    for translation.

    Examples:
        >>> rm = checkpoint_machine("SparseAnt", [0.5, 1, 1.5, 2, 2.5, 3, 3.5, 4])
        >>> len(rm.states), rm.terminal_states, rm.propositions[:2], rm.accepting_states
        (10, (9,), ('a', 'c1'), (9,))
        >>> from torchrl_nrt.envs import load_rm
        >>> checkpoint_machine("SparseAnt") == load_rm("SparseAnt") == rm
        True
        >>> checkpoint_machine("SparseHalfCheetah") == load_rm("SparseHalfCheetah")  # the A.3 machine
        True
        >>> checkpoint_machine("SparseAnt", goal_reward=1.0).edges[-1].reward
        ConstantReward(value=1.0)
    """
    names = checkpoint_propositions(len(DEFAULTS[name][1] if checkpoints is None else checkpoints))
    n = len(names) - 1
    lines = ["0  # initial state", f"[{n + 1}]  # terminal state: the goal"]
    for i, p in enumerate(names):
        reward = f"ConstantRewardFunction({float(goal_reward)!r})" if p == "a" else "RewardControl()"
        lines += [f"({i}, {i}, '!{p}', RewardControl())", f"({i}, {i + 1}, '{p}', {reward})"]
    return RewardMachine.from_text("\n".join(lines), source=f"{name} with {n} checkpoints", strict=True)


def _machine_for(
    name: str, *, checkpoints: Sequence[float] | None = None, goal_reward: float = 1000.0, **_: Any
) -> RewardMachine:
    return checkpoint_machine(name, checkpoints, goal_reward)


#: the ``info`` entries every sparse MuJoCo env writes, with their dtypes
INFO_KEYS = {"x_position": torch.float64, "reward_ctrl": torch.float32}


def _info_reader() -> default_info_dict_reader:
    return default_info_dict_reader(list(INFO_KEYS), spec=[Unbounded((), dtype=d) for d in INFO_KEYS.values()])


def _gym_env(
    env_id: str, max_steps: int, device: Any, num_envs: int = 1, make_kwargs: dict[str, Any] | None = None
) -> EnvBase:
    if num_envs == 1:
        env = GymEnv(env_id, device=device, max_episode_steps=max_steps, **(make_kwargs or {}))
        env.set_info_dict_reader(_info_reader())
        return env
    # the copies in this process; TorchRL resets each finished copy on its own
    return GymCopies(
        env_id, num_envs, max_episode_steps=max_steps, info_keys=INFO_KEYS, make_kwargs=make_kwargs, device=device
    )


class _CheetahWithPosition(DMControlEnv):
    """dm-control cheetah that reports ``x_position`` (root slide joint) and the control cost in ``info``."""

    CTRL_COST_WEIGHT = 0.1  # gymnasium HalfCheetah's weight, so both cheetahs pay alike

    def _output_transform(self, timestep_tuple: Any) -> tuple[Any, ...]:
        observation, reward, terminated, truncated, done, info = super()._output_transform(timestep_tuple)
        physics = self._env.physics
        info = {
            "x_position": np.float64(physics.named.data.qpos["rootx"][0]),
            "reward_ctrl": np.float32(-self.CTRL_COST_WEIGHT * float(np.square(physics.data.ctrl).sum())),
        }
        return observation, reward, terminated, truncated, done, info


def _dmc_env(max_steps: int, device: Any) -> EnvBase:
    # dm-control's cheetah episodes last 1000 steps of 0.01 s; the time limit is set in seconds
    env = _CheetahWithPosition("cheetah", "run", device=device, time_limit=max_steps * 0.01)
    env.set_info_dict_reader(_info_reader())
    return TransformedEnv(env, CatTensors(["position", "velocity"], "observation", del_keys=False))


def _base(name: str, max_steps: int, device: Any, num_envs: int, make_kwargs: dict[str, Any]) -> EnvBase:
    if name == "SparseCheetahDMC":
        if num_envs == 1:
            return _dmc_env(max_steps, device)
        return SerialEnv(num_envs, functools.partial(_dmc_env, max_steps, device))
    return _gym_env(DEFAULTS[name][0], max_steps, device, num_envs, make_kwargs)


def _build(
    name: str,
    *,
    checkpoints: Sequence[float] | None = None,
    goal: float | None = None,
    goal_reward: float = 1000.0,
    control_penalty: bool = True,
    contact_forces: bool = True,
    max_steps: int = 1000,
    num_envs: int = 1,
    num_workers: int = 1,
    seed: int | None = None,
    device: Any = None,
) -> Built:
    _, default_points, default_goal = DEFAULTS[name]
    goal = default_goal if goal is None else float(goal)
    points = default_points if checkpoints is None else checkpoints
    conditions = checkpoint_conditions(points, goal)
    if max_steps < 1 or num_envs < 1 or num_workers < 1:
        raise NRTError(
            f"max_steps, num_envs and num_workers must be positive, got {max_steps!r}, {num_envs!r} and {num_workers!r}"
        )
    if not contact_forces and name != "SparseAnt":
        raise NRTError(f"contact_forces=False applies to SparseAnt (Ant-v5's contact forces), {name!r} observes none")
    make_kwargs = {} if contact_forces else {"include_cfrc_ext_in_observation": False}  # gymnasium's Ant-v5 option
    factory = functools.partial(_base, name, max_steps, device, num_envs, make_kwargs)
    base = factory() if num_workers == 1 else ParallelEnv(num_workers, factory)
    sparse = SparseGoalReward(goal, goal_reward=goal_reward, control_key="reward_ctrl" if control_penalty else None)
    env = base if isinstance(base, TransformedEnv) else TransformedEnv(base)
    env.append_transform(sparse)
    if seed is not None:
        env.set_seed(seed)
    return Built(env=env, rm=checkpoint_machine(name, points, goal_reward), conditions=conditions)


#: the sparse MuJoCo tasks' records (registered by :mod:`torchrl_nrt.envs`), made from :data:`DEFAULTS`
SPECS = tuple(
    EnvSpec(
        name,
        functools.partial(_build, name),
        "sparse_ant.rm" if name == "SparseAnt" else "sparse_mujoco.rm",
        paired_source="NChain-F",
        simulator=simulator,
        defaults={"checkpoints": checkpoints, "goal": goal},
        machine_for=functools.partial(_machine_for, name),
    )
    for name, (simulator, checkpoints, goal) in DEFAULTS.items()
)
