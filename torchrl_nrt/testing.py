"""Test helpers: an env whose label stream and terminations are scripted.

:class:`ScriptedLabelEnv` is a real TorchRL ``EnvBase``: at its ``t``-th step (counted over the env's
life, across resets) it emits ``observation = labels[t]`` as floats and ends the episodes that
``terminated[t]`` marks. Reset observations hold no proposition. A
:class:`~torchrl_nrt.transforms.LabelingTransform` with :func:`scripted_conditions` reads the labels
back, so RM traces can be compared with a reference stepper label for label.

Examples:
    >>> import torch
    >>> labels = torch.tensor([[[True, False]], [[False, True]]])  # [T=2, batch=1, P=2]
    >>> env = ScriptedLabelEnv(labels, batch_size=[1])
    >>> env.rollout(2)["next", "observation"].squeeze(0).tolist()
    [[1.0, 0.0], [0.0, 1.0]]
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

__all__ = ["ScriptedLabelEnv", "scripted_conditions"]


class ScriptedLabelEnv(EnvBase):
    """An env that replays a label stream and a termination schedule.

    Args:
        labels: bool ``[T, *batch_size, P]``; step ``t`` emits ``labels[t]`` (cycling past ``T``).
        terminated: bool ``[T, *batch_size]``; step ``t`` terminates where ``terminated[t]`` (default never).

    Keyword Args:
        batch_size: the env batch size.
        reward_ctrl: also emit a ``reward_ctrl`` entry equal to ``-0.1 * (t + 1)``.
    """

    def __init__(
        self,
        labels: torch.Tensor,
        terminated: torch.Tensor | None = None,
        *,
        batch_size: Sequence[int] = (),
        reward_ctrl: bool = False,
    ) -> None:
        super().__init__(batch_size=torch.Size(batch_size))
        self.labels = labels.to(torch.bool)
        self.scheduled = (
            terminated.to(torch.bool) if terminated is not None else torch.zeros(labels.shape[:-1], dtype=torch.bool)
        )
        self.with_ctrl = reward_ctrl
        self._t = 0
        num_props = labels.shape[-1]
        obs = Composite(
            observation=Unbounded((*self.batch_size, num_props), dtype=torch.float32), shape=self.batch_size
        )
        if reward_ctrl:
            obs["reward_ctrl"] = Unbounded(self.batch_size, dtype=torch.float32)
        self.observation_spec = obs
        self.action_spec = Categorical(2, shape=self.batch_size)
        self.reward_spec = Unbounded((*self.batch_size, 1), dtype=torch.float32)
        flag = Categorical(2, (*self.batch_size, 1), dtype=torch.bool)
        self.full_done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=self.batch_size
        )

    def _obs(self, t: int) -> TensorDict:
        row = self.labels[t % len(self.labels)]
        out = TensorDict({"observation": row.to(torch.float32)}, batch_size=self.batch_size)
        if self.with_ctrl:
            out["reward_ctrl"] = torch.full(self.batch_size, -0.1 * (t + 1))
        return out

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: object) -> TensorDictBase:
        out = self._obs(self._t)
        out["observation"] = torch.zeros_like(out["observation"])  # no proposition holds at reset
        zeros = torch.zeros((*self.batch_size, 1), dtype=torch.bool)
        out.update({"done": zeros, "terminated": zeros.clone(), "truncated": zeros.clone()})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        t = self._t
        self._t += 1
        out = self._obs(t)
        ended = self.scheduled[t % len(self.scheduled)].reshape(*self.batch_size, 1).clone()
        out.update(
            {
                "reward": torch.zeros((*self.batch_size, 1)),
                "done": ended,
                "terminated": ended.clone(),
                "truncated": torch.zeros_like(ended),
            }
        )
        return out

    def _set_seed(self, seed: int | None) -> None:
        return None


def scripted_conditions(propositions: Sequence[str]) -> dict[str, dict[str, object]]:
    """Label conditions reading proposition ``i`` back from ``observation[..., i]``."""
    return {p: {"key": "observation", "index": i, "op": ">", "value": 0.5} for i, p in enumerate(propositions)}
