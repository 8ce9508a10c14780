r"""Counterfactual experiences for reward machines (CRM, Toro Icarte et al., JAIR 2022) in a TorchRL replay buffer.

A stored transition ``(s, u, a, s', L(s'))`` is also what the agent would have seen had the machine
been in another state ``v``: ``(s, v, a, r(v, v'), s', v')`` with ``v' = δ(v, L(s'))``. An
off-policy learner trained on these rows learns the whole product of env and machine from one
stream of experience.

:class:`CounterfactualReplayBuffer` is a ``TensorDictReplayBuffer`` that expands each sampled row
into one row per counterfactual state, after the sampler has chosen the rows. The expansion is
done at sample time, in the style of TorchRL's hindsight relabelling (``HERReplayBuffer``), so
the storage holds one row per real transition and a change of machine reward (another translated
table) applies to everything stored; a buffer transform cannot do it, since TorchRL's replay buffers
refuse a transform that changes the batch shape of sampled data with indices and weights. Each
row's index and importance weight are repeated over its counterfactual rows, and
:meth:`CounterfactualReplayBuffer.update_tensordict_priority` gives a stored transition the largest
priority among its rows.

The step of each counterfactual row is the project's own: the compiled machine's step
(:meth:`~torchrl_nrt.transforms.RewardMachineTransform.write_step`: next state, transition id,
terminal flags) and the reward table's formula
(:meth:`~torchrl_nrt.transforms.RewardMachineReward.write_reward`). What it reads must have been
stored: the labels (``write_labels=True`` on :class:`~torchrl_nrt.transforms.RewardMachineStack`)
and the env's own ``terminated`` before the machine's terminal states were added
(``write_env_terminated=True``), besides the env reward terms the table uses.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl.data import LazyTensorStorage
    >>> from torchrl_nrt import RewardMachine
    >>> rm = RewardMachine.from_text("0\n[2]\n(0, 1, 'a', ConstantRewardFunction(0))\n"
    ...                              "(1, 2, 'b', ConstantRewardFunction(1))")
    >>> rb = CounterfactualReplayBuffer(rm, storage=LazyTensorStorage(10), batch_size=1)
    >>> step = TensorDict({"rm_state": torch.tensor([0]), "next": {
    ...     "rm_state": torch.tensor([0]), "rm_labels": torch.tensor([[False, True]]),
    ...     "env_terminated": torch.tensor([[False]]), "truncated": torch.tensor([[False]]),
    ...     "reward": torch.tensor([[0.0]])}}, batch_size=[1])
    >>> _ = rb.extend(step)
    >>> batch = rb.sample()   # the stored row from u = 0 and its counterfactual from u = 1
    >>> (batch["rm_state"].tolist(), batch["next", "rm_state"].tolist(),
    ...  batch["next", "shaped_reward"].squeeze(-1).tolist())
    ([0, 1], [0, 2], [0.0, 1.0])
    >>> batch["next", "terminated"].squeeze(-1).tolist()
    [False, True]
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import networkx as nx
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import TensorDictReplayBuffer

from torchrl_nrt.errors import NRTError, require_entry
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.transforms.keys import (
    ENV_TERMINATED_KEY,
    RM_LABELS_KEY,
    RM_STATE_KEY,
    RM_STATE_ONEHOT_KEY,
    RM_TRANSITION_KEY,
    SHAPED_REWARD_KEY,
)
from torchrl_nrt.transforms.rm_observation import RewardMachineStateObservation
from torchrl_nrt.transforms.rm_reward import RewardMachineReward
from torchrl_nrt.transforms.rm_state import RewardMachineTransform

__all__ = ["CounterfactualReplayBuffer", "counterfactual_states"]


def counterfactual_states(rm: RewardMachine, which: Literal["non_terminal", "reachable"] = "non_terminal") -> list[int]:
    r"""State indices a stored step is replayed from: every non-terminal state, or those reachable from the initial one.

    Examples:
        >>> rm = RewardMachine.from_text("0\n[2]\n(0, 2, 'a', ConstantRewardFunction(1))\n"
        ...                              "(1, 2, 'b', ConstantRewardFunction(1))")
        >>> counterfactual_states(rm), counterfactual_states(rm, "reachable")
        ([0, 1], [0])
    """
    if which not in ("non_terminal", "reachable"):
        raise NRTError(f"counterfactual states are 'non_terminal' or 'reachable', got {which!r}")
    states = [s for s in rm.states if s not in rm.terminal_states]
    if which == "reachable":
        reach = nx.descendants(rm.to_networkx(), rm.initial_state) | {rm.initial_state}
        states = [s for s in states if s in reach]
    return [rm.state_index(s) for s in states]


class CounterfactualReplayBuffer(TensorDictReplayBuffer):
    """A ``TensorDictReplayBuffer`` whose samples hold every stored row replayed from each counterfactual RM state.

    ``sample()`` draws ``batch_size`` stored rows with the buffer's sampler (uniform, prioritised,
    any), then returns ``batch_size × K`` rows, ``K = len(states)``: row ``i`` of the draw becomes
    rows ``i·K .. i·K + K − 1``, each with the RM state set to one of ``states``, the next state,
    transition id, ``terminated``/``done``, the RM reward and (optionally) the one-hot state
    recomputed, everything else copied. ``index`` and the importance weight are repeated.

    Args:
        rm: the reward machine the data was collected with.
        table: the RM reward to write into ``out_key`` (a translated
            :class:`~torchrl_nrt.rm.reward_table.RewardTable` or ``RewardTable.from_machine(rm)``,
            the default: the machine's own edge rewards).

    Keyword Args:
        states: ``"non_terminal"`` (every non-terminal state, the default), ``"reachable"`` (those
            reachable from the initial state), or explicit state indices.
        add_env_reward: ``out_key`` = env reward + RM reward (``True``) or the RM reward alone.
        state_key, labels_key, transition_key, env_terminated_key: the stored entries (the RM state at
            the root and under ``"next"``; the labels, the env's own ``terminated`` and, if present,
            the transition id under ``"next"``).
        reward_key, out_key, control_key, forward_key: as for
            :class:`~torchrl_nrt.transforms.RewardMachineReward`.
        onehot_key: rewrite this one-hot RM state entry at the root and under ``"next"`` when the
            data holds it (``None``: never).
        observation_transform: applied to the root and to ``"next"`` of the expanded batch, to
            rebuild entries made from the RM state (e.g. the ``CatTensors`` of a policy observation).
        **kwargs: ``TensorDictReplayBuffer``'s (``storage``, ``sampler``, ``batch_size``, ...).

    Raises:
        NRTError: ``states`` names a terminal state, a state index out of range, or none at all;
            the table was made for another machine.
    """

    def __init__(
        self,
        rm: RewardMachine,
        table: RewardTable | None = None,
        *,
        states: Literal["non_terminal", "reachable"] | list[int] = "non_terminal",
        add_env_reward: bool = True,
        state_key: NestedKey = RM_STATE_KEY,
        labels_key: NestedKey = RM_LABELS_KEY,
        transition_key: NestedKey = RM_TRANSITION_KEY,
        env_terminated_key: NestedKey = ENV_TERMINATED_KEY,
        reward_key: NestedKey = "reward",
        out_key: NestedKey = SHAPED_REWARD_KEY,
        control_key: NestedKey = "reward_ctrl",
        forward_key: NestedKey = "reward_forward",
        onehot_key: NestedKey | None = RM_STATE_ONEHOT_KEY,
        observation_transform: Callable[[TensorDictBase], TensorDictBase] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        table = RewardTable.from_machine(rm) if table is None else table
        table.check_machine(rm)
        chosen = counterfactual_states(rm, states) if isinstance(states, str) else [int(s) for s in states]
        terminal = {rm.state_index(s) for s in rm.terminal_states}
        bad = [s for s in chosen if not 0 <= s < len(rm.states) or s in terminal]
        if bad or not chosen:
            raise NRTError(
                f"counterfactual states must be non-terminal state indices of the machine (0..{len(rm.states) - 1}, "
                f"terminal: {sorted(terminal)}), got {chosen!r}"
            )
        self.rm = rm
        self.states = torch.tensor(chosen, dtype=torch.int64)
        self.tracker = RewardMachineTransform(
            rm, labels_key=labels_key, state_key=state_key, transition_key=transition_key
        )
        self.rewarder = RewardMachineReward(
            table, reward_key=reward_key, out_key=out_key, add_env_reward=add_env_reward, state_key=state_key,
            transition_key=transition_key, control_key=control_key, forward_key=forward_key,
        )  # fmt: skip
        self.observer = RewardMachineStateObservation(rm, in_key=state_key, out_key=onehot_key) if onehot_key else None
        self.env_terminated_key = env_terminated_key
        self.observation_transform = observation_transform

    @property
    def num_counterfactuals(self) -> int:
        """``K``: the rows each sampled transition becomes."""
        return len(self.states)

    def sample(self, batch_size: int | None = None, return_info: bool = False, include_info: Any = None) -> Any:
        """``batch_size`` stored rows, each replayed from every counterfactual state: ``batch_size × K`` rows.

        With ``return_info`` the info of the stored draw is returned beside the data, as TorchRL does.
        """
        out = super().sample(batch_size, return_info=return_info, include_info=include_info)
        data, info = out if return_info else (out, None)
        expanded = self.counterfactuals(data)
        return (expanded, info) if return_info else expanded

    def counterfactuals(self, data: TensorDictBase) -> TensorDictBase:
        """The rows of ``data`` (batch ``[B]``, stored transitions) replayed from each state of ``states``: ``[B × K]``.

        The RM state of row ``i·K + j`` is ``states[j]``; the next state, transition id,
        ``terminated``, ``done``, the RM reward and the one-hot entries follow from the stored labels
        by the machine's step; the rest is row ``i``'s.
        """
        if data.ndim != 1:
            data = data.reshape(-1)
        k = self.num_counterfactuals
        rows = data.batch_size[0]
        device = require_entry(data, self.tracker.state_key, type(self).__name__).device
        # one gather per entry: row i repeated K times
        out = data[torch.arange(rows, device=device).repeat_interleave(k)]
        u = self.states.to(device).repeat(rows)
        out.set(self.tracker.state_key, u)
        nxt = out.get("next")
        owner = type(self).__name__
        labels = require_entry(
            nxt, self.tracker.labels_key, owner, "; store them (RewardMachineStack(write_labels=True))"
        )
        env_terminated = require_entry(
            nxt, self.env_terminated_key, owner, "; store it (RewardMachineStack(write_env_terminated=True))"
        )
        truncated = nxt.get("truncated", None)
        nxt.set(self.tracker.terminated_key, env_terminated.clone())  # the machine's terminal states are added next
        nxt.set(self.tracker.done_key, env_terminated | truncated if truncated is not None else env_terminated.clone())
        write_transition = self.tracker.transition_key in nxt.keys(include_nested=True)
        u_next, transition = self.tracker.write_step(u, labels, nxt, write_transition=write_transition, owner=owner)
        self.rewarder.write_reward(u, u_next, transition, nxt, owner=owner)
        if self.observer is not None and self.observer.out_keys[0] in out.keys(include_nested=True):
            self.observer.write(u, out)
            self.observer.write(u_next, nxt)
        if self.observation_transform is not None:
            self.observation_transform(out)
            self.observation_transform(nxt)
        return out

    def update_tensordict_priority(self, data: TensorDictBase) -> None:
        """Gives each stored transition the largest priority among its counterfactual rows in ``data``."""
        index = data.get("index", None)
        priority_key = getattr(self, "priority_key", "td_error")
        if index is None or priority_key not in data.keys(include_nested=True):
            return super().update_tensordict_priority(data)
        priority = data.get(priority_key).detach().reshape(index.shape[0], -1).amax(-1)
        unique, inverse = torch.unique(index, return_inverse=True)
        best = torch.full(unique.shape, -torch.inf, dtype=priority.dtype, device=priority.device)
        best = best.scatter_reduce(0, inverse.to(priority.device), priority, reduce="amax")
        self.update_priority(unique, best)
