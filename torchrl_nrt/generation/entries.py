"""The tensordict entries a generated labeler may read, and the checks of a spec against them.

An :class:`Entry` is a key of the env's observation spec (an info entry such as ``x_position`` read
into the tensordict is one too) with its per-env shape: ``()`` for a scalar, ``(17,)`` for a vector
whose items a condition picks with ``"index"``.

Examples:
    >>> entries = [Entry("x_position", description="the robot's x coordinate (m)"), Entry("observation", (17,))]
    >>> print(describe_entries(entries))
    - "x_position": scalar; the robot's x coordinate (m)
    - "observation": vector of 17 numbers (use "index" 0..16)
    >>> parse_entry("observation:17")
    Entry(key='observation', shape=(17,), description='')
    >>> from torchrl_nrt.transforms import condition_from_dict
    >>> cond = condition_from_dict({"key": "observation", "op": ">", "value": 1})
    >>> check_condition_keys(cond, entries, where="'a'")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    torchrl_nrt.generation.errors.AnswerError: 'a': entry 'observation' is a vector of 17 numbers; give an "index" ...
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from tensordict.utils import NestedKey

from torchrl_nrt.generation.errors import AnswerError, GenerationError
from torchrl_nrt.transforms.conditions import AllOf, AnyOf, Compare, Condition, NotOf

__all__ = ["Entry", "check_condition_keys", "describe_entries", "entries_from_spec", "parse_entry"]

#: entries the RM transforms write; a labeler must not read them
_RM_PREFIX = "rm_"


@dataclass(frozen=True)
class Entry:
    """One entry a labeler may read.

    Attributes:
        key: the tensordict key (a tuple for a nested key).
        shape: the entry's shape for one env (``()`` scalar, ``(n,)`` vector, ``None`` not known: then
            a condition may give an ``index`` or not, unchecked).
        description: what it holds, for the prompt.
    """

    key: NestedKey
    shape: tuple[int, ...] | None = ()
    description: str = ""

    def __post_init__(self) -> None:
        if self.shape is not None and (len(self.shape) > 1 or any(n < 1 for n in self.shape)):
            raise GenerationError(
                f"entry {self.key!r}: only scalars and vectors are supported, got shape {self.shape!r}"
            )

    @property
    def name(self) -> str:
        """The key as the JSON spec writes it: ``"x"``, or ``["group", "x"]`` for a nested key."""
        return self.key if isinstance(self.key, str) else json.dumps(list(self.key))

    @property
    def size(self) -> int | None:
        """The vector length, ``None`` for a scalar."""
        return self.shape[0] if self.shape else None

    @classmethod
    def of(cls, item: Entry | NestedKey) -> Entry:
        """``item`` as an entry; a plain key (from ``env.observation_spec.keys(True, True)``) has no known shape.

        Examples:
            >>> Entry.of("x_position")
            Entry(key='x_position', shape=None, description='')
            >>> Entry.of(("info", "x")).name
            '["info", "x"]'
        """
        if isinstance(item, Entry):
            return item
        if isinstance(item, str) or (isinstance(item, tuple) and all(isinstance(k, str) for k in item)):
            return cls(item, None)
        raise GenerationError(f"an entry is an Entry, a key or a tuple of keys, got {item!r}")


def parse_entry(text: str) -> Entry:
    """An entry from ``NAME[:SIZE][=DESCRIPTION]``, as the CLI's ``--key`` takes it.

    ``x_position=the robot's x (m)`` is a scalar, ``observation:17`` a vector; ``a/b`` is the nested
    key ``("a", "b")``.

    Raises:
        GenerationError: a malformed size or an empty name.
    """
    spec, _, description = text.partition("=")
    name, _, size = spec.partition(":")
    name = name.strip()
    if not name:
        raise GenerationError(f"an entry needs a name, got {text!r}")
    key: NestedKey = tuple(name.split("/")) if "/" in name else name
    if not size.strip():
        return Entry(key, (), description.strip())
    if not size.strip().isdigit() or int(size) < 1:
        raise GenerationError(f"the size in {text!r} must be a positive integer")
    return Entry(key, (int(size),), description.strip())


def entries_from_spec(spec: object, *, batch_dims: int = 0) -> list[Entry]:
    """The leaves of an env's observation spec (a torchrl ``Composite``) as entries.

    Entries whose name starts with ``rm_`` (written by the RM transforms) are left out, and so are
    entries with more than one per-env dimension (images).

    Args:
        spec: ``env.observation_spec``.
        batch_dims: the env's number of batch dims (``len(env.batch_size)``), stripped from shapes.

    Examples:
        >>> from torchrl.testing.mocking_classes import CountingEnv
        >>> entries_from_spec(CountingEnv().observation_spec)
        [Entry(key='observation', shape=(1,), description='')]
    """
    out = []
    for key in spec.keys(include_nested=True, leaves_only=True):  # type: ignore[attr-defined]
        last = key if isinstance(key, str) else key[-1]
        if last.startswith(_RM_PREFIX):
            continue
        shape = tuple(spec[key].shape[batch_dims:])  # type: ignore[index]
        if len(shape) <= 1:
            out.append(Entry(key, shape))
    return out


def describe_entries(entries: Sequence[Entry]) -> str:
    """One line per entry, for the prompt."""
    lines = []
    for e in entries:
        if e.shape is None:
            kind = 'scalar, or a vector read with "index"'
        elif e.size is None:
            kind = "scalar"
        else:
            kind = f'vector of {e.size} numbers (use "index" 0..{e.size - 1})'
        shown = json.dumps(e.key) if isinstance(e.key, str) else e.name
        lines.append(f"- {shown}: {kind}" + (f"; {e.description}" if e.description else ""))
    return "\n".join(lines)


def _normal(key: NestedKey) -> NestedKey:
    return key[0] if isinstance(key, tuple) and len(key) == 1 else key


def _leaves(cond: Condition) -> Iterable[Compare]:
    if isinstance(cond, Compare):
        yield cond
    elif isinstance(cond, (AllOf, AnyOf)):
        for c in cond.conditions:
            yield from _leaves(c)
    elif isinstance(cond, NotOf):
        yield from _leaves(cond.condition)


def check_condition_keys(cond: Condition, entries: Sequence[Entry], *, where: str) -> None:
    """Checks every comparison of ``cond`` against the available entries.

    Raises:
        AnswerError: naming ``where``, for an unknown entry, an ``index`` on a scalar, a vector read
            without an ``index``, or an index out of range.
    """
    known = {_normal(e.key): e for e in entries}
    for leaf in _leaves(cond):
        entry = known.get(_normal(leaf.key))
        if entry is None:
            names = [e.name for e in entries]
            raise AnswerError(f"{where}: unknown entry {leaf.key!r}; the labeler may read only {names!r}")
        if entry.shape is None:
            continue
        if entry.size is None and leaf.index is not None:
            raise AnswerError(f'{where}: entry {entry.name!r} is a scalar; remove "index" ({leaf.index!r})')
        if entry.size is not None:
            if leaf.index is None:
                raise AnswerError(
                    f"{where}: entry {entry.name!r} is a vector of {entry.size} numbers; "
                    f'give an "index" from 0 to {entry.size - 1}'
                )
            if not -entry.size <= leaf.index < entry.size:
                raise AnswerError(
                    f"{where}: index {leaf.index!r} is out of range for entry {entry.name!r} of {entry.size} numbers"
                )
