"""Declarative label conditions: comparisons of named tensordict entries with thresholds.

A condition is plain data (it can be written to and read from JSON with :meth:`Condition.to_dict` /
:func:`condition_from_dict`), never code. Shapes: an entry of shape ``[*batch]`` or ``[*batch, 1]``
is compared as is; a vector entry needs an ``index`` into its last dim.

JSON forms::

    {"key": "x_position", "op": ">", "value": 2.0}
    {"key": "observation", "index": 0, "op": "<=", "value": -0.5}
    {"all": [cond, ...]}   {"any": [cond, ...]}   {"not": cond}

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> cond = condition_from_dict({"any": [{"key": "x", "op": ">", "value": 2},
    ...                                     {"not": {"key": "y", "op": "<", "value": 0}}]})
    >>> td = TensorDict({"x": torch.tensor([3.0, 1.0, 1.0]), "y": torch.tensor([-1.0, -1.0, 5.0])}, batch_size=[3])
    >>> cond.evaluate(td)
    tensor([ True, False,  True])
    >>> sorted(cond.keys)
    ['x', 'y']
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_nrt.errors import LabelError, NRTError, require_entry

__all__ = [
    "AllOf", "AnyOf", "Compare", "Condition", "NotOf",
    "comparable", "comparable_dtype", "compare", "condition_from_dict", "read_entry",
]

_OPS: dict[str, Callable[[torch.Tensor, float], torch.Tensor]] = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
    "==": operator.eq,
    "!=": operator.ne,
}


def _key_text(key: NestedKey) -> str | list[str]:
    return key if isinstance(key, str) else list(key)


def read_entry(tensordict: TensorDictBase, key: NestedKey, index: int | None) -> torch.Tensor:
    """``tensordict[key][..., index]`` as a tensor of ``tensordict.batch_size``.

    Raises:
        MissingEntryError: the entry is absent.
        LabelError: the entry does not reduce to the batch shape.
    """
    x = require_entry(tensordict, key, "Compare")
    if index is not None:
        x = x[..., index]
    batch = tensordict.batch_size
    if x.shape != batch:
        if x.shape == (*batch, 1):
            return x.squeeze(-1)
        raise LabelError(
            f"entry {key!r} has shape {tuple(x.shape)!r}, expected {tuple(batch)!r} "
            "(or give an 'index' into its last dim)"
        )
    return x


def comparable_dtype(dtype: torch.dtype) -> torch.dtype:
    """The dtype an entry of ``dtype`` is compared in: floating dtypes as they are, integer and bool in float64.

    So ``2 < 2.5`` holds for an int64 entry, and a float32 entry meets thresholds rounded to float32
    (as PyTorch compares it with a Python float).
    """
    return dtype if dtype.is_floating_point else torch.float64


def comparable(x: torch.Tensor) -> torch.Tensor:
    """``x`` in :func:`comparable_dtype` (``x`` itself when it is floating)."""
    return x.to(comparable_dtype(x.dtype))


def compare(x: torch.Tensor, op: str, threshold: torch.Tensor | float) -> torch.Tensor:
    """``x <op> threshold`` for an operator name of :class:`Compare`."""
    return _OPS[op](x, threshold)


@dataclass(frozen=True)
class Compare:
    """``entry[key][..., index] <op> value``.

    Args:
        key: the tensordict entry (a nested key is a tuple).
        op: one of ``<``, ``<=``, ``>``, ``>=``, ``==``, ``!=``.
        value: the threshold.
        index: position in the entry's last dim, for vector entries.
    """

    key: NestedKey
    op: str
    value: float
    index: int | None = None

    def __post_init__(self) -> None:
        if self.op not in _OPS:
            raise NRTError(f"unknown comparison {self.op!r} for key {self.key!r}; known: {list(_OPS)!r}")
        if isinstance(self.value, bool) or not isinstance(self.value, (int, float)) or not math.isfinite(self.value):
            raise NRTError(f"the threshold for key {self.key!r} must be a finite number, got {self.value!r}")

    @property
    def keys(self) -> frozenset[NestedKey]:
        """The entries the condition reads."""
        return frozenset({self.key})

    def evaluate(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Bool tensor of ``tensordict.batch_size`` (integer and bool entries compared in float64)."""
        return _OPS[self.op](comparable(read_entry(tensordict, self.key, self.index)), self.value)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form."""
        out: dict[str, Any] = {"key": _key_text(self.key), "op": self.op, "value": self.value}
        if self.index is not None:
            out["index"] = self.index
        return out


@dataclass(frozen=True)
class AllOf:
    """True where every condition holds."""

    conditions: tuple[Condition, ...]

    @property
    def keys(self) -> frozenset[NestedKey]:
        """The entries the condition reads."""
        return frozenset().union(*(c.keys for c in self.conditions))

    def evaluate(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Bool tensor of ``tensordict.batch_size``."""
        out = torch.ones(tensordict.batch_size, dtype=torch.bool, device=tensordict.device)
        for cond in self.conditions:
            out = out & cond.evaluate(tensordict)
        return out

    def to_dict(self) -> dict[str, Any]:
        """The JSON form."""
        return {"all": [c.to_dict() for c in self.conditions]}


