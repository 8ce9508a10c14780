"""A sparse goal reward: pay once on passing a goal position, and end the episode there.

The paper's sparse MuJoCo tasks (section 5.2, A.4.3) keep the robots' dynamics and replace the
dense reward with ``goal_reward`` on reaching the goal x position (optionally plus the control
penalty every step). The dense reward is kept under ``dense_key`` for plotting.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> t = SparseGoalReward(goal=10.0, control_key=None)
    >>> nxt = TensorDict({"x_position": torch.tensor([9.0, 10.5], dtype=torch.float64),
    ...                   "reward": torch.ones(2, 1), "terminated": torch.zeros(2, 1, dtype=torch.bool),
    ...                   "done": torch.zeros(2, 1, dtype=torch.bool)}, batch_size=[2])
    >>> out = t._step(None, nxt)
    >>> (out["reward"].squeeze(-1).tolist(), out["terminated"].squeeze(-1).tolist(),
    ...  out["dense_reward"].squeeze(-1).tolist())
    ([0.0, 1000.0], [False, True], [1.0, 1.0])
"""

from __future__ import annotations

import math

from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from torchrl_nrt.errors import NRTError, require_entry

__all__ = ["SparseGoalReward"]


class SparseGoalReward(Transform):
    """Replaces the reward with ``goal_reward`` when ``position > goal`` (+ the control term), ending the episode.

    Args:
        goal: the goal position.

    Keyword Args:
        goal_reward: paid on the step that passes the goal.
        position_key: the position entry (e.g. ``x_position`` read from the info dict).
        control_key: the control-penalty entry added every step; ``None`` for no penalty.
        dense_key: where the original reward is kept (``None``: dropped).
        reward_key, terminated_key, done_key: the env's entries.
    """

    def __init__(
        self,
        goal: float,
        *,
        goal_reward: float = 1000.0,
        position_key: NestedKey = "x_position",
        control_key: NestedKey | None = "reward_ctrl",
        dense_key: NestedKey | None = "dense_reward",
        reward_key: NestedKey = "reward",
        terminated_key: NestedKey = "terminated",
        done_key: NestedKey = "done",
    ) -> None:
        if not math.isfinite(goal) or not math.isfinite(goal_reward):
            raise NRTError(f"goal and goal_reward must be finite, got {goal!r} and {goal_reward!r}")
        in_keys = [position_key, reward_key] + ([control_key] if control_key is not None else [])
        super().__init__(in_keys=in_keys, out_keys=[reward_key] + ([dense_key] if dense_key is not None else []))
        self.goal = float(goal)
        self.goal_reward = float(goal_reward)
        self.position_key = position_key
        self.control_key = control_key
        self.dense_key = dense_key
        self.reward_key = reward_key
        self.terminated_key = terminated_key
        self.done_key = done_key

    def _step(self, tensordict: TensorDictBase | None, next_tensordict: TensorDictBase) -> TensorDictBase:
        name = type(self).__name__
        reward = require_entry(next_tensordict, self.reward_key, name)
        reached = require_entry(next_tensordict, self.position_key, name).reshape(reward.shape) > self.goal
        sparse = reached.to(reward.dtype) * self.goal_reward
        if self.control_key is not None:
            sparse = sparse + (
                require_entry(next_tensordict, self.control_key, name).reshape(reward.shape).to(reward.dtype)
            )
        if self.dense_key is not None:
            next_tensordict.set(self.dense_key, reward)
        next_tensordict.set(self.reward_key, sparse)
        for key in (self.terminated_key, self.done_key):
            flag = require_entry(next_tensordict, key, name)
            next_tensordict.set(key, flag | reached.reshape(flag.shape))
        return next_tensordict

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        """Declares the kept dense reward."""
        if self.dense_key is not None:
            src = reward_spec[self.reward_key]
            reward_spec[self.dense_key] = Unbounded(shape=src.shape, dtype=src.dtype, device=src.device)
        return reward_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Not available: the sparse reward is computed inside the env's step.

        Raises:
            NotImplementedError: always.
        """
        raise NotImplementedError(f"{type(self).__name__} only runs inside a TransformedEnv")

    def extra_repr(self) -> str:
        """The goal, its reward and the control key, for the module's repr."""
        return f"goal={self.goal}, goal_reward={self.goal_reward}, control_key={self.control_key!r}"


