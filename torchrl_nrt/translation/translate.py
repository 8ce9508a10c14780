"""Translated reward tables (paper Eq. 7 and Eq. 9).

Given source potentials ``φ_x`` (per source state), a match ``g`` (target state → source state)
and the target machine, the target's table pays on every transition ``u → u'``:

* ``scale · (γ φ_x(g(u'))·(1 − terminated) − φ_x(g(u)))`` when both ``u`` and ``u'`` are mapped
  (Eq. 7: the source's potential-based reward, read through the map), and
* the target machine's own edge reward otherwise (Eq. 9).

The env's reward is added by :class:`~torchrl_nrt.transforms.RewardMachineReward` (Eq. 3).

Examples:
    >>> from torchrl_nrt.envs import load_rm
    >>> from torchrl_nrt.translation import match
    >>> from torchrl_nrt.translation.potentials import machine_values
    >>> src, tgt = load_rm("NChain-F"), load_rm("SparseHalfCheetah")
    >>> table = translate(machine_values(src, 0.9), match(src, tgt), tgt, gamma=0.9)
    >>> [round(v, 1) for v in table.potentials.tolist()]
    [590.5, 656.1, 729.0, 810.0, 900.0, 0.0]
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch

from torchrl_nrt.errors import RewardTableError
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.translation.matching import RMMatch
from torchrl_nrt.translation.potentials import Potentials

__all__ = ["translate"]


def translate(
    source: Potentials | Mapping[int, float],
    matched: RMMatch,
    target: RewardMachine,
    *,
    gamma: float,
    scale: float = 1.0,
) -> RewardTable:
    """The target's reward table from source potentials through ``matched`` (Eq. 7, Eq. 9).

    Args:
        source: source potentials (:class:`Potentials`, or source state id → potential).
        matched: a match from :func:`~torchrl_nrt.translation.match` (target → source states).
        target: the target machine.
        gamma: the shaping discount γ_R.
        scale: a factor on the translated potentials.

    Raises:
        RewardTableError: the map names an unknown state, a mapped source state has no potential
            (never visited by the source agent), or ``scale`` is not finite.
    """
    phi = source.as_dict() if isinstance(source, Potentials) else dict(source)
    if not math.isfinite(scale):
        raise RewardTableError(f"scale must be finite, got {scale!r}")
    unknown = sorted(set(matched.state_map) - set(target.states))
    if unknown:
        raise RewardTableError(f"the match names target states {unknown!r} that the target machine lacks")
    potentials = torch.zeros(len(target.states))
    mapped = torch.zeros(len(target.states), dtype=torch.bool)
    for i, state in enumerate(target.states):
        src = matched.state_map.get(state)
        if src is None:
            continue
        value = phi.get(src, math.nan)
        if math.isnan(value):
            raise RewardTableError(
                f"target state {state!r} maps to source state {src!r}, which has no potential "
                "(never visited by the source agent?)"
            )
        potentials[i] = scale * value
        mapped[i] = True
    own = RewardTable.from_machine(target).coefficients
    shaping = torch.zeros(target.num_transitions, dtype=torch.bool)
    for t in range(target.num_transitions):
        a, b = target.transition_endpoints(t)
        shaping[t] = bool(mapped[target.state_index(a)] and mapped[target.state_index(b)])
    coefficients = torch.where(shaping.unsqueeze(-1), torch.zeros_like(own), own)
    return RewardTable(coefficients, shaping, potentials, gamma)
