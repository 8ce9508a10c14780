r"""Reading and writing the Toro Icarte reward-machine text format, without ``eval``.

The format (as the paper prints it in appendix A.2.2 and A.3)::

    0 # initial state
    [5] # terminal states ([] for a continuing task)
    (0, 0, '!a!c', ConstantRewardFunction(-0.67))
    (0, 1, 'a', RewardControl())

``#`` starts a comment, blank lines are skipped, and stray spaces inside the quotes are accepted.
States are non-negative integers.

Examples:
    >>> raw = parse_text("0\n[1]\n(0, 1, 'a', ConstantRewardFunction(1))\n")
    >>> raw.initial_state, raw.terminal_states, raw.edges[0].formula, raw.edges[0].line
    (0, (1,), Formula('a'), 3)
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from torchrl_nrt.errors import FormulaSyntaxError, RewardMachineError, RewardMachineSyntaxError
from torchrl_nrt.rm.formula import Formula
from torchrl_nrt.rm.reward_functions import RewardFunction, parse_reward_function

__all__ = ["Edge", "ParsedMachine", "dump_text", "parse_text"]

_STATE = re.compile(r"^\s*(\d+)\s*$")
_TERMINALS = re.compile(r"^\s*\[\s*((?:\d+\s*(?:,\s*\d+\s*)*,?)?)\s*\]\s*$")
_EDGE = re.compile(
    r"""^\s*\(\s*(?P<u1>[^,]*?)\s*,\s*(?P<u2>[^,]*?)\s*,\s*
        (?P<quote>['"])(?P<formula>[^'"]*)(?P=quote)\s*,\s*
        (?P<fn>[A-Za-z_]\w*)\s*\((?P<args>[^()]*)\)\s*\)\s*$""",
    re.VERBOSE,
)


@dataclass(frozen=True)
class Edge:
    """One transition line: from ``source`` to ``target`` when ``formula`` holds, paying ``reward``.

    ``line`` is the 1-based line in the text it came from (``None`` when built in code); it takes no
    part in equality.
    """

    source: int
    target: int
    formula: Formula
    reward: RewardFunction
    line: int | None = None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Edge):
            return NotImplemented
        return (self.source, self.target, self.formula, self.reward) == (
            other.source,
            other.target,
            other.formula,
            other.reward,
        )

    def __hash__(self) -> int:
        return hash((self.source, self.target, self.formula, self.reward))

    def to_text(self) -> str:
        """The edge as one line of the text format."""
        return f"({self.source}, {self.target}, '{self.formula.to_text()}', {self.reward.to_text()})"


@dataclass(frozen=True)
class ParsedMachine:
    """What a text holds, before the machine-level checks of :class:`~torchrl_nrt.RewardMachine`."""

    initial_state: int
    initial_line: int
    terminal_states: tuple[int, ...]
    terminal_line: int
    edges: tuple[Edge, ...]
    source: str


def _strip_comment(line: str) -> str:
    quote: str | None = None
    for i, ch in enumerate(line):
        if quote is None and ch in "'\"":
            quote = ch
        elif ch == quote:
            quote = None
        elif ch == "#" and quote is None:
            return line[:i]
    return line


def _state(text: str, what: str, lineno: int, source: str, line: str) -> int:
    if _STATE.match(text) is None:
        raise RewardMachineSyntaxError(
            f"{what} must be a non-negative integer, got {text.strip()!r}", line=lineno, source=source, text=line
        )
    return int(text)


def _edge(line: str, lineno: int, source: str) -> Edge:
    text = _strip_comment(line).strip()
    unquoted = re.sub(r"'[^']*'|\"[^\"]*\"", "''", text)  # formula parentheses are checked by the formula parser
    if unquoted.count("(") != unquoted.count(")"):
        raise RewardMachineSyntaxError("unbalanced parentheses", line=lineno, source=source, text=line)
    match = _EDGE.match(text)
    if match is None:
        raise RewardMachineSyntaxError(
            "expected an edge '(u1, u2, 'formula', RewardFunction(args))'", line=lineno, source=source, text=line
        )
    u1 = _state(match["u1"], "source state", lineno, source, line)
    u2 = _state(match["u2"], "target state", lineno, source, line)
    try:
        formula = Formula.parse(match["formula"])
        reward = parse_reward_function(match["fn"], match["args"])
    except (FormulaSyntaxError, RewardMachineError) as err:
        raise RewardMachineSyntaxError(str(err), line=lineno, source=source, text=line) from None
    return Edge(u1, u2, formula, reward, lineno)


def parse_text(text: str, *, source: str = "<text>") -> ParsedMachine:
    """Reads a reward machine in the text format.

    Args:
        text: the whole text.
        source: a name for error messages (the file path).

    Raises:
        RewardMachineSyntaxError: naming ``source:line`` for any line that cannot be read.
    """
    lines = [(i + 1, raw) for i, raw in enumerate(text.splitlines()) if _strip_comment(raw).strip()]
    if len(lines) < 2:
        raise RewardMachineSyntaxError(
            "a reward machine needs an initial-state line and a terminal-states line", source=source
        )
    (init_no, init_line), (term_no, term_line) = lines[0], lines[1]
    initial = _state(_strip_comment(init_line), "initial state", init_no, source, init_line)
    match = _TERMINALS.match(_strip_comment(term_line))
    if match is None:
        raise RewardMachineSyntaxError(
            "expected the terminal states as a list such as '[5]' or '[]'", line=term_no, source=source, text=term_line
        )
    terminals = tuple(int(t) for t in match.group(1).replace(",", " ").split())
    edges = tuple(_edge(raw, no, source) for no, raw in lines[2:])
    return ParsedMachine(initial, init_no, terminals, term_no, edges, source)


def dump_text(initial_state: int, terminal_states: tuple[int, ...], edges: tuple[Edge, ...]) -> str:
    """Writes a machine in the text format (the inverse of :func:`parse_text`)."""
    terminals = ", ".join(str(t) for t in terminal_states)
    body = "".join(f"{edge.to_text()}\n" for edge in edges)
    return f"{initial_state} # initial state\n[{terminals}] # terminal states\n{body}"
