"""Translated reward tables (paper Eq. 7 and Eq. 9), in two readings.

Given source potentials ``φ_x`` (per source state), a match ``g`` (target state → source state)
and the target machine, the target's table pays on every transition ``u → u'`` between mapped
states a potential term read through the map (Eq. 7), and the target machine's own edge reward
elsewhere (Eq. 9). The env's reward is added by
:class:`~torchrl_nrt.transforms.RewardMachineReward` (Eq. 3).

``shaping="paper"`` is Eq. 7 as printed: ``scale · (γ_R φ_x(g(u'))·(1 − terminated) − φ_x(g(u)))``
with γ_R the source's discount. It is policy-invariant when γ_R equals the agent's γ, and on
sparse MuJoCo it does not learn (docs/shaping_study.md): the per-step term ``(γ_R − 1)·φ`` grows
with every checkpoint passed.

``shaping="progress"`` keeps the source's *ordering* of states and turns it into progress
milestones (docs/shaping_study.md gives the measurements behind each choice):

* offset: ``φ ← φ − min φ`` over the inner states (``φ(u0)`` on a chain that starts at its lowest
  state), so potentials are non-negative and the start of a chain has potential 0: no per-step
  drift before the first checkpoint, and no state whose stay pays ``(1 − γ_R)·|φ|``;
* accepting terminals take the largest potential of the mapped non-terminal states (Eq. 5 gives
  terminals 0, which would take all progress back at the goal); failing terminals the smallest;
* unmapped inner states (a homomorphic match of a longer target chain skips some) take potentials
  interpolated by position on the target's paths between their nearest mapped neighbours, so
  every checkpoint of a denser target machine pays its share;
* scale: the potentials span ``fraction ·`` the target machine's largest constant edge reward
  (the task reward, e.g. 1000 at the goal), times ``scale``;
* ``terminal_potential="keep"``: an episode ends (goal, failure, truncation) without taking the
  progress back (``terminal_potential="zero"``, Eq. 7's, takes it back on termination);
* failure penalty: a step the env terminates outside the machine's terminal states (Hopper or
  Ant falling over) pays ``−failure ·`` the task reward (``failure=0.1``: −100 against 1000 at
  the goal; :meth:`RewardTable.with_failure_penalty`): the sparse robot tasks drop the env's alive
  reward, and with "keep" a fall would cost nothing. A step into a *failing* terminal state (the
  trap of MiniworldSignWithTrap: a terminal the task pays nothing for) pays it too, as a constant
  reward on those edges (failing terminals take the smallest potential, ``φ(u0)``). Tasks that
  never end outside their accepting states (HalfCheetah, NChain, Sign) are unaffected;
* γ_R = 1 when the target machine has no cycle between distinct states (the sparse MuJoCo
  chains): passing a checkpoint pays ``φ(u') − φ(u)`` once. A machine with cycles (NChain, where
  the agent can step back) would let an agent with discount γ < 1 earn by going back and forth
  (``Δ − γ^k Δ > 0`` per round trip), so there γ_R defaults to the agent's γ (``agent_gamma``),
  under which no round trip pays (all potentials are non-negative).

``shaping="auto"`` (the default) is ``"progress"`` on a target machine without cycles between
distinct states and ``"paper"`` (γ_R = the source's γ unless ``gamma`` is given) on one with
cycles (the measurements behind it: docs/shaping_study.md, section 4).

Examples:
    >>> from torchrl_nrt.envs import load_rm
    >>> from torchrl_nrt.translation import match
    >>> from torchrl_nrt.translation.potentials import machine_values
    >>> src, tgt = load_rm("NChain-F"), load_rm("SparseHalfCheetah")
    >>> paper = translate(machine_values(src, 0.9), match(src, tgt), tgt, gamma=0.9, shaping="paper")
    >>> [round(v, 1) for v in paper.potentials.tolist()]
    [590.5, 656.1, 729.0, 810.0, 900.0, 0.0]
    >>> progress = translate(machine_values(src, 0.9), match(src, tgt), tgt)  # an acyclic chain: γ_R = 1
    >>> [round(v, 1) for v in progress.potentials.tolist()], progress.gamma, progress.terminal_potential
    ([0.0, 106.0, 223.8, 354.6, 500.0, 500.0], 1.0, 'keep')
    >>> progress.failure_penalty, paper.failure_penalty
    (100.0, 0.0)
"""


from __future__ import annotations

import math
from collections.abc import Mapping

import networkx as nx
import torch

from torchrl_nrt.errors import RewardTableError
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.rm.reward_table import TERMINAL_POTENTIALS, RewardTable
from torchrl_nrt.translation.matching import RMMatch, state_kinds, transition_graph
from torchrl_nrt.translation.potentials import Potentials

__all__ = ["SHAPINGS", "translate"]

SHAPINGS = ("auto", "progress", "paper")


