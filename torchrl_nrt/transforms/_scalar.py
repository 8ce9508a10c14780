"""The single-env fast path of :class:`~torchrl_nrt.transforms.RewardMachineStack`.

With one env on the CPU (``GymEnv`` and friends, batch size ``[]``) every tensor op of the
stack's step costs its dispatch (a few µs) for one number. This module holds the same tables as
Python lists, so one step is a few list lookups and float operations; the stack converts at the
edges (one ``.item()`` per entry read, one tensor per entry written). The results equal the
tensor path's (tested on random label streams), which the stack uses for every other batch
shape and device.

Hand-written rather than ``torch.compile``: a compiled graph's call overhead is itself tens of
µs, the size of the whole step here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torchrl_nrt.rm.compiled import CompiledRewardMachine
from torchrl_nrt.rm.reward_table import RewardTable

__all__ = ["ScalarStep", "ScalarTables"]


@dataclass(frozen=True)
class ScalarStep:
    """One step's results: next state, transition id, whether the next state is terminal."""

    u_next: int
    transition: int
    ended: bool


class ScalarTables:
    """A compiled machine's table mode (and optionally a reward table) as Python lists.

    Args:
        compiled: the machine, in table mode (``compiled.mode == "table"``).
        table: the reward table, or ``None``.

    Raises:
        ValueError: ``compiled`` is in clause mode (too many propositions for a full table).
    """

    def __init__(self, compiled: CompiledRewardMachine, table: RewardTable | None = None) -> None:
        if compiled.mode != "table":
            raise ValueError("ScalarTables needs a machine compiled in table mode")
        self.next_table: list[list[int]] = compiled.next_table.tolist()
        self.target: list[int] = compiled.transition_target.tolist()
        self.terminal: list[bool] = compiled.terminal.tolist()
        self.powers = np.asarray(compiled.powers.tolist(), dtype=np.int64)
        self.table = table
        if table is not None:
            self.constant: list[float] = table.constant_coef.tolist()
            self.control: list[float] = table.control_coef.tolist()
            self.forward: list[float] = table.forward_coef.tolist()
            self.shaping: list[float] = table.shaping_weight.tolist()
            self.potentials: list[float] = table.potentials.tolist()
            self.gamma = table.gamma
            self.zero_on_termination = table.terminal_potential == "zero"
            self.any_shaping = bool(table.shaping.any())

    def step(self, u: int, labels: np.ndarray) -> ScalarStep:
        """The transition from state index ``u`` on one bool label vector."""
        bits = int(labels @ self.powers) if labels.size else 0
        transition = self.next_table[u][bits]
        u_next = self.target[transition]
        return ScalarStep(u_next, transition, self.terminal[u_next])

    def reward(self, u: int, step: ScalarStep, terminated: bool, control: float, forward: float) -> float:
        """The table's reward of ``step`` (see :meth:`RewardTable.reward`)."""
        t = step.transition
        out = self.constant[t] + self.control[t] * control + self.forward[t] * forward
        if self.any_shaping and self.shaping[t]:
            nxt = 0.0 if (terminated and self.zero_on_termination) else self.potentials[step.u_next]
            out += self.gamma * nxt - self.potentials[u]
        return out
