"""The whole reward-machine stack as one transform: labels, RM state, RM reward, one-hot state.

:class:`RewardMachineStack` is a :class:`~torchrl.envs.Compose` of the four transforms of
:mod:`torchrl_nrt.transforms` (so its specs, ``.to()``, pickling and offline ``forward`` are
theirs), with one fused ``_step``: each entry is read once and written once, and the labels and
transition id, which the later stages use, stay in local tensors instead of the tensordict unless
``write_labels``/``write_transition`` ask for them. Fewer entries is most of the speed-up: every
entry a transform writes is also copied by ``step_mdp`` and stacked by ``rollout``/collectors
(``benchmarks/bench_stack_overhead.py``). The results equal the four-transform ``Compose``
(tested step by step). With a single env on the CPU (batch size ``[]``, e.g. ``GymEnv``) the step
runs on Python copies of the tables (:mod:`torchrl_nrt.transforms._scalar`): one tensor op per
entry instead of one per stage and term.

Examples:
    >>> import torch
    >>> from torchrl.envs import TransformedEnv
    >>> from torchrl.testing.mocking_classes import CountingEnv
    >>> from torchrl_nrt import RewardMachine
    >>> from torchrl_nrt.rm.reward_table import RewardTable
    >>> rm = RewardMachine.from_text("0\\n[2]\\n(0, 1, 'two', ConstantRewardFunction(0))\\n(1, 2, 'four', ConstantRewardFunction(1))")
    >>> conditions = {"two": {"key": "observation", "op": ">=", "value": 2, "index": 0},
    ...               "four": {"key": "observation", "op": ">=", "value": 4, "index": 0}}
    >>> env = TransformedEnv(CountingEnv(max_steps=10), RewardMachineStack(rm, conditions, RewardTable.from_machine(rm)))
    >>> data = env.rollout(10, lambda td: td.set("action", env.action_spec.one()))
    >>> data["next", "rm_state"].tolist(), data["next", "shaped_reward"].squeeze(-1).tolist()
    ([0, 1, 1, 2], [0.0, 0.0, 0.0, 1.0])
    >>> sorted(k for k in data["next"].keys() if k.startswith("rm_"))
    ['rm_state', 'rm_state_onehot']
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite
from torchrl.envs import Compose

from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.transforms._common import require
from torchrl_nrt.transforms._scalar import ScalarTables
from torchrl_nrt.transforms.conditions import Condition
from torchrl_nrt.transforms.keys import RM_LABELS_KEY, RM_STATE_KEY, RM_STATE_ONEHOT_KEY, RM_TRANSITION_KEY, SHAPED_REWARD_KEY
from torchrl_nrt.transforms.labeling import LabelFunction, LabelingTransform
from torchrl_nrt.transforms.rm_observation import RewardMachineStateObservation
from torchrl_nrt.transforms.rm_reward import RewardMachineReward
from torchrl_nrt.transforms.rm_state import RewardMachineTransform

__all__ = ["RewardMachineStack"]


class RewardMachineStack(Compose):
    """Labeler + RM state + (optional) RM reward + (optional) one-hot RM state, fused into one step.

    Args:
        rm: the reward machine.
        conditions: the labeler's conditions (see :class:`LabelingTransform`); or give ``fn``.
        table: the RM reward table (``None``: no reward stage).

    Keyword Args:
        fn, in_keys: a label function instead of ``conditions`` (see :class:`LabelingTransform`).
        one_hot: add the one-hot RM state observation.
        write_labels: also write the labels entry (``labels_key``).
        write_transition: also write the transition id (``transition_key``; needed to relabel
            stored data with :meth:`RewardMachineReward.forward`).
        labels_key, state_key, transition_key, onehot_key: the entries (module defaults).
        reward_key, out_key, add_env_reward, control_key, forward_key: see :class:`RewardMachineReward`.
    """

    def __init__(
        self,
        rm: RewardMachine,
        conditions: Mapping[str, Condition | Mapping[str, Any]] | None = None,
        table: RewardTable | None = None,
        *,
        fn: LabelFunction | None = None,
        in_keys: list[NestedKey] | None = None,
        one_hot: bool = True,
        write_labels: bool = False,
        write_transition: bool = False,
        labels_key: NestedKey = RM_LABELS_KEY,
        state_key: NestedKey = RM_STATE_KEY,
        transition_key: NestedKey = RM_TRANSITION_KEY,
        onehot_key: NestedKey = RM_STATE_ONEHOT_KEY,
        reward_key: NestedKey = "reward",
        out_key: NestedKey = SHAPED_REWARD_KEY,
        add_env_reward: bool = True,
        control_key: NestedKey = "reward_ctrl",
        forward_key: NestedKey = "reward_forward",
    ) -> None:
        labeler = LabelingTransform(rm, conditions, fn=fn, in_keys=in_keys, out_key=labels_key)
        tracker = RewardMachineTransform(rm, labels_key=labels_key, state_key=state_key, transition_key=transition_key)
        parts: list[Any] = [labeler, tracker]
        rewarder = None
        if table is not None:
            table.check_machine(rm)
            rewarder = RewardMachineReward(
                table,
                reward_key=reward_key,
                out_key=out_key,
                add_env_reward=add_env_reward,
                state_key=state_key,
                transition_key=transition_key,
                control_key=control_key,
                forward_key=forward_key,
            )
            parts.append(rewarder)
        observer = RewardMachineStateObservation(rm, in_key=state_key, out_key=onehot_key) if one_hot else None
        if observer is not None:
            parts.append(observer)
        super().__init__(*parts)
        self.labeler, self.tracker, self.rewarder, self.observer = labeler, tracker, rewarder, observer
        self._dropped = [k for k, keep in ((labels_key, write_labels), (transition_key, write_transition)) if not keep]
        compiled = tracker.compiled
        self._scalar = ScalarTables(compiled, table) if compiled.mode == "table" else None

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        tracker, compiled = self.tracker, self.tracker.compiled
        labels = self.labeler.label(tensordict, next_tensordict)
        u = require(tensordict, tracker.state_key, type(self).__name__, "; was the env reset?")
        if self._scalar is not None and u.ndim == 0 and u.device.type == "cpu":
            compiled.check_labels(u, labels)
            return self._scalar_step(int(u), labels, next_tensordict)
        u_next, transition = compiled.step(u, labels)
        next_tensordict.set(tracker.state_key, u_next)
        if tracker.labels_key not in self._dropped:
            next_tensordict.set(tracker.labels_key, labels)
        if tracker.transition_key not in self._dropped:
            next_tensordict.set(tracker.transition_key, transition)
        if tracker._has_terminals:
            ended = compiled.terminal[u_next]
            if ended.device.type != "cpu" or ended.any():
                for key in (tracker.terminated_key, tracker.done_key):
                    flag = require(next_tensordict, key, type(self).__name__)
                    next_tensordict.set(key, flag | ended.reshape(flag.shape))
        if self.rewarder is not None:
            self.rewarder.write_reward(u, u_next, transition, next_tensordict, owner=type(self).__name__)
        if self.observer is not None:
            next_tensordict.set(self.observer.out_keys[0], self.observer.eye[u_next])
        return next_tensordict

    def _scalar_step(self, u: int, labels: torch.Tensor, next_tensordict: TensorDictBase) -> TensorDictBase:
        """:meth:`_step` for one env on the CPU, on the Python tables."""
        tracker, tables, name = self.tracker, self._scalar, type(self).__name__
        step = tables.step(u, labels.numpy())  # type: ignore[union-attr]
        next_tensordict.set(tracker.state_key, torch.tensor(step.u_next))
        if tracker.labels_key not in self._dropped:
            next_tensordict.set(tracker.labels_key, labels)
        if tracker.transition_key not in self._dropped:
            next_tensordict.set(tracker.transition_key, torch.tensor(step.transition))
        if step.ended:
            for key in (tracker.terminated_key, tracker.done_key):
                next_tensordict.set(key, torch.ones_like(require(next_tensordict, key, name)))
        stage = self.rewarder
        if stage is not None:
            reward = require(next_tensordict, stage.reward_key, name)
            terminated = step.ended or bool(require(next_tensordict, stage.terminated_key, name))
            control = float(require(next_tensordict, stage.control_key, name)) if stage.control_key is not None else 0.0
            forward = float(require(next_tensordict, stage.forward_key, name)) if stage.forward_key is not None else 0.0
            delta = tables.reward(u, step, terminated, control, forward)  # type: ignore[union-attr]
            next_tensordict.set(stage.out_key, reward + delta if stage.add_env_reward else torch.full_like(reward, delta))
        if self.observer is not None:
            next_tensordict.set(self.observer.out_keys[0], self.observer.eye[step.u_next].clone())
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        tensordict_reset = super()._reset(tensordict, tensordict_reset)
        for key in self._dropped:  # the tracker wrote them for its own use; this stack does not keep them
            tensordict_reset.pop(key, None)
        return tensordict_reset

    def transform_output_spec(self, output_spec: Composite) -> Composite:
        """The stages' entries, less the labels/transition entries not written."""
        output_spec = super().transform_output_spec(output_spec)
        observation_spec = output_spec["full_observation_spec"]
        for key in self._dropped:
            del observation_spec[key]
        return output_spec

    def __repr__(self) -> str:
        stages = [type(t).__name__ for t in self.transforms]
        return f"{type(self).__name__}(stages={stages!r}, dropped={self._dropped!r})"