def translate(
    source: Potentials | Mapping[int, float],
    matched: RMMatch,
    target: RewardMachine,
    *,
    gamma: float | None = None,
    scale: float = 1.0,
    shaping: str = "auto",
    fraction: float = 0.5,
    agent_gamma: float | None = None,
    source_gamma: float | None = None,
    failure: float = 0.1,
    terminal_potential: str | None = None,
) -> RewardTable:
    """The target's reward table from source potentials through ``matched`` (Eq. 7, Eq. 9).

    Args:
        source: source potentials (:class:`Potentials`, or source state id → potential).
        matched: a match from :func:`~torchrl_nrt.translation.match` (target → source states).
        target: the target machine.
        gamma: the shaping discount γ_R; ``None``: for ``"progress"`` 1.0 on a target machine without
            cycles and ``agent_gamma`` on one with cycles; for ``"paper"`` the source's γ
            (``source_gamma``, or ``source.gamma``; required when neither is known).
        scale: a factor on the translated potentials.
        shaping: ``"auto"`` (default), ``"progress"`` or ``"paper"`` (see the module docstring).
        fraction: ``"progress"`` only: the potentials' span as a share of the target machine's
            largest constant edge reward (ignored when the machine pays no positive constant).
        agent_gamma: the learning agent's discount, the ``"progress"`` γ_R on machines with cycles.
        source_gamma: the source's discount, the ``"paper"`` γ_R when ``gamma`` is ``None`` (read
            from ``source`` when it is a :class:`Potentials`).
        failure: ``"progress"`` only: the failure penalty as a share of the task reward (0: none),
            paid on a step the env terminates outside the machine's terminal states and on a step into a
            failing terminal state.
        terminal_potential: ``"keep"`` (φ(u') also on termination) or ``"zero"`` (φ = 0 on termination,
            Eq. 7); ``None``: ``"keep"`` for ``"progress"``, ``"zero"`` for ``"paper"``.

    Raises:
        RewardTableError: the map names an unknown state, a mapped source state has no potential
            (never visited by the source agent), ``scale`` or ``fraction`` is not finite, ``shaping``
            is unknown, ``"paper"`` is asked for without ``gamma``, ``"progress"`` on a machine with
            cycles gets neither ``gamma`` nor ``agent_gamma``, ``failure`` is negative or not finite, or
            ``terminal_potential`` is not one of ``"keep"`` and ``"zero"``.
    """
    phi = source.as_dict() if isinstance(source, Potentials) else dict(source)
    if shaping not in SHAPINGS:
        raise RewardTableError(f"shaping must be one of {SHAPINGS!r}, got {shaping!r}")
    if not math.isfinite(scale):
        raise RewardTableError(f"scale must be finite, got {scale!r}")
    if not (math.isfinite(fraction) and fraction > 0):
        raise RewardTableError(f"fraction must be a positive number, got {fraction!r}")
    if not (math.isfinite(failure) and failure >= 0):
        raise RewardTableError(f"failure must be a finite number >= 0, got {failure!r}")
    if terminal_potential is not None and terminal_potential not in TERMINAL_POTENTIALS:
        raise RewardTableError(
            f"terminal_potential must be one of {TERMINAL_POTENTIALS!r} or None, got {terminal_potential!r}"
        )
    if shaping == "auto":
        shaping = "progress" if nx.is_directed_acyclic_graph(transition_graph(target)) else "paper"
    end = terminal_potential or ("zero" if shaping == "paper" else "keep")
    if shaping == "paper" and gamma is None:
        gamma = source_gamma if source_gamma is not None else getattr(source, "gamma", None)
        if gamma is None:
            raise RewardTableError("shaping='paper' needs gamma (the source's discount, to follow the paper)")
    unknown = sorted(set(matched.state_map) - set(target.states))
    if unknown:
        raise RewardTableError(f"the match names target states {unknown!r} that the target machine lacks")
    raw = _mapped_potentials(phi, matched, target)
    if shaping == "paper":
        values = {s: scale * v for s, v in raw.items()}
        coefficients, shaping_mask = _shaped_transitions(target, values)
        return RewardTable(coefficients, shaping_mask, _as_tensor(values, target), float(gamma), end)  # type: ignore[arg-type]
    values = _interpolate_unmapped(_progress_potentials(raw, target, fraction), target)
    values = {s: scale * v for s, v in values.items()}
    coefficients, shaping_mask = _shaped_transitions(target, values)
    if gamma is None:
        gamma = _progress_gamma(target, agent_gamma)
    penalty = failure * _task_reward(target)
    coefficients[_into_failing(target), 0] -= penalty
    table = RewardTable(coefficients, shaping_mask, _as_tensor(values, target), gamma, end)
    return table.with_failure_penalty(target, penalty) if penalty > 0 else table


