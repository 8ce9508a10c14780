r"""The whole reward-machine stack as one transform: labels, RM state, RM reward, one-hot state.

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

``TransformedEnv(env, stack)`` makes the stack the env's top-level ``Compose``, so a later
``env.append_transform(t)`` (or ``insert_transform``) adds ``t`` to the stack itself: such added
transforms run in their place before or after the fused step, as in any ``Compose``; changing the
stack's own four stages is an error.

Examples:
    >>> import torch
    >>> from torchrl.envs import TransformedEnv
    >>> from torchrl.testing.mocking_classes import CountingEnv
    >>> from torchrl_nrt import RewardMachine
    >>> from torchrl_nrt.rm.reward_table import RewardTable
    >>> rm = RewardMachine.from_text("0\n[2]\n(0, 1, 'two', ConstantRewardFunction(0))\n"
    ...                              "(1, 2, 'four', ConstantRewardFunction(1))")
    >>> conditions = {"two": {"key": "observation", "op": ">=", "value": 2, "index": 0},
    ...               "four": {"key": "observation", "op": ">=", "value": 4, "index": 0}}
    >>> stack = RewardMachineStack(rm, conditions, RewardTable.from_machine(rm), one_hot=True)
    >>> env = TransformedEnv(CountingEnv(max_steps=10), stack)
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

from torchrl_nrt.errors import NRTError, require_entry
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.transforms._scalar import ScalarLabeler, ScalarStack, StackKeys
from torchrl_nrt.transforms.conditions import Compare, Condition
from torchrl_nrt.transforms.keys import (
    ENV_TERMINATED_KEY,
    RM_LABELS_KEY,
    RM_STATE_KEY,
    RM_STATE_ONEHOT_KEY,
    RM_TRANSITION_KEY,
    SHAPED_REWARD_KEY,
)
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
        one_hot: also write the one-hot RM state observation (``rm_state_onehot``); off by default, as in
            :func:`~torchrl_nrt.envs.make_stacked_env`.
        write_labels: also write the labels entry (``labels_key``).
        write_transition: also write the transition id (``transition_key``; needed to relabel
            stored data with :meth:`RewardMachineReward.forward`).
        scalar_path: step one env (batch size ``[]``) on the CPU through the Python path of
            ``transforms/_scalar.py`` when it applies (plain comparisons, a table-mode machine):
            the same machine step, labels and reward table as the tensor step (the table's
            :meth:`~torchrl_nrt.rm.RewardTable.step_constants`; the env's control and forward terms
            added in Python floats, equal to float32 rounding; tested); what it saves per step is
            measured by ``benchmarks/bench_stack_overhead.py``, arm (h).
            ``False``: always the tensor step. :attr:`uses_scalar_path` tells which applies.
        write_env_terminated: also write the env's own ``terminated`` (``env_terminated``), which
            :class:`~torchrl_nrt.replay.CounterfactualReplayBuffer` needs; with ``write_labels``
            the stored data then holds all a counterfactual step reads.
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
        one_hot: bool = False,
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
        scalar_path: bool = True,
        write_env_terminated: bool = False,
    ) -> None:
        labeler = LabelingTransform(rm, conditions, fn=fn, in_keys=in_keys, out_key=labels_key)
        tracker = RewardMachineTransform(
            rm, labels_key=labels_key, state_key=state_key, transition_key=transition_key,
            env_terminated_key=ENV_TERMINATED_KEY if write_env_terminated else None,
        )  # fmt: skip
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
        self._own = len(parts)
        self._dropped = [k for k, keep in ((labels_key, write_labels), (transition_key, write_transition)) if not keep]
        assert not any(stage.in_keys_inv for stage in parts), "_inv_call below skips the inverse pass"
        self._fast = self._fast_path(labeler, table, write_labels, write_transition) if scalar_path else None
        # without the env's terms a step's reward is a function of (transition, episode end): read it from
        # the table's own [T, 2] constants (RewardTable.step_constants) instead of the formula's dozen ops
        constants = None
        if table is not None and rewarder.control_key is None and rewarder.forward_key is None:
            compiled = tracker.compiled
            constants = table.step_constants(compiled.transition_source, compiled.transition_target)
        self.register_buffer("step_rewards", constants)

    @property
    def uses_scalar_path(self) -> bool:
        """Whether one env on the CPU steps through the Python path (see ``scalar_path``)."""
        return self._fast is not None

    def _fast_path(
        self, labeler: LabelingTransform, table: RewardTable | None, write_labels: bool, write_transition: bool
    ) -> ScalarStack | None:
        """The single-env CPU step, where it applies: plain comparisons and a table-mode machine."""
        conditions = labeler.conditions
        compiled = self.tracker.compiled
        if conditions is None or compiled.mode != "table" or not all(isinstance(c, Compare) for c in conditions):
            return None
        tracker, rewarder, observer = self.tracker, self.rewarder, self.observer
        keys = StackKeys(
            owner=type(self).__name__,
            state=tracker.state_key,
            labels=tracker.labels_key if write_labels else None,
            transition=tracker.transition_key if write_transition else None,
            terminated=tracker.terminated_key,
            done=tracker.done_key,
            reward=rewarder.reward_key if rewarder is not None else None,
            reward_out=rewarder.out_key if rewarder is not None else None,
            add_env_reward=rewarder.add_env_reward if rewarder is not None else True,
            control=rewarder.control_key if rewarder is not None else None,
            forward=rewarder.forward_key if rewarder is not None else None,
            onehot=observer.out_keys[0] if observer is not None else None,
            env_terminated=tracker.env_terminated_key,
        )
        return ScalarStack(
            compiled, table, ScalarLabeler(conditions), keys, observer.eye if observer is not None else None
        )

    def empty_cache(self) -> None:
        """Also forgets :meth:`_added`'s split (every ``Compose`` mutation calls this)."""
        super().empty_cache()
        self._split: tuple[list[Any], list[Any]] | None = None

    def _added(self) -> tuple[list[Any], list[Any]]:
        """The transforms added before and after the stack's own stages (``append``/``insert``), cached."""
        split = getattr(self, "_split", None)
        if split is None:
            split = self._split = self._find_added()
        return split

    def _find_added(self) -> tuple[list[Any], list[Any]]:
        stages = list(self.transforms)
        own = [t for t in (self.labeler, self.tracker, self.rewarder, self.observer) if t is not None]
        start = next((i for i, t in enumerate(stages) if t is own[0]), None)
        if (
            start is None
            or len(stages) < start + len(own)
            or any(a is not b for a, b in zip(stages[start:], own, strict=False))
        ):
            names = [type(t).__name__ for t in stages]
            raise NRTError(
                f"{type(self).__name__}: its own stages {[type(t).__name__ for t in own]!r} must stay together and "
                f"in order, got {names!r}; build a new stack instead of removing or replacing its stages"
            )
        return stages[:start], stages[start + len(own) :]

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if len(self.transforms) != self._own:  # transforms were added to the stack (e.g. env.append_transform)
            before, after = self._added()
            for t in before:
                next_tensordict = t._step(tensordict, next_tensordict)
            next_tensordict = self._fused_step(tensordict, next_tensordict)
            for t in after:
                next_tensordict = t._step(tensordict, next_tensordict)
            return next_tensordict
        return self._fused_step(tensordict, next_tensordict)

    def _fused_step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        fast = self._fast
        state_key = fast.keys.state if fast is not None else self.tracker.state_key
        u = require_entry(tensordict, state_key, type(self).__name__, "; was the env reset?")
        if fast is not None and u.ndim == 0 and u.is_cpu:
            return fast.step(int(u), next_tensordict)
        tracker, owner = self.tracker, type(self).__name__
        labels = self.labeler.label(tensordict, next_tensordict)
        if tracker.labels_key not in self._dropped:
            next_tensordict.set(tracker.labels_key, labels)
        write_transition = tracker.transition_key not in self._dropped
        u_next, transition = tracker.write_step(
            u, labels, next_tensordict, write_transition=write_transition, owner=owner
        )
        if self.rewarder is not None:
            constants = self.step_rewards
            if constants is not None and constants.device != u.device:
                constants = self.step_rewards = constants.to(u.device)
            self.rewarder.write_reward(u, u_next, transition, next_tensordict, owner=owner, constants=constants)
        if self.observer is not None:
            self.observer.write(u_next, next_tensordict)
        return next_tensordict

    # TorchRL calls the four methods below on every step. The stack's own stages need none of them,
    # so they are skipped unless transforms were added to the stack.

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        if len(self.transforms) != self._own:
            return super()._inv_call(tensordict)
        return tensordict  # no own stage transforms the env's inputs (checked at construction)

    def _post_step_mdp_hooks(
        self, tensordict: TensorDictBase, tensordict_: TensorDictBase
    ) -> tuple[TensorDictBase, TensorDictBase]:
        if len(self.transforms) != self._own:
            return super()._post_step_mdp_hooks(tensordict, tensordict_)
        return tensordict, tensordict_

    def transform_env_batch_size(self, batch_size: torch.Size) -> torch.Size:
        """The env's batch size, unchanged by the stack's own stages."""
        if len(self.transforms) != self._own:
            return super().transform_env_batch_size(batch_size)
        return batch_size

    def transform_env_device(self, device: torch.device) -> torch.device:
        """The env's device, unchanged by the stack's own stages."""
        if len(self.transforms) != self._own:
            return super().transform_env_device(device)
        return device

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
