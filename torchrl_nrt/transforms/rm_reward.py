r"""The reward-machine reward ``δ_r(u, u')`` as a TorchRL transform (Eq. 3 and 4 of the paper).

The transform applies a :class:`~torchrl_nrt.rm.reward_table.RewardTable` to each step's
``(u, u', transition, terminated)``. By default it writes ``reward + δ`` to a separate entry,
``"shaped_reward"``, leaving the env's ``reward`` as the true task return (pick the shaped entry in a
loss with ``loss.set_keys(reward="shaped_reward")``); ``out_key="reward"`` adds into ``reward``
instead, and ``add_env_reward=False`` writes ``δ`` alone (the classic "RM reward only" setting).

Place it after the :class:`~torchrl_nrt.transforms.RewardMachineTransform` (it reads the RM state
and transition) and after any transform that sets ``terminated``.

Examples:
    >>> import torch
    >>> from torchrl.envs import Compose, TransformedEnv
    >>> from torchrl.testing.mocking_classes import CountingEnv
    >>> from torchrl_nrt import RewardMachine
    >>> from torchrl_nrt.rm.reward_table import RewardTable
    >>> from torchrl_nrt.transforms import LabelingTransform, RewardMachineTransform
    >>> rm = RewardMachine.from_text("0\n[2]\n(0, 1, 'two', ConstantRewardFunction(0))\n"
    ...                              "(1, 2, 'four', ConstantRewardFunction(10))")
    >>> labeler = LabelingTransform(rm, {"two": {"key": "observation", "op": ">=", "value": 2, "index": 0},
    ...                                  "four": {"key": "observation", "op": ">=", "value": 4, "index": 0}})
    >>> env = TransformedEnv(CountingEnv(max_steps=10), Compose(
    ...     labeler, RewardMachineTransform(rm),
    ...     RewardMachineReward(RewardTable.from_machine(rm), add_env_reward=False)))
    >>> step_one = lambda td: td.set("action", env.action_spec.one())  # always count up
    >>> env.rollout(10, step_one)["next", "shaped_reward"].squeeze(-1).tolist()
    [0.0, 0.0, 0.0, 10.0]
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from torchrl_nrt.errors import MissingEntryError, RewardTableError, require_entry
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.transforms.keys import RM_STATE_KEY, RM_TRANSITION_KEY, SHAPED_REWARD_KEY

__all__ = ["RewardMachineReward"]


class RewardMachineReward(Transform):
    """Adds the reward-machine term of a :class:`RewardTable` to the reward.

    Args:
        table: the per-transition rewards (a machine's own, potential shaping, or a translated table).

    Keyword Args:
        reward_key: the env's reward entry.
        out_key: where ``reward + δ`` goes; ``out_key == reward_key`` adds in place.
        add_env_reward: include the env's reward in ``out_key`` (``False`` writes ``δ`` alone).
        state_key, transition_key: the entries written by the RM state transform.
        terminated_key: the flag that zeroes the next state's potential.
        control_key, forward_key: the env's control and forward reward terms (read only when the table
            uses them, e.g. for ``RewardControl()`` edges).
    """

    def __init__(
        self,
        table: RewardTable,
        *,
        reward_key: NestedKey = "reward",
        out_key: NestedKey = SHAPED_REWARD_KEY,
        add_env_reward: bool = True,
        state_key: NestedKey = RM_STATE_KEY,
        transition_key: NestedKey = RM_TRANSITION_KEY,
        terminated_key: NestedKey = "terminated",
        control_key: NestedKey = "reward_ctrl",
        forward_key: NestedKey = "reward_forward",
    ) -> None:
        super().__init__(in_keys=[reward_key, state_key, transition_key], out_keys=[out_key])
        self.table = table
        self.add_env_reward = add_env_reward
        self.terminated_key = terminated_key
        self.control_key = control_key if table.uses_control else None
        self.forward_key = forward_key if table.uses_forward else None

    @property
    def reward_key(self) -> NestedKey:
        """The env's reward entry."""
        return self.in_keys[0]

    @property
    def out_key(self) -> NestedKey:
        """The entry written."""
        return self.out_keys[0]

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        name = type(self).__name__
        hint = "; put a RewardMachineTransform before the RewardMachineReward"
        u = require_entry(tensordict, self.in_keys[1], name, hint)
        u_next = require_entry(next_tensordict, self.in_keys[1], name, hint)
        transition = require_entry(next_tensordict, self.in_keys[2], name, hint)
        return self.write_reward(u, u_next, transition, next_tensordict, owner=name)

    def write_reward(
        self,
        u: torch.Tensor,
        u_next: torch.Tensor,
        transition: torch.Tensor,
        next_tensordict: TensorDictBase,
        *,
        owner: str | None = None,
        constants: torch.Tensor | None = None,
    ) -> TensorDictBase:
        """Writes ``out_key`` for the step ``u → u_next`` by ``transition`` (the env's terms read from ``next_tensordict``).

        ``constants``: the table's :meth:`~torchrl_nrt.rm.RewardTable.step_constants` for the machine
        that took the step (``u`` and ``u_next`` the states ``transition`` leaves and enters), read
        instead of the table's formula; only for a table without the env's terms, where the two are
        the same numbers.
        """  # noqa: E501
        name = owner or type(self).__name__
        terminated = require_entry(next_tensordict, self.terminated_key, name)
        reward = require_entry(next_tensordict, self.reward_key, name)
        if constants is not None:
            delta = constants[transition, terminated.reshape(transition.shape).long()]
        else:
            control = require_entry(next_tensordict, self.control_key, name) if self.control_key is not None else None
            forward = require_entry(next_tensordict, self.forward_key, name) if self.forward_key is not None else None
            delta = self.table.reward(u, u_next, transition, terminated, control, forward)
        delta = delta.reshape(reward.shape).to(reward.dtype)
        next_tensordict.set(self.out_key, reward + delta if self.add_env_reward else delta)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Recomputes the RM reward on stored transitions (``tensordict`` with a ``"next"`` entry).

        Reads ``u`` at the root and ``u'``, the transition and ``terminated`` under ``"next"``, so data
        collected with one table can be relabelled with another.
        """
        self._step(tensordict, tensordict.get("next"))
        return tensordict

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        """Declares ``out_key`` (a copy of the reward's spec) when it is a new entry."""
        if self.reward_key not in reward_spec.keys(include_nested=True):
            raise MissingEntryError(
                f"{type(self).__name__}: reward entry {self.reward_key!r} not in the env's reward spec "
                f"{list(reward_spec.keys(True, True))!r}"
            )
        if self.out_key != self.reward_key:
            src = reward_spec[self.reward_key]
            reward_spec[self.out_key] = Unbounded(shape=src.shape, dtype=src.dtype, device=src.device)
        return reward_spec

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """Checks that the table fits the tracked machine and that the env provides the terms it uses."""
        self._check_table(observation_spec)
        for key in (self.control_key, self.forward_key):
            if key is not None and key not in observation_spec.keys(include_nested=True):
                raise MissingEntryError(
                    f"{type(self).__name__}: the table uses the env's reward term {key!r}, which the env does not "
                    f"provide (read it from the info dict, e.g. with set_info_dict_reader); observation entries: "
                    f"{sorted(map(str, observation_spec.keys(True, True)))!r}"
                )
        return observation_spec

    def _check_table(self, observation_spec: Composite) -> None:
        name = type(self).__name__
        keys = observation_spec.keys(include_nested=True)
        if self.in_keys[1] not in keys or self.in_keys[2] not in keys:
            raise MissingEntryError(
                f"{name} reads {self.in_keys[1]!r} and {self.in_keys[2]!r}; put a RewardMachineTransform before it"
            )
        states = observation_spec[self.in_keys[1]].space.n
        transitions = observation_spec[self.in_keys[2]].space.n
        if (states, transitions) != (self.table.num_states, self.table.num_transitions):
            raise RewardTableError(
                f"{name}: the reward table has {self.table.num_transitions} transitions and {self.table.num_states} "
                f"states, the tracked machine {transitions} transitions and {states} states"
            )

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(table={self.table.extra_repr()}, out_key={self.out_key!r}, "
            f"add_env_reward={self.add_env_reward})"
        )
