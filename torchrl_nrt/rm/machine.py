"""The reward-machine model: :class:`RewardMachine`.

Semantics (decided in the project's design):

* **States** are non-negative integers; :attr:`RewardMachine.states` lists every state (terminals
  included) sorted, and a *state index* is a position in that tuple. Tensors carry state indices.
* **Propositions** are ordered (sorted names unless declared); that order is the bit order of the
  label vector.
* **Several edges** between the same pair are allowed (keyed by formula). **Terminal states stay
  distinct**: an accepting goal and a failing trap are different states. No edge may leave a
  terminal state, and the initial state may not be terminal.
* **Overlapping edges**: when two edges leaving one state fire on the same label vector, the
  earlier line wins. Each overlap is reported as an :class:`~torchrl_nrt.errors.OverlappingEdgesWarning`
  naming the state, both formulas and a witness; ``strict=True`` makes it an error. Propositions
  declared mutually exclusive (``exclusive=[("a", "c")]``) never hold together, which removes
  overlaps that cannot happen.
* **No edge fires**: the machine stays where it is with reward 0 (``no_match="stay"``, the default).
  ``no_match="error"`` instead requires, at load time, that the edges leaving each non-terminal state
  cover every label vector, and raises with a witness that none covers.

Examples:
    >>> rm = RewardMachine.from_text('''
    ... 0 # initial state
    ... [2] # terminal states
    ... (0, 0, '!a', ConstantRewardFunction(0))
    ... (0, 1, 'a', ConstantRewardFunction(0))
    ... (1, 1, '!b', ConstantRewardFunction(0))
    ... (1, 2, 'b', ConstantRewardFunction(1))
    ... ''')
    >>> rm.states, rm.initial_state, rm.terminal_states, rm.propositions
    ((0, 1, 2), 0, (2,), ('a', 'b'))
    >>> import torch
    >>> rm.next_state(torch.tensor([0, 1, 1]), torch.tensor([[True, False], [False, False], [False, True]]))
    tensor([1, 1, 2])
    >>> RewardMachine.from_text(rm.to_text()) == rm
    True
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import torch
from torch import nn

from torchrl_nrt.errors import (
    OverlappingEdgesError,
    OverlappingEdgesWarning,
    RewardMachineError,
    RewardMachineSyntaxError,
    UnknownPropositionError,
)
from torchrl_nrt.rm.compiled import DEFAULT_MAX_TABLE_BITS, CompiledRewardMachine
from torchrl_nrt.rm.formula import And, Clause, Formula, Not, Or
from torchrl_nrt.rm.reward_functions import ConstantReward
from torchrl_nrt.rm.text_format import Edge, dump_text, parse_text

if TYPE_CHECKING:
    import networkx as nx

    from torchrl_nrt.rm.lint import Finding

__all__ = ["Overlap", "RewardMachine"]

NoMatch = Literal["stay", "error"]


@dataclass(frozen=True)
class Overlap:
    """Two edges leaving ``state`` that fire together on ``witness`` (the earlier, ``first``, wins)."""

    state: int
    first: Edge
    second: Edge
    witness: dict[str, bool]

    def describe(self, source: str) -> str:
        """A one-line description naming both lines, both formulas and the witness."""
        true = sorted(p for p, v in self.witness.items() if v)
        shown = "{" + ", ".join(true) + "}" if true else "{} (no proposition true)"
        return (
            f"{source}:{self.second.line}: edges leaving state {self.state} overlap: "
            f"{self.first.formula.to_text()!r} (line {self.first.line}) and {self.second.formula.to_text()!r} "
            f"(line {self.second.line}) both fire when exactly {shown} hold; the earlier line wins"
        )


def _compatible(a: Clause, b: Clause, groups: Sequence[frozenset[str]]) -> Clause | None:
    pos, neg = a[0] | b[0], a[1] | b[1]
    if pos & neg or any(len(pos & g) > 1 for g in groups):
        return None
    return pos, neg


class RewardMachine:
    """A reward machine: states, an initial state, terminal states and formula-labelled edges.

    Args:
        initial_state: the initial state.
        terminal_states: the terminal states (empty for a continuing task).
        edges: the edges, in priority order (the earlier edge wins an overlap).

    Keyword Args:
        propositions: the proposition order (label bit order); default: the sorted names the formulas
            use. Declared propositions may include names no formula uses.
        exclusive: groups of propositions that never hold together (at most one of each group is true).
        strict: raise :class:`~torchrl_nrt.errors.OverlappingEdgesError` on overlapping edges instead of warning.
        no_match: ``"stay"`` (default) or ``"error"``, see the module docstring.
        source: a name for messages (the file path).
        initial_line, terminal_line: 1-based lines of the initial and terminal declarations, for messages.

    Raises:
        RewardMachineSyntaxError: the initial state is terminal, or an edge leaves a terminal state.
        UnknownPropositionError: a formula or an exclusive group names an undeclared proposition.
        OverlappingEdgesError: with ``strict=True``, two edges of one state overlap.
        RewardMachineError: with ``no_match="error"``, some label vector fires no edge of a state.
    """

    def __init__(
        self,
        initial_state: int,
        terminal_states: Iterable[int],
        edges: Iterable[Edge],
        *,
        propositions: Sequence[str] | None = None,
        exclusive: Iterable[Iterable[str]] = (),
        strict: bool = False,
        no_match: NoMatch = "stay",
        source: str = "<code>",
        initial_line: int | None = None,
        terminal_line: int | None = None,
    ) -> None:
        self._initial = int(initial_state)
        self._terminals = tuple(sorted(set(int(t) for t in terminal_states)))
        self._edges = tuple(edges)
        self.source = source
        self.terminal_line = terminal_line  # for the lints' messages
        if no_match not in ("stay", "error"):
            raise RewardMachineError(f"no_match must be 'stay' or 'error', got {no_match!r}")
        self.no_match: NoMatch = no_match
        states = {self._initial, *self._terminals}
        for edge in self._edges:
            states.update((edge.source, edge.target))
        self._states = tuple(sorted(states))
        self._index = {s: i for i, s in enumerate(self._states)}
        self._check_structure(initial_line)
        self._propositions = self._resolve_propositions(propositions)
        self._exclusive = self._resolve_exclusive(exclusive)
        self._compiled: dict[tuple[torch.device, int], CompiledRewardMachine] = {}
        self._reward_tables: dict[torch.device, nn.Module] = {}
        self._report_overlaps(strict)
        if no_match == "error":
            self._check_complete()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_text(
        cls,
        text: str,
        *,
        source: str = "<text>",
        propositions: Sequence[str] | None = None,
        exclusive: Iterable[Iterable[str]] = (),
        strict: bool = False,
        no_match: NoMatch = "stay",
    ) -> RewardMachine:
        """Reads a machine in the Toro Icarte text format (see :mod:`torchrl_nrt.rm.text_format`).

        Raises:
            RewardMachineSyntaxError: naming ``source:line`` for a malformed line, an unbalanced
                parenthesis, an unknown reward function, an edge from a terminal state or a terminal
                initial state.
        """
        raw = parse_text(text, source=source)
        return cls(
            raw.initial_state,
            raw.terminal_states,
            raw.edges,
            propositions=propositions,
            exclusive=exclusive,
            strict=strict,
            no_match=no_match,
            source=source,
            initial_line=raw.initial_line,
            terminal_line=raw.terminal_line,
        )

    @classmethod
    def from_file(cls, path: str | PathLike[str], **kwargs: object) -> RewardMachine:
        """Reads a machine from a text file; keyword arguments as in :meth:`from_text`."""
        path = Path(path)
        return cls.from_text(path.read_text(encoding="utf-8"), source=str(path), **kwargs)  # type: ignore[arg-type]

    def to_text(self) -> str:
        """The machine in the text format; ``from_text(rm.to_text(), propositions=rm.propositions) == rm``."""
        return dump_text(self._initial, self._terminals, self._edges)

    def _check_structure(self, initial_line: int | None) -> None:
        if self._initial in self._terminals:
            raise RewardMachineSyntaxError(
                f"the initial state {self._initial!r} is also terminal", line=initial_line, source=self.source
            )
        for edge in self._edges:
            if edge.source in self._terminals:
                raise RewardMachineSyntaxError(
                    f"edge leaves terminal state {edge.source!r}",
                    line=edge.line,
                    source=self.source,
                    text=edge.to_text(),
                )

    def _resolve_propositions(self, declared: Sequence[str] | None) -> tuple[str, ...]:
        used = set().union(*(e.formula.propositions for e in self._edges))
        if declared is None:
            return tuple(sorted(used))
        declared = tuple(declared)
        if len(set(declared)) != len(declared):
            raise UnknownPropositionError(f"declared propositions repeat a name: {declared!r}")
        for edge in self._edges:
            missing = sorted(edge.formula.propositions - set(declared))
            if missing:
                raise UnknownPropositionError(
                    f"{self.source}:{edge.line}: formula {edge.formula.to_text()!r} uses undeclared "
                    f"proposition(s) {missing!r}; declared: {list(declared)!r}"
                )
        return declared

    def _resolve_exclusive(self, groups: Iterable[Iterable[str]]) -> tuple[frozenset[str], ...]:
        out = []
        for group in groups:
            names = frozenset(group)
            unknown = sorted(names - set(self._propositions))
            if unknown:
                raise UnknownPropositionError(
                    f"exclusive group {sorted(names)!r} names unknown proposition(s) {unknown!r}; "
                    f"propositions: {list(self._propositions)!r}"
                )
            out.append(names)
        return tuple(out)

    # ------------------------------------------------------------------ checks
    def overlaps(self) -> list[Overlap]:
        """Every pair of edges leaving one state that can fire on the same (allowed) label vector."""
        found = []
        for state in self._states:
            out = [e for e in self._edges if e.source == state]
            for first, second in itertools.combinations(out, 2):
                witness = self._joint_witness(first.formula.dnf(), second.formula.dnf())
                if witness is not None:
                    found.append(Overlap(state, first, second, witness))
        return found

    def _joint_witness(self, a: Sequence[Clause], b: Sequence[Clause]) -> dict[str, bool] | None:
        for ca, cb in itertools.product(a, b):
            joint = _compatible(ca, cb, self._exclusive)
            if joint is not None:
                return {p: p in joint[0] for p in self._propositions}
        return None

    def _report_overlaps(self, strict: bool) -> None:
        for overlap in self.overlaps():
            message = overlap.describe(self.source)
            if strict:
                raise OverlappingEdgesError(message)
            warnings.warn(message, OverlappingEdgesWarning, stacklevel=4)

    def _check_complete(self) -> None:
        for state in self._states:
            if state in self._terminals:
                continue
            formulas = [e.formula.node for e in self._edges if e.source == state]
            uncovered = Formula(Not(Or(tuple(formulas))) if formulas else And(()))
            witness = self._joint_witness(uncovered.dnf(), [(frozenset(), frozenset())])
            if witness is not None:
                true = sorted(p for p, v in witness.items() if v)
                raise RewardMachineError(
                    f"{self.source}: no edge leaving state {state!r} fires when exactly {true!r} hold "
                    f"(no_match='error' requires the edges of every non-terminal state to cover all labels)"
                )

    # ------------------------------------------------------------------ properties
    @property
    def states(self) -> tuple[int, ...]:
        """Every state, terminals included, in index order (sorted)."""
        return self._states

    @property
    def initial_state(self) -> int:
        """The initial state."""
        return self._initial

    @property
    def initial_index(self) -> int:
        """The index of the initial state in :attr:`states`."""
        return self._index[self._initial]

    @property
    def terminal_states(self) -> tuple[int, ...]:
        """The terminal states, sorted."""
        return self._terminals

    @property
    def accepting_states(self) -> tuple[int, ...]:
        r"""The terminal states the task wants reached: entered by an edge paying a positive constant reward, sorted.

        The other terminal states fail (a trap paying a negative reward, or nothing). Recipes score an
        episode a success when it ends in one of these; matching keeps them apart from the failing ones.

        Examples:
            >>> rm = RewardMachine.from_text(
            ...     "0\n[1, 2]\n(0, 1, 'a', ConstantRewardFunction(1))\n(0, 2, 'b', ConstantRewardFunction(-10))"
            ... )
            >>> rm.accepting_states, rm.terminal_states
            ((1,), (1, 2))
        """
        return tuple(
            sorted(
                {
                    e.target
                    for e in self.edges
                    if e.target in self._terminals and isinstance(e.reward, ConstantReward) and e.reward.value > 0
                }
            )
        )

    @property
    def propositions(self) -> tuple[str, ...]:
        """The propositions, in label bit order."""
        return self._propositions

    @property
    def exclusive(self) -> tuple[frozenset[str], ...]:
        """Groups of propositions declared mutually exclusive."""
        return self._exclusive

    @property
    def edges(self) -> tuple[Edge, ...]:
        """The edges in priority (text) order; edge ``e`` is transition id ``e``."""
        return self._edges

    @property
    def num_transitions(self) -> int:
        """``len(edges) + len(states)``: the edges, then one "stay" transition per state index."""
        return len(self._edges) + len(self._states)

    def state_index(self, state: int) -> int:
        """The index of ``state`` in :attr:`states`.

        Raises:
            RewardMachineError: if ``state`` is not a state of the machine.
        """
        try:
            return self._index[state]
        except KeyError:
            raise RewardMachineError(f"{state!r} is not a state of this machine; states: {self._states!r}") from None

    def transition_endpoints(self, transition: int) -> tuple[int, int]:
        """``(source, target)`` states of transition id ``transition``."""
        if transition < len(self._edges):
            edge = self._edges[transition]
            return edge.source, edge.target
        state = self._states[transition - len(self._edges)]
        return state, state

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RewardMachine):
            return NotImplemented
        return (self._initial, self._terminals, self._edges, self._propositions, set(self._exclusive)) == (
            other._initial,
            other._terminals,
            other._edges,
            other._propositions,
            set(other._exclusive),
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (
            f"RewardMachine(states={self._states!r}, initial_state={self._initial!r}, "
            f"terminal_states={self._terminals!r}, propositions={self._propositions!r}, num_edges={len(self._edges)})"
        )

    # ------------------------------------------------------------------ stepping
    def compile(
        self, device: torch.device | str | None = None, *, max_table_bits: int = DEFAULT_MAX_TABLE_BITS
    ) -> CompiledRewardMachine:
        """The machine's tensor tables on ``device``, cached per device: the one copy every transform uses.

        The returned module is shared; ask for another device rather than moving it with ``.to``.
        """
        key = (device if isinstance(device, torch.device) else torch.device(device or "cpu"), max_table_bits)
        if key not in self._compiled:
            self._compiled[key] = CompiledRewardMachine(self, max_table_bits=max_table_bits).to(key[0])
        return self._compiled[key]

    def step(self, u: torch.Tensor, labels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(next state indices, transition ids)`` for state indices ``u`` (any shape) and bool labels ``[*u.shape, P]``.

        Runs on the device of ``labels``; no Python loop over the batch.
        """  # noqa: E501
        return self.compile(labels.device).step(u, labels)

    def next_state(self, u: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Next state indices for state indices ``u`` and bool labels ``[*u.shape, len(propositions)]``."""
        return self.compile(labels.device).next_state(u, labels)

    def transition_reward(
        self, transition: torch.Tensor, control: torch.Tensor | None = None, forward: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The machine's own edge reward for transition ids, given the env's control and forward terms.

        A term left ``None`` counts as 0; "stay" transitions pay 0. Float32, of ``transition.shape``.
        """
        from torchrl_nrt.rm.reward_table import RewardTable

        key = transition.device
        if key not in self._reward_tables:
            self._reward_tables[key] = RewardTable.from_machine(self).to(key)
        return self._reward_tables[key].edge_reward(transition, control, forward)

    # ------------------------------------------------------------------ graphs
    def lint(self, *, propositions: Iterable[str] | None = None) -> list[Finding]:
        """Structure that parses but is likely a mistake (:func:`torchrl_nrt.rm.lint.lint`).

        Args:
            propositions: the propositions an env's labeler produces (others are errors); ``None``: not checked.
        """
        from torchrl_nrt.rm.lint import lint

        return lint(self, propositions=propositions)

    def to_networkx(self) -> nx.MultiDiGraph:
        """The machine as a :class:`networkx.MultiDiGraph` (see :func:`torchrl_nrt.rm.graph.to_networkx`)."""
        from torchrl_nrt.rm.graph import to_networkx

        return to_networkx(self)

    def draw(self, path: str | PathLike[str], *, title: str | None = None) -> Path:
        """Writes a picture of the machine to ``path`` (PNG, or any format matplotlib knows by suffix)."""
        from torchrl_nrt.rm.graph import draw

        return draw(self, path, title=title)
