r"""A straightforward per-environment stepper, the way classic reward-machine libraries step.

It walks the edges of the current state in order with dict lookups and a cached formula
evaluation per ``(state, true propositions)``. It is the reference the compiled tensors are tested
and benchmarked against; use :meth:`RewardMachine.step` for real work.

Examples:
    >>> from torchrl_nrt import RewardMachine
    >>> rm = RewardMachine.from_text("0\n[1]\n(0, 1, 'a&!b', ConstantRewardFunction(1))")
    >>> ReferenceStepper(rm).step(0, frozenset({"a"}))
    (1, 0)
    >>> ReferenceStepper(rm).step(0, frozenset({"a", "b"}))
    (0, 1)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from torchrl_nrt.rm.machine import RewardMachine

__all__ = ["ReferenceStepper"]


class ReferenceStepper:
    """Steps one environment at a time with Python dicts; states and transitions as in the compiled machine.

    Args:
        rm: the machine.
    """

    def __init__(self, rm: RewardMachine) -> None:
        self.rm = rm
        self._out: dict[int, list[tuple[int, int]]] = {i: [] for i in range(len(rm.states))}
        for t, edge in enumerate(rm.edges):
            self._out[rm.state_index(edge.source)].append((t, rm.state_index(edge.target)))
        self._cache: dict[tuple[int, frozenset[str]], tuple[int, int]] = {}

    def step(self, u: int, true_props: frozenset[str]) -> tuple[int, int]:
        """``(next state index, transition id)`` from state index ``u`` when exactly ``true_props`` hold."""
        key = (u, true_props)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        result = (u, len(self.rm.edges) + u)  # no edge fired: stay
        for t, target in self._out[u]:
            formula = self.rm.edges[t].formula
            if formula.evaluate({p: p in true_props for p in formula.propositions}):
                result = (target, t)
                break
        self._cache[key] = result
        return result
