"""Reward functions on reward-machine edges, as the Toro Icarte text format names them.

Each is linear in the env's reward terms, so a machine compiles to a coefficient table
``(constant, control, forward)`` per edge:

============================  =====================================================
text                          reward
============================  =====================================================
``ConstantRewardFunction(c)`` ``c``
``RewardControl()``           the env's control term (``reward_ctrl``, usually ≤ 0)
``RewardForward()``           forward term + control term
``RewardBackwards()``         −forward term + control term
============================  =====================================================

Examples:
    >>> parse_reward_function("ConstantRewardFunction", "-0.67")
    ConstantReward(value=-0.67)
    >>> RewardForward().coefficients
    (0.0, 1.0, 1.0)
    >>> RewardBackwards().to_text()
    'RewardBackwards()'
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from torchrl_nrt.errors import RewardMachineError

__all__ = [
    "ConstantReward",
    "RewardBackwards",
    "RewardControl",
    "RewardForward",
    "RewardFunction",
    "parse_reward_function",
]


@dataclass(frozen=True)
class ConstantReward:
    """``ConstantRewardFunction(value)``."""

    value: float

    @property
    def coefficients(self) -> tuple[float, float, float]:
        """``(constant, control, forward)`` coefficients."""
        return (self.value, 0.0, 0.0)

    def to_text(self) -> str:
        """The text-format spelling."""
        return f"ConstantRewardFunction({self.value!r})"


@dataclass(frozen=True)
class RewardControl:
    """``RewardControl()``: the env's control term."""

    @property
    def coefficients(self) -> tuple[float, float, float]:
        """``(constant, control, forward)`` coefficients."""
        return (0.0, 1.0, 0.0)

    def to_text(self) -> str:
        """The text-format spelling."""
        return "RewardControl()"


@dataclass(frozen=True)
class RewardForward:
    """``RewardForward()``: forward term plus control term."""

    @property
    def coefficients(self) -> tuple[float, float, float]:
        """``(constant, control, forward)`` coefficients."""
        return (0.0, 1.0, 1.0)

    def to_text(self) -> str:
        """The text-format spelling."""
        return "RewardForward()"


@dataclass(frozen=True)
class RewardBackwards:
    """``RewardBackwards()``: minus the forward term, plus the control term."""

    @property
    def coefficients(self) -> tuple[float, float, float]:
        """``(constant, control, forward)`` coefficients."""
        return (0.0, 1.0, -1.0)

    def to_text(self) -> str:
        """The text-format spelling."""
        return "RewardBackwards()"


RewardFunction = ConstantReward | RewardControl | RewardForward | RewardBackwards

_NO_ARGS = {"RewardControl": RewardControl, "RewardForward": RewardForward, "RewardBackwards": RewardBackwards}
KNOWN_REWARD_FUNCTIONS = ("ConstantRewardFunction", *_NO_ARGS)


def parse_reward_function(name: str, args: str) -> RewardFunction:
    """Builds the reward function ``name(args)`` from its text-format spelling.

    Args:
        name: ``ConstantRewardFunction``, ``RewardControl``, ``RewardForward`` or ``RewardBackwards``.
        args: the text between the parentheses.

    Raises:
        RewardMachineError: on an unknown name, a wrong number of arguments or a non-numeric constant.
    """
    args = args.strip()
    if name == "ConstantRewardFunction":
        try:
            value = float(args)
        except ValueError:
            raise RewardMachineError(f"ConstantRewardFunction takes one number, got {args!r}") from None
        if not math.isfinite(value):
            raise RewardMachineError(f"ConstantRewardFunction takes a finite number, got {args!r}")
        return ConstantReward(value)
    if name in _NO_ARGS:
        if args:
            raise RewardMachineError(f"{name}() takes no arguments, got {args!r}")
        return _NO_ARGS[name]()
    raise RewardMachineError(f"unknown reward function {name!r}; known: {', '.join(KNOWN_REWARD_FUNCTIONS)}")