def _shaped_transitions(target: RewardMachine, values: Mapping[int, float]) -> tuple[torch.Tensor, torch.Tensor]:
    """The target's own edge coefficients, zeroed on shaped transitions, and the ``[T]`` shaped mask.

    A transition is shaped when both its ends have a potential; the others keep the target
    machine's own edge reward (Eq. 9).
    """
    own = RewardTable.from_machine(target).coefficients
    mask = torch.tensor(
        [all(s in values for s in target.transition_endpoints(t)) for t in range(target.num_transitions)],
        dtype=torch.bool,
    )
    return torch.where(mask.unsqueeze(-1), torch.zeros_like(own), own), mask


def _interpolate_unmapped(values: Mapping[int, float], target: RewardMachine) -> dict[int, float]:
    """``values`` with a potential for every unmapped inner state, interpolated along the target's paths.

    An unmapped non-terminal state ``s`` reachable from a state with a potential takes
    ``φ(a) + (φ(d) − φ(a)) · k / (k + m)``: ``a`` the nearest state before it with a potential (``k``
    edges away), ``d`` the nearest after it (``m`` edges; the accepting state counts), by shortest
    paths of the target's transition graph. With no such ``d`` it keeps ``φ(a)``; with no ``a`` it
    takes the smallest potential. So on a chain whose checkpoints the match skips, each checkpoint
    still pays its share of the progress between its mapped neighbours.
    """
    kinds = state_kinds(target)
    graph = transition_graph(target)
    out = dict(values)
    known = set(values)
    if not known:
        return out
    bottom = min(values.values())
    for state in target.states:
        if state in known or kinds[state] in ("accepting", "failing"):
            continue
        before = nx.single_source_shortest_path_length(graph.reverse(copy=False), state)
        after = nx.single_source_shortest_path_length(graph, state)
        prev = min(((k, -values[u]) for u, k in before.items() if u in known and kinds[u] != "failing"), default=None)
        nxt = min(((m, values[d]) for d, m in after.items() if d in known and kinds[d] != "failing"), default=None)
        low = -prev[1] if prev is not None else bottom
        if nxt is None or prev is None:
            out[state] = low
            continue
        k, m = prev[0], nxt[0]
        out[state] = low + (nxt[1] - low) * k / (k + m)
    return out


def _into_failing(target: RewardMachine) -> torch.Tensor:
    """``[T]`` bool: the transitions from another state into a failing terminal state (a trap)."""
    kinds = state_kinds(target)
    ends = [target.transition_endpoints(t) for t in range(target.num_transitions)]
    return torch.tensor([a != b and kinds[b] == "failing" for a, b in ends], dtype=torch.bool)


def _task_reward(target: RewardMachine) -> float:
    """The target machine's largest constant edge reward (the task reward, e.g. 1000 at the goal), or 0."""
    return max((e.reward.coefficients[0] for e in target.edges), default=0.0)


def _progress_gamma(target: RewardMachine, agent_gamma: float | None) -> float:
    """1.0 on a machine without cycles between distinct states, else the agent's γ."""
    if nx.is_directed_acyclic_graph(transition_graph(target)):
        return 1.0
    if agent_gamma is None:
        raise RewardTableError(
            "the target machine has cycles between distinct states, where progress shaping with γ_R = 1 "
            "pays for going back and forth: pass agent_gamma (the learner's discount) or gamma"
        )
    return float(agent_gamma)


def _mapped_potentials(phi: Mapping[int, float], matched: RMMatch, target: RewardMachine) -> dict[int, float]:
    """Target state → the source potential of its image, for every mapped target state."""
    out: dict[int, float] = {}
    for state in target.states:
        src = matched.state_map.get(state)
        if src is None:
            continue
        value = phi.get(src, math.nan)
        if math.isnan(value):
            raise RewardTableError(
                f"target state {state!r} maps to source state {src!r}, which has no potential "
                "(never visited by the source agent?)"
            )
        out[state] = float(value)
    return out


def _progress_potentials(raw: Mapping[int, float], target: RewardMachine, fraction: float) -> dict[int, float]:
    """Offset to min φ = 0, terminals set from the inner states, span fitted to the task reward."""
    kinds = state_kinds(target)
    inner = {s: v for s, v in raw.items() if kinds[s] in ("initial", "inner")}
    if not inner:
        return {s: 0.0 for s in raw}
    base = min(inner.values())  # φ(u0) on the monotone chains; on NChain the far-wrong end
    shifted = {s: v - base for s, v in inner.items()}
    top, bottom = max(shifted.values()), min(shifted.values())
    for s in raw:
        if kinds[s] == "accepting":
            shifted[s] = top
        elif kinds[s] == "failing":
            shifted[s] = bottom
    task = _task_reward(target)
    span = top - bottom
    factor = fraction * task / span if task > 0 and span > 0 else 1.0
    return {s: factor * v for s, v in shifted.items()}


def _as_tensor(values: Mapping[int, float], target: RewardMachine) -> torch.Tensor:
    """A ``[U]`` potential vector in state-index order (0 for unmapped states)."""
    return torch.tensor([values.get(s, 0.0) for s in target.states], dtype=torch.float32)
