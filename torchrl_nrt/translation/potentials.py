"""Potentials of reward-machine states: the record, and exact values of the machine alone.

Sign convention (paper Eq. 4–5): a state's potential grows with the value of being in it,
``φ(u) = E[V(s, u) | u]``; the shaping term is ``γ_R φ(u') − φ(u)``. (Toro Icarte's code uses
``−V``; we do not.)

* :class:`Potentials`: one value per machine state, NaN where there is no estimate.
* :func:`machine_values`: value iteration over the machine alone (the agent may fire any edge of
  its state): ``V(u) = max_e [r_e + γ V(u_e)]``, ``V = 0`` at terminal states; non-constant edge
  rewards (``RewardControl()``…) count as 0.

Potentials estimated from TorchRL data and envs (Eq. 5, and exact product values) are in
:mod:`torchrl_nrt.translation.estimates`; this module needs neither TorchRL nor tensordict.

Examples:
    >>> from torchrl_nrt.envs import load_rm
    >>> rm = load_rm("NChain-F")
    >>> [round(v, 3) for v in machine_values(rm, gamma=0.9).values.tolist()]
    [590.49, 656.1, 729.0, 810.0, 900.0, 1000.0, 0.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.rm.reward_functions import ConstantReward

__all__ = ["Potentials", "machine_values"]


@dataclass(frozen=True)
class Potentials:
    """One potential per state of ``rm`` (state-index order).

    Attributes:
        rm: the machine.
        values: float ``[len(rm.states)]``; NaN for states never visited.
        counts: how many samples each value averages (``None`` for exact values).
        gamma: the discount the values were computed with.
    """

    rm: RewardMachine
    values: torch.Tensor
    counts: torch.Tensor | None
    gamma: float

    @property
    def unvisited(self) -> list[int]:
        """States with no estimate (NaN)."""
        return [s for s, v in zip(self.rm.states, self.values.tolist(), strict=True) if math.isnan(v)]

    def as_dict(self) -> dict[int, float]:
        """State id → potential."""
        return dict(zip(self.rm.states, self.values.tolist(), strict=True))


def machine_values(rm: RewardMachine, gamma: float, *, tol: float = 1e-9, max_iterations: int = 10_000) -> Potentials:
    """Value iteration over the machine alone (see the module docstring)."""
    check_gamma(gamma)
    index = {s: i for i, s in enumerate(rm.states)}
    v = [0.0] * len(rm.states)
    for _ in range(max_iterations):
        new = list(v)
        for i, s in enumerate(rm.states):
            if s in rm.terminal_states:
                continue
            options = [
                (e.reward.value if isinstance(e.reward, ConstantReward) else 0.0) + gamma * v[index[e.target]]
                for e in rm.edges
                if e.source == s
            ]
            new[i] = max(options, default=0.0)
        if max(abs(a - b) for a, b in zip(new, v, strict=True)) < tol:
            v = new
            break
        v = new
    return Potentials(rm, torch.tensor(v, dtype=torch.float32), None, gamma)


def check_gamma(gamma: float) -> None:
    """Raises :class:`~torchrl_nrt.errors.NRTError` unless ``0 <= gamma < 1`` (value iteration converges)."""
    if not 0.0 <= gamma < 1.0:
        raise NRTError(f"value iteration needs 0 <= gamma < 1, got {gamma!r}")
