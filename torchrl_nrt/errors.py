"""Typed errors of :mod:`torchrl_nrt`.

Every error the package raises on bad input derives from :class:`NRTError`, itself a
:class:`ValueError`, so ``except ValueError`` still catches them. Messages name the file and line,
the key or the class at fault, with the offending values quoted by ``!r``.

Examples:
    >>> from torchrl_nrt.errors import NRTError, RewardMachineSyntaxError
    >>> err = RewardMachineSyntaxError("expected '(u1, u2, formula, reward)'", line=3, source="m.rm", text="(0, 1)")
    >>> print(err)
    m.rm:3: expected '(u1, u2, formula, reward)': '(0, 1)'
    >>> isinstance(err, NRTError) and isinstance(err, ValueError)
    True
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from tensordict import TensorDictBase
    from tensordict.utils import NestedKey

__all__ = [
    "FormulaSyntaxError",
    "LabelError",
    "MissingEntryError",
    "NRTError",
    "OverlappingEdgesError",
    "OverlappingEdgesWarning",
    "RewardMachineError",
    "RewardMachineSyntaxError",
    "RewardTableError",
    "UnknownPropositionError",
    "require_entry",
]


class NRTError(ValueError):
    """Base class of every error raised by :mod:`torchrl_nrt` on bad input."""


class RewardMachineError(NRTError):
    """A reward machine is malformed: bad structure, bad text, bad formula."""


class RewardMachineSyntaxError(RewardMachineError):
    """A line of a reward-machine text could not be read.

    Args:
        message: what is wrong.
        line: 1-based line number in the source text, if known.
        source: the file name (or ``"<text>"``).
        text: the offending line, quoted in the message.
    """

    def __init__(
        self, message: str, *, line: int | None = None, source: str = "<text>", text: str | None = None
    ) -> None:
        self.message = message
        self.line = line
        self.source = source
        self.text = text
        where = f"{source}:{line}" if line is not None else source
        suffix = f": {text!r}" if text is not None else ""
        super().__init__(f"{where}: {message}{suffix}")


class FormulaSyntaxError(RewardMachineError):
    """A propositional formula could not be parsed.

    Args:
        message: what is wrong.
        formula: the formula text.
        position: 0-based character offset of the problem in ``formula``.
    """

    def __init__(self, message: str, *, formula: str, position: int | None = None) -> None:
        self.message = message
        self.formula = formula
        self.position = position
        at = f" at column {position}" if position is not None else ""
        super().__init__(f"{message}{at} in formula {formula!r}")


class OverlappingEdgesError(RewardMachineError):
    """Two edges leaving one state can fire on the same label vector (raised with ``strict=True``)."""


class OverlappingEdgesWarning(UserWarning):
    """Two edges leaving one state can fire on the same label vector; the earlier line wins."""


class UnknownPropositionError(NRTError):
    """A proposition name is not one of the machine's (or a labeler's) propositions."""


class LabelError(NRTError):
    """A label tensor has the wrong width, dtype or shape."""


class MissingEntryError(NRTError, KeyError):
    """An entry a transform needs is absent from the tensordict or the env specs."""

    def __str__(self) -> str:  # KeyError would quote the whole message again
        return str(self.args[0])


def require_entry(tensordict: TensorDictBase, key: NestedKey, owner: str, hint: str = "") -> Any:
    """``tensordict[key]``, or a :class:`MissingEntryError` naming the key, its reader ``owner`` and what is there.

    Examples:
        >>> from tensordict import TensorDict
        >>> require_entry(TensorDict({"a": 1}), "b", "MyTransform", "; write it first")
        Traceback (most recent call last):
        ...
        torchrl_nrt.errors.MissingEntryError: MyTransform needs the entry 'b', which is missing; present: ['a']; write it first
    """  # noqa: E501
    value = tensordict.get(key, None)
    if value is None:
        keys = sorted(str(k) for k in tensordict.keys(include_nested=True, leaves_only=True))
        raise MissingEntryError(f"{owner} needs the entry {key!r}, which is missing; present: {keys!r}{hint}")
    return value


class RewardTableError(NRTError):
    """A reward table does not fit its machine (sizes, gamma, potentials)."""
