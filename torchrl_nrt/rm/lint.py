r"""Lints of a reward machine: structure that parses but is likely a mistake.

:func:`lint` returns :class:`Finding` objects, each naming the state, proposition and text line at
fault (``nrt check`` prints them; ``--strict`` makes them errors):

* ``unreachable-state``: no path from the initial state leads to the state;
* ``dead-end``: a reachable non-terminal state from which no terminal state can be reached (only on
  machines that have terminal states);
* ``terminal-never-entered``: a listed terminal state that no edge enters;
* ``single-use-proposition``: a proposition that occurs in one formula only, on a machine with
  more than one edge (often a typo: ``'!ee'`` where ``'!e'`` was meant makes ``ee`` a new name);
* ``unknown-proposition`` (an error): with ``propositions`` given (an env's labeler), a proposition
  of the machine that the labeler does not produce.

The graph questions are answered by networkx on :meth:`RewardMachine.to_networkx`.

Examples:
    >>> from torchrl_nrt import RewardMachine
    >>> text = "\n".join(["0", "[2, 4]", "(0, 0, '!a', ConstantRewardFunction(0))",
    ...     "(0, 1, 'a', ConstantRewardFunction(0))", "(1, 1, '!bb', ConstantRewardFunction(0))",
    ...     "(1, 2, 'b', ConstantRewardFunction(1))", "(3, 2, 'b', ConstantRewardFunction(1))"])
    >>> for finding in lint(RewardMachine.from_text(text, source="m.rm")):
    ...     print(finding)
    m.rm:7: state 3 is unreachable from the initial state 0 [unreachable-state]
    m.rm: state 4 is unreachable from the initial state 0 [unreachable-state]
    m.rm:2: terminal state 4 is listed but no edge enters it [terminal-never-entered]
    m.rm:5: proposition 'bb' occurs in one formula only (a typo?) [single-use-proposition]
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import networkx as nx

if TYPE_CHECKING:
    from torchrl_nrt.rm.machine import RewardMachine

__all__ = ["Finding", "lint"]


@dataclass(frozen=True)
class Finding:
    """One lint finding.

    Attributes:
        kind: ``unreachable-state``, ``dead-end``, ``terminal-never-entered``,
            ``single-use-proposition`` or ``unknown-proposition``.
        message: what is wrong, naming the state or proposition.
        source: the machine's source (its file path).
        line: the 1-based text line at fault (``None`` when built in code).
        state: the state concerned, if any.
        proposition: the proposition concerned, if any.
        error: an error even without ``--strict`` (an unknown proposition).
    """

    kind: str
    message: str
    source: str
    line: int | None = None
    state: int | None = None
    proposition: str | None = None
    error: bool = False

    def __str__(self) -> str:
        where = f"{self.source}:{self.line}" if self.line is not None else self.source
        return f"{where}: {self.message} [{self.kind}]"

    def to_json(self) -> dict[str, Any]:
        """The finding as a JSON-ready dict."""
        return asdict(self)


def _first_line(lines: Iterable[int | None]) -> int | None:
    known = [n for n in lines if n is not None]
    return min(known) if known else None


def lint(rm: RewardMachine, *, propositions: Iterable[str] | None = None) -> list[Finding]:
    """The findings of ``rm``, states first, then propositions.

    Args:
        rm: the machine.
        propositions: the propositions an env's labeler produces; a machine proposition outside
            them is an ``unknown-proposition`` error. ``None``: not checked.
    """
    graph = rm.to_networkx()
    source = rm.source
    findings: list[Finding] = []

    def state_line(state: int) -> int | None:
        return _first_line(e.line for e in rm.edges if state in (e.source, e.target))

    reachable = {rm.initial_state} | nx.descendants(graph, rm.initial_state)
    for state in rm.states:
        if state not in reachable:
            message = f"state {state} is unreachable from the initial state {rm.initial_state}"
            findings.append(Finding("unreachable-state", message, source, state_line(state), state=state))
    terminals = set(rm.terminal_states)
    if terminals:
        for state in rm.states:
            if state in reachable and state not in terminals and not terminals & nx.descendants(graph, state):
                message = f"state {state} is a dead end: no terminal state can be reached from it"
                findings.append(Finding("dead-end", message, source, state_line(state), state=state))
    for state in rm.terminal_states:
        if not any(e.target == state for e in rm.edges):
            message = f"terminal state {state} is listed but no edge enters it"
            findings.append(Finding("terminal-never-entered", message, source, rm.terminal_line, state=state))
    uses: dict[str, list[int | None]] = {}
    for edge in rm.edges:
        for name in edge.formula.propositions:
            uses.setdefault(name, []).append(edge.line)
    if len(rm.edges) > 1:
        for name in rm.propositions:
            if len(uses.get(name, [])) == 1:
                message = f"proposition {name!r} occurs in one formula only (a typo?)"
                findings.append(Finding("single-use-proposition", message, source, uses[name][0], proposition=name))
    if propositions is not None:
        known = set(propositions)
        for name in rm.propositions:
            if name not in known:
                message = f"proposition {name!r} is not produced by the labeler (it produces {sorted(known)!r})"
                line = _first_line(uses.get(name, []))
                findings.append(Finding("unknown-proposition", message, source, line, proposition=name, error=True))
    return findings
