"""Propositional formulas on reward-machine edges.

Grammar (a recursive-descent parser; nothing is evaluated as Python)::

    or_expr  := and_expr ('|' and_expr)*
    and_expr := unary ('&'? unary)*          # juxtaposed literals are a conjunction
    unary    := '!' unary | atom
    atom     := '(' or_expr ')' | 'True' | 'False' | IDENT

``IDENT`` is ``[A-Za-z_][A-Za-z0-9_]*``: ``grab`` is one proposition, so the paper's ``'!a!grab'``
reads as ``!a & !grab``. Spaces anywhere are ignored.

Examples:
    >>> f = parse_formula(" !a!grab")
    >>> f
    Formula('!a & !grab')
    >>> sorted(f.propositions)
    ['a', 'grab']
    >>> f.evaluate({"a": False, "grab": False}), f.evaluate({"a": True, "grab": False})
    (True, False)
    >>> parse_formula("e&!n | (g)").dnf()
    ((frozenset({'e'}), frozenset({'n'})), (frozenset({'g'}), frozenset()))
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch

from torchrl_nrt.errors import FormulaSyntaxError

__all__ = ["And", "Const", "Formula", "Not", "Or", "Var", "parse_formula"]

_TOKEN = re.compile(r"\s*(?:(?P<ident>[A-Za-z_][A-Za-z0-9_]*)|(?P<op>[!&|()]))")

# A clause of a DNF: (propositions that must be true, propositions that must be false).
Clause = tuple[frozenset[str], frozenset[str]]


@dataclass(frozen=True)
class Const:
    """The constant ``True`` or ``False``."""

    value: bool


@dataclass(frozen=True)
class Var:
    """A proposition."""

    name: str


@dataclass(frozen=True)
class Not:
    """Negation."""

    arg: Node


@dataclass(frozen=True)
class And:
    """Conjunction of two or more formulas."""

    args: tuple[Node, ...]


@dataclass(frozen=True)
class Or:
    """Disjunction of two or more formulas."""

    args: tuple[Node, ...]


Node = Const | Var | Not | And | Or


def _flatten(args: list[Node], kind: type[And] | type[Or]) -> tuple[Node, ...]:
    """Splices nested nodes of the same kind, so ``(a & b) & c`` and ``a & b & c`` are one tree."""
    out: list[Node] = []
    for arg in args:
        out.extend(arg.args if isinstance(arg, kind) else (arg,))
    return tuple(out)


class _Parser:
    def __init__(self, text: str) -> None:
        self.text = text
        self.tokens = self._tokenize(text)
        self.pos = 0

    def _tokenize(self, text: str) -> list[tuple[str, int]]:
        tokens: list[tuple[str, int]] = []
        i = 0
        while i < len(text):
            if text[i].isspace():
                i += 1
                continue
            match = _TOKEN.match(text, i)
            if match is None:
                raise FormulaSyntaxError(f"unexpected character {text[i]!r}", formula=text, position=i)
            tok = match.group("ident") or match.group("op")
            tokens.append((tok, match.start("ident") if match.group("ident") else match.start("op")))
            i = match.end()
        return tokens

    def _peek(self) -> str | None:
        return self.tokens[self.pos][0] if self.pos < len(self.tokens) else None

    def _where(self) -> int:
        return self.tokens[self.pos][1] if self.pos < len(self.tokens) else len(self.text)

    def parse(self) -> Node:
        if not self.tokens:
            raise FormulaSyntaxError("empty formula", formula=self.text, position=0)
        node = self._or()
        if self.pos != len(self.tokens):
            tok = self._peek()
            msg = "unbalanced ')'" if tok == ")" else f"unexpected {tok!r}"
            raise FormulaSyntaxError(msg, formula=self.text, position=self._where())
        return node

    def _or(self) -> Node:
        args = [self._and()]
        while self._peek() == "|":
            self.pos += 1
            args.append(self._and())
        return args[0] if len(args) == 1 else Or(_flatten(args, Or))

    def _and(self) -> Node:
        args = [self._unary()]
        while True:
            tok = self._peek()
            if tok == "&":
                self.pos += 1
                args.append(self._unary())
            elif tok is not None and tok not in "|)":
                args.append(self._unary())  # juxtaposition: '!a!c' is '!a & !c'
            else:
                break
        return args[0] if len(args) == 1 else And(_flatten(args, And))

    def _unary(self) -> Node:
        tok = self._peek()
        if tok == "!":
            self.pos += 1
            return Not(self._unary())
        return self._atom()

    def _atom(self) -> Node:
        tok = self._peek()
        where = self._where()
        if tok is None:
            raise FormulaSyntaxError("formula ends where an operand was expected", formula=self.text, position=where)
        self.pos += 1
        if tok == "(":
            node = self._or()
            if self._peek() != ")":
                raise FormulaSyntaxError("unbalanced '('", formula=self.text, position=where)
            self.pos += 1
            return node
        if tok in ("True", "False"):
            return Const(tok == "True")
        if tok in "&|)":
            raise FormulaSyntaxError(f"unexpected {tok!r}", formula=self.text, position=where)
        return Var(tok)


def _to_text(node: Node, parent: str = "or") -> str:
    if isinstance(node, Const):
        return "True" if node.value else "False"
    if isinstance(node, Var):
        return node.name
    if isinstance(node, Not):
        inner = _to_text(node.arg, "not")
        return f"!{inner}"
    if isinstance(node, And):
        text = " & ".join(_to_text(a, "and") for a in node.args)
        return f"({text})" if parent == "not" else text
    text = " | ".join(_to_text(a, "or") for a in node.args)
    return text if parent == "or" else f"({text})"


def _names(node: Node) -> frozenset[str]:
    if isinstance(node, Var):
        return frozenset({node.name})
    if isinstance(node, Const):
        return frozenset()
    if isinstance(node, Not):
        return _names(node.arg)
    return frozenset().union(*(_names(a) for a in node.args))


def _evaluate(node: Node, values: Mapping[str, bool]) -> bool:
    if isinstance(node, Const):
        return node.value
    if isinstance(node, Var):
        return bool(values[node.name])
    if isinstance(node, Not):
        return not _evaluate(node.arg, values)
    if isinstance(node, And):
        return all(_evaluate(a, values) for a in node.args)
    return any(_evaluate(a, values) for a in node.args)


def _evaluate_tensor(node: Node, columns: Mapping[str, torch.Tensor], like: torch.Tensor) -> torch.Tensor:
    if isinstance(node, Const):
        return torch.full_like(like, node.value, dtype=torch.bool)
    if isinstance(node, Var):
        return columns[node.name]
    if isinstance(node, Not):
        return ~_evaluate_tensor(node.arg, columns, like)
    parts = [_evaluate_tensor(a, columns, like) for a in node.args]
    out = parts[0]
    for part in parts[1:]:
        out = (out & part) if isinstance(node, And) else (out | part)
    return out


def _dnf(node: Node, negate: bool = False) -> list[Clause]:
    """Clauses of a DNF equivalent to ``node`` (or to ``!node``); contradictory clauses dropped."""
    if isinstance(node, Const):
        return [(frozenset(), frozenset())] if node.value != negate else []
    if isinstance(node, Var):
        lit = frozenset({node.name})
        return [(frozenset(), lit)] if negate else [(lit, frozenset())]
    if isinstance(node, Not):
        return _dnf(node.arg, not negate)
    conjunctive = isinstance(node, And) != negate  # De Morgan
    parts = [_dnf(a, negate) for a in node.args]
    if not conjunctive:
        return _unique([c for part in parts for c in part])
    clauses: list[Clause] = [(frozenset(), frozenset())]
    for part in parts:
        clauses = [
            (pos | p, neg | n) for (pos, neg), (p, n) in itertools.product(clauses, part) if not (pos | p) & (neg | n)
        ]
    return _unique(clauses)


def _unique(clauses: list[Clause]) -> list[Clause]:
    seen: dict[Clause, None] = {}
    for clause in clauses:
        seen.setdefault(clause, None)
    return list(seen)


@dataclass(frozen=True)
class Formula:
    """A parsed propositional formula.

    Two formulas are equal when their syntax trees are equal (``'!a!c'`` equals ``'!a & !c'``).

    Args:
        node: the syntax tree.
    """

    node: Node

    @classmethod
    def parse(cls, text: str) -> Formula:
        """Parses ``text`` (see the module docstring for the grammar).

        Raises:
            FormulaSyntaxError: on an unexpected character, an unbalanced parenthesis, a dangling operator.
        """
        return cls(_Parser(text).parse())

    @property
    def propositions(self) -> frozenset[str]:
        """The propositions the formula mentions."""
        return _names(self.node)

    def to_text(self) -> str:
        """The canonical text of the formula (``parse(f.to_text()) == f``)."""
        return _to_text(self.node)

    def __repr__(self) -> str:
        return f"Formula({self.to_text()!r})"

    def evaluate(self, values: Mapping[str, bool]) -> bool:
        """Truth value under ``values`` (a mapping from every mentioned proposition to a bool)."""
        return _evaluate(self.node, values)

    def evaluate_tensor(self, labels: torch.Tensor, propositions: Sequence[str]) -> torch.Tensor:
        """Truth values for a bool tensor ``labels[..., len(propositions)]``; returns ``labels.shape[:-1]``."""
        index = {name: i for i, name in enumerate(propositions)}
        columns = {name: labels[..., index[name]] for name in self.propositions}
        return _evaluate_tensor(self.node, columns, labels[..., 0] if labels.shape[-1] else labels.sum(-1))

    def dnf(self) -> tuple[Clause, ...]:
        """An equivalent disjunction of conjunctions: ``((must_be_true, must_be_false), ...)``.

        An unsatisfiable formula has no clause; ``True`` has one empty clause.
        """
        return tuple(_dnf(self.node))


def parse_formula(text: str) -> Formula:
    """Parses ``text`` into a :class:`Formula` (shorthand for :meth:`Formula.parse`)."""
    return Formula.parse(text)