@dataclass(frozen=True)
class AnyOf:
    """True where at least one condition holds."""

    conditions: tuple[Condition, ...]

    @property
    def keys(self) -> frozenset[NestedKey]:
        """The entries the condition reads."""
        return frozenset().union(*(c.keys for c in self.conditions))

    def evaluate(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Bool tensor of ``tensordict.batch_size``."""
        out = torch.zeros(tensordict.batch_size, dtype=torch.bool, device=tensordict.device)
        for cond in self.conditions:
            out = out | cond.evaluate(tensordict)
        return out

    def to_dict(self) -> dict[str, Any]:
        """The JSON form."""
        return {"any": [c.to_dict() for c in self.conditions]}


@dataclass(frozen=True)
class NotOf:
    """True where the condition does not hold."""

    condition: Condition

    @property
    def keys(self) -> frozenset[NestedKey]:
        """The entries the condition reads."""
        return self.condition.keys

    def evaluate(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Bool tensor of ``tensordict.batch_size``."""
        return ~self.condition.evaluate(tensordict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form."""
        return {"not": self.condition.to_dict()}


Condition = Compare | AllOf | AnyOf | NotOf


def condition_from_dict(spec: Mapping[str, Any] | Condition, *, where: str = "condition") -> Condition:
    """Builds a :data:`Condition` from its JSON form (a condition passes through unchanged).

    Raises:
        NRTError: naming ``where`` (e.g. the proposition) on an unknown form, operator or field.
    """
    if isinstance(spec, (Compare, AllOf, AnyOf, NotOf)):
        return spec
    if not isinstance(spec, Mapping):
        raise NRTError(f"{where}: a condition must be a mapping, got {spec!r}")
    forms = {"all": AllOf, "any": AnyOf}
    for name, cls in forms.items():
        if name in spec:
            _only(spec, {name}, where)
            items = spec[name]
            if not isinstance(items, Sequence) or isinstance(items, str) or not items:
                raise NRTError(f"{where}: {name!r} takes a non-empty list of conditions, got {items!r}")
            return cls(tuple(condition_from_dict(c, where=f"{where}.{name}[{i}]") for i, c in enumerate(items)))
    if "not" in spec:
        _only(spec, {"not"}, where)
        return NotOf(condition_from_dict(spec["not"], where=f"{where}.not"))
    _only(spec, {"key", "op", "value", "index"}, where)
    missing = sorted({"key", "op", "value"} - set(spec))
    if missing:
        raise NRTError(f"{where}: a comparison needs fields {missing!r}, got {dict(spec)!r}")
    key = spec["key"]
    key = tuple(key) if isinstance(key, (list, tuple)) else key
    if not isinstance(key, (str, tuple)) or (isinstance(key, tuple) and not all(isinstance(k, str) for k in key)):
        raise NRTError(f"{where}: 'key' must be a string or a list of strings, got {spec['key']!r}")
    index = spec.get("index")
    if index is not None and (isinstance(index, bool) or not isinstance(index, int)):
        raise NRTError(f"{where}: 'index' must be an integer, got {index!r}")
    try:
        return Compare(key, spec["op"], spec["value"], index)
    except NRTError as err:
        raise NRTError(f"{where}: {err}") from None


def _only(spec: Mapping[str, Any], allowed: set[str], where: str) -> None:
    extra = sorted(set(spec) - allowed)
    if extra:
        raise NRTError(f"{where}: unknown field(s) {extra!r} (allowed: {sorted(allowed)!r})")
