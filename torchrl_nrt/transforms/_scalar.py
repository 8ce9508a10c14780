"""The single-env fast path of :class:`~torchrl_nrt.transforms.RewardMachineStack` (``scalar_path=True``).

With one env on the CPU (``GymEnv`` and friends, batch size ``[]``) every tensor op of the
stack's step costs its dispatch (a few µs) for one number. :class:`ScalarStack` holds the same
tables as Python lists and reads the label entries as Python numbers, so one step is one entry
read per labelled quantity, a few list lookups and float operations, and one write per entry.
The next state, transition and labels are those of the tensor path. The reward is the table's
own (:meth:`RewardTable.step_constants <torchrl_nrt.rm.RewardTable.step_constants>`, computed once
per transition and episode end by :meth:`RewardTable.reward <torchrl_nrt.rm.RewardTable.reward>`)
plus the env's control and forward terms added in Python floats, so the two paths agree exactly
without those terms and to float32 rounding with them (tested on random machines and label streams).
The stack uses the tensor path for every other batch shape and device, and when the labels come from
a label function.

Hand-written rather than ``torch.compile``: a compiled graph's call overhead is of the size of the
whole step here. What the path saves per step is arm (h) of ``benchmarks/bench_stack_overhead.py``
(figures in ``docs/benchmarks.md``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_nrt.errors import require_entry
from torchrl_nrt.rm.compiled import CompiledRewardMachine, all_assignments
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.transforms.conditions import _OPS, Compare, Condition, comparable_dtype, read_entry

__all__ = ["ScalarLabeler", "ScalarStack", "StackKeys"]


class ScalarLabeler:
    """The label bits of one env's ``next_tensordict`` from plain comparisons, without a label tensor.

    One entry read per ``(key, index)``, one ``.item()``, then Python comparisons; proposition ``i``
    sets bit ``2**i`` (the compiled machine's bit order). A floating entry is compared with the
    thresholds rounded to its dtype, an integer or bool entry in float64: the same results as
    :class:`~torchrl_nrt.transforms.LabelingTransform`'s tensor comparisons (tested).

    Args:
        conditions: one :class:`~torchrl_nrt.transforms.conditions.Compare` per proposition, in order.

    Raises:
        ValueError: a condition is not a plain comparison (use the tensor labeler).
    """

    def __init__(self, conditions: Sequence[Condition]) -> None:
        groups: dict[tuple[NestedKey, int | None], list[tuple[Callable[[float, float], bool], float, int]]] = {}
        for i, cond in enumerate(conditions):
            if not isinstance(cond, Compare):
                raise ValueError(f"ScalarLabeler takes plain comparisons only, got {type(cond).__name__!r}")
            groups.setdefault((cond.key, cond.index), []).append((_OPS[cond.op], float(cond.value), 1 << i))
        self._groups = list(groups.items())
        self._rounded: dict[tuple[int, torch.dtype], list[tuple[Callable[[float, float], bool], float, int]]] = {}

    def _members(self, g: int, dtype: torch.dtype) -> list[tuple[Callable[[float, float], bool], float, int]]:
        """Group ``g``'s (op, threshold, bit), thresholds as the tensor path compares them with ``dtype``."""
        out = self._rounded.get((g, dtype))
        if out is None:
            members = self._groups[g][1]
            values = torch.tensor([v for _, v, _ in members], dtype=torch.float64)
            rounded = values.to(comparable_dtype(dtype)).tolist()
            out = [(op, v, bit) for (op, _, bit), v in zip(members, rounded, strict=True)]
            self._rounded[(g, dtype)] = out
        return out

    def bits(self, next_tensordict: TensorDictBase) -> int:
        """The label bits (an int in ``[0, 2**P)``) of an env of batch size ``[]``."""
        bits = 0
        for g, ((key, index), _) in enumerate(self._groups):
            x = next_tensordict.get(key, None)
            if x is None:
                require_entry(next_tensordict, key, "LabelingTransform")  # raises, naming the entry
            if index is not None:
                x = x[..., index]
            if x.ndim > 1 or x.numel() != 1:
                read_entry(next_tensordict, key, index)  # raises the tensor path's shape error
            value = x.item()
            for op, threshold, bit in self._members(g, x.dtype):
                if op(value, threshold):
                    bits |= bit
        return bits


@dataclass(frozen=True)
class StackKeys:
    """The entries the stack reads and writes (``None``: that stage is absent) and what it writes."""

    owner: str
    state: NestedKey
    labels: NestedKey | None  # None: the labels are not written
    transition: NestedKey | None  # None: the transition id is not written
    terminated: NestedKey
    done: NestedKey
    reward: NestedKey | None
    reward_out: NestedKey | None
    add_env_reward: bool
    control: NestedKey | None
    forward: NestedKey | None
    onehot: NestedKey | None
    env_terminated: NestedKey | None = None  # None: the env's own terminated is not written


class ScalarStack:
    """The fused step for one env on the CPU: Python tables, Python label bits, one write per entry.

    Args:
        compiled: the machine, in table mode (``compiled.mode == "table"``).
        table: the reward table, or ``None``.
        labeler: the label bits.
        keys: the entries.
        onehot: the one-hot rows (``[S, S]``), or ``None``.

    Raises:
        ValueError: ``compiled`` is in clause mode (too many propositions for a full table).
    """

    def __init__(
        self,
        compiled: CompiledRewardMachine,
        table: RewardTable | None,
        labeler: ScalarLabeler,
        keys: StackKeys,
        onehot: torch.Tensor | None,
    ) -> None:
        if compiled.mode != "table":
            raise ValueError("ScalarStack needs a machine compiled in table mode")
        self.labeler, self.keys = labeler, keys
        self.next_table: list[list[int]] = compiled.next_table.tolist()
        self.target: list[int] = compiled.transition_target.tolist()
        self.terminal: list[bool] = compiled.terminal.tolist()
        self.states = [torch.tensor(i) for i in range(compiled.num_states)]
        self.label_rows = list(all_assignments(compiled.num_props).unbind(0)) if keys.labels is not None else []
        self.onehot = list(onehot.unbind(0)) if onehot is not None else []
        if table is not None:
            # the table's reward of each transition with the env's terms at 0, by episode end; then the terms
            self.constants: list[list[float]] = table.step_constants(
                compiled.transition_source, compiled.transition_target
            ).tolist()
            self.control: list[float] = table.control_coef.tolist()
            self.forward: list[float] = table.forward_coef.tolist()

    def step(self, u: int, next_tensordict: TensorDictBase) -> TensorDictBase:
        """Writes the step from state index ``u`` into ``next_tensordict`` (see the stack's ``_step``).

        The reward is :meth:`RewardTable.step_constants <torchrl_nrt.rm.RewardTable.step_constants>`
        of the transition plus the env's terms; ``terminated`` is read only when the two columns
        differ, and the env's terms only when the transition's coefficient is not 0 (their presence is
        checked on the specs by :class:`~torchrl_nrt.transforms.RewardMachineReward`).
        """
        k = self.keys
        bits = self.labeler.bits(next_tensordict)
        t = self.next_table[u][bits]
        u_next = self.target[t]
        ended = self.terminal[u_next]
        next_tensordict.set(k.state, self.states[u_next].clone())
        if k.labels is not None:
            next_tensordict.set(k.labels, self.label_rows[bits].clone())
        if k.transition is not None:
            next_tensordict.set(k.transition, torch.tensor(t))
        if k.env_terminated is not None:
            next_tensordict.set(k.env_terminated, require_entry(next_tensordict, k.terminated, k.owner).clone())
        if ended:
            for key in (k.terminated, k.done):
                next_tensordict.set(key, torch.ones_like(require_entry(next_tensordict, key, k.owner)))
        if k.reward is not None:
            reward = require_entry(next_tensordict, k.reward, k.owner)
            going_on, ending = self.constants[t]
            delta = (
                ending
                if ending != going_on and bool(require_entry(next_tensordict, k.terminated, k.owner))
                else going_on
            )
            if k.control is not None and self.control[t]:
                delta += self.control[t] * float(next_tensordict.get(k.control))
            if k.forward is not None and self.forward[t]:
                delta += self.forward[t] * float(next_tensordict.get(k.forward))
            if not k.add_env_reward:
                value = torch.full_like(reward, delta)
            else:
                value = reward + delta if delta else reward.clone()
            next_tensordict.set(k.reward_out, value)
        if k.onehot is not None:
            next_tensordict.set(k.onehot, self.onehot[u_next].clone())
        return next_tensordict
