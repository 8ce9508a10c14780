r"""The labeling function L(s, a, s') as a TorchRL transform.

Labels are computed on s' (the ``"next"`` tensordict at step, the reset output at reset) and
written as a bool entry ``[*batch, len(propositions)]`` in proposition order.

Examples:
    >>> import torch
    >>> from torchrl.envs import TransformedEnv
    >>> from torchrl.testing.mocking_classes import CountingEnv
    >>> from torchrl_nrt import RewardMachine
    >>> rm = RewardMachine.from_text("0\n[2]\n(0, 1, 'two', ConstantRewardFunction(0))\n"
    ...                              "(1, 2, 'four', ConstantRewardFunction(1))")
    >>> labeler = LabelingTransform(rm, {"two": {"key": "observation", "op": ">=", "value": 2, "index": 0},
    ...                                  "four": {"key": "observation", "op": ">=", "value": 4, "index": 0}})
    >>> env = TransformedEnv(CountingEnv(max_steps=10), labeler)
    >>> step_one = lambda td: td.set("action", env.action_spec.one())  # always count up
    >>> env.rollout(5, step_one)["next", "rm_labels"].tolist()
    [[False, False], [False, True], [False, True], [True, True], [True, True]]
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Binary, Composite
from torchrl.envs import Transform

from torchrl_nrt.errors import LabelError, MissingEntryError, NRTError, UnknownPropositionError
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.transforms.conditions import Compare, Condition, comparable, compare, condition_from_dict, read_entry
from torchrl_nrt.transforms.keys import RM_LABELS_KEY

__all__ = ["LabelFunction", "LabelingTransform"]

#: ``fn(tensordict_t, tensordict_t+1) -> bool[*batch, P]``; at reset ``tensordict_t`` is ``None``.
LabelFunction = Callable[[TensorDictBase | None, TensorDictBase], torch.Tensor]


def _propositions(rm_or_props: RewardMachine | Sequence[str]) -> tuple[str, ...]:
    if isinstance(rm_or_props, RewardMachine):
        return rm_or_props.propositions
    if isinstance(rm_or_props, str):
        raise NRTError(f"propositions must be a sequence of names, got the string {rm_or_props!r}")
    return tuple(rm_or_props)


class LabelingTransform(Transform):
    """Writes the label vector of s' from declarative conditions or from a tensor function.

    Args:
        propositions: a :class:`~torchrl_nrt.RewardMachine` (its propositions are used, in order) or the
            proposition names in bit order.
        conditions: proposition → :data:`~torchrl_nrt.transforms.conditions.Condition` or its JSON form.
            Exactly one of ``conditions`` and ``fn`` is given.

    Keyword Args:
        fn: ``fn(tensordict, next_tensordict)`` returning bool ``[*batch, P]``; ``tensordict`` (time t:
            observation and action) is ``None`` at reset.
        in_keys: the entries ``fn`` reads, checked against the env's specs (conditions know theirs).
        out_key: where the labels go (default ``"rm_labels"``).

    Raises:
        UnknownPropositionError: a condition names a proposition that is not in ``propositions``, or a
            proposition has no condition.
    """

    def __init__(
        self,
        propositions: RewardMachine | Sequence[str],
        conditions: Mapping[str, Condition | Mapping[str, Any]] | None = None,
        *,
        fn: LabelFunction | None = None,
        in_keys: Sequence[NestedKey] | None = None,
        out_key: NestedKey = RM_LABELS_KEY,
    ) -> None:
        props = _propositions(propositions)
        if (conditions is None) == (fn is None):
            raise NRTError("LabelingTransform takes exactly one of `conditions` and `fn`")
        self.propositions = props
        self.fn = fn
        self.conditions: tuple[Condition, ...] | None = None
        if conditions is not None:
            self.conditions = self._resolve(props, conditions)
            in_keys = sorted({k for c in self.conditions for k in c.keys}, key=str)
        super().__init__(in_keys=list(in_keys or []), out_keys=[out_key])
        self._plan: list[tuple[NestedKey, int | None, str, str] | int] = []
        if self.conditions is not None:
            self._compile_conditions(self.conditions)

    def _compile_conditions(self, conditions: tuple[Condition, ...]) -> None:
        """Groups plain comparisons on one (key, index, op) into one tensor comparison per step.

        ``_plan`` lists the parts in output-column order: a group ``(key, index, op, buffer name)`` or
        the position of a proposition evaluated on its own; ``order`` maps concatenated columns back
        to proposition order.
        """
        groups: dict[tuple[NestedKey, int | None, str], list[int]] = {}
        singles: list[int] = []
        for i, cond in enumerate(conditions):
            if isinstance(cond, Compare):
                groups.setdefault((cond.key, cond.index, cond.op), []).append(i)
            else:
                singles.append(i)
        columns: list[int] = []
        for g, ((key, index, op), members) in enumerate(groups.items()):
            values = [float(conditions[i].value) for i in members]  # type: ignore[union-attr]
            self.register_buffer(f"_thresholds_{g}", torch.tensor(values, dtype=torch.float64))
            self._plan.append((key, index, op, f"_thresholds_{g}"))
            columns.extend(members)
        self._plan.extend(singles)
        columns.extend(singles)
        order = torch.tensor([columns.index(i) for i in range(len(conditions))], dtype=torch.int64)
        self._identity_order = columns == list(range(len(conditions)))
        self.register_buffer("_order", order)

    def _label_by_plan(self, tensordict: TensorDictBase) -> torch.Tensor:
        parts = []
        for step in self._plan:
            if isinstance(step, int):
                parts.append(self.conditions[step].evaluate(tensordict).unsqueeze(-1))  # type: ignore[index]
            else:
                key, index, op, buffer = step
                x = comparable(read_entry(tensordict, key, index)).unsqueeze(-1)
                parts.append(compare(x, op, getattr(self, buffer).to(x.dtype)))
        labels = parts[0] if len(parts) == 1 else torch.cat(parts, dim=-1)
        return labels if self._identity_order else labels[..., self._order]

    @staticmethod
    def _resolve(props: tuple[str, ...], conditions: Mapping[str, Any]) -> tuple[Condition, ...]:
        unknown = sorted(set(conditions) - set(props))
        if unknown:
            raise UnknownPropositionError(
                f"LabelingTransform got condition(s) for unknown proposition(s) {unknown!r}; "
                f"propositions: {list(props)!r}"
            )
        missing = [p for p in props if p not in conditions]
        if missing:
            raise UnknownPropositionError(
                f"LabelingTransform has no condition for proposition(s) {missing!r}; every proposition needs one"
            )
        return tuple(condition_from_dict(conditions[p], where=f"proposition {p!r}") for p in props)

    @property
    def out_key(self) -> NestedKey:
        """The labels entry."""
        return self.out_keys[0]

    def label(self, tensordict: TensorDictBase | None, next_tensordict: TensorDictBase) -> torch.Tensor:
        """The labels of ``next_tensordict`` (bool ``[*batch, P]``)."""
        if self.conditions is not None:
            if not self.conditions:
                return torch.zeros((*next_tensordict.batch_size, 0), dtype=torch.bool, device=next_tensordict.device)
            return self._label_by_plan(next_tensordict)
        labels = self.fn(tensordict, next_tensordict)  # type: ignore[misc]
        expected = (*next_tensordict.batch_size, len(self.propositions))
        if not isinstance(labels, torch.Tensor) or labels.dtype != torch.bool or tuple(labels.shape) != expected:
            got = (labels.dtype, tuple(labels.shape)) if isinstance(labels, torch.Tensor) else type(labels)
            raise LabelError(f"the label function must return a bool tensor of shape {expected!r}, got {got!r}")
        return labels

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(self.out_key, self.label(tensordict, next_tensordict))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        tensordict_reset.set(self.out_key, self.label(None, tensordict_reset))
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Labels a tensordict offline (e.g. replay data): writes labels of ``tensordict["next"]``."""
        nxt = tensordict.get("next")
        nxt.set(self.out_key, self.label(tensordict, nxt))
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """Checks that the entries read exist, and declares the labels entry."""
        known = set(observation_spec.keys(include_nested=True, leaves_only=True))
        parent = self.parent
        if parent is not None:  # a label function may also read the action or the reward
            known |= set(parent.full_action_spec.keys(include_nested=True, leaves_only=True))
            known |= set(parent.full_reward_spec.keys(include_nested=True, leaves_only=True))
        missing = [k for k in self.in_keys if k not in known]
        if missing:
            raise MissingEntryError(
                f"LabelingTransform reads {missing!r}, which the env does not provide; "
                f"entries: {sorted(map(str, known))!r}"
            )
        observation_spec[self.out_key] = Binary(
            n=len(self.propositions),
            shape=(*observation_spec.shape, len(self.propositions)),
            dtype=torch.bool,
            device=observation_spec.device,
        )
        return observation_spec

    def __repr__(self) -> str:
        how = "conditions" if self.conditions is not None else f"fn={getattr(self.fn, '__name__', self.fn)!r}"
        return f"{type(self).__name__}(propositions={list(self.propositions)!r}, {how}, out_key={self.out_key!r})"
