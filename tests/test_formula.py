from __future__ import annotations

import itertools

import pytest
import torch

from torchrl_nrt.errors import FormulaSyntaxError, RewardMachineError
from torchrl_nrt.rm.formula import And, Formula, Not, Or, Var, parse_formula


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (" !a!grab", And((Not(Var("a")), Not(Var("grab"))))),
        ("!e&!n", And((Not(Var("e")), Not(Var("n"))))),
        ("e&!n", And((Var("e"), Not(Var("n"))))),
        ("a | b & c", Or((Var("a"), And((Var("b"), Var("c")))))),
        ("(a & b) & c", And((Var("a"), Var("b"), Var("c")))),
        ("!(a|b)", Not(Or((Var("a"), Var("b"))))),
        ("grab", Var("grab")),
    ],
)
def test_parse_trees(text, expected):
    assert parse_formula(text).node == expected


def test_juxtaposition_is_conjunction():
    assert parse_formula("!a!c") == parse_formula("!a & !c")
    assert parse_formula("a b") == parse_formula("a&b")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("(a", r"unbalanced '\(' at column 0 in formula '\(a'"),
        ("a)", r"unbalanced '\)' at column 1 in formula 'a\)'"),
        ("a&", "formula ends where an operand was expected at column 2"),
        ("a $ b", r"unexpected character '\$' at column 2"),
        ("", "empty formula"),
        ("a||b", r"unexpected '\|' at column 2"),
    ],
)
def test_syntax_errors_pinned(text, message):
    with pytest.raises(FormulaSyntaxError, match=message):
        parse_formula(text)
    assert issubclass(FormulaSyntaxError, RewardMachineError)
    assert issubclass(FormulaSyntaxError, ValueError)


FORMULAS = ["!a!grab", "a | b & !c", "!(a | b) | c & a", "True", "False", "!!a", "(a|b)&(c|!a)", "a & !a"]


@pytest.mark.parametrize("text", FORMULAS)
def test_evaluate_dnf_and_tensor_agree(text):
    f = parse_formula(text)
    props = ["a", "b", "c", "grab"]
    assignments = list(itertools.product([False, True], repeat=len(props)))
    labels = torch.tensor(assignments)
    by_tensor = f.evaluate_tensor(labels, props).tolist()
    for row, tensor_value in zip(assignments, by_tensor, strict=True):
        values = dict(zip(props, row, strict=True))
        direct = f.evaluate(values)
        by_dnf = any(all(values[p] for p in pos) and not any(values[n] for n in neg) for pos, neg in f.dnf())
        assert direct == tensor_value == by_dnf


@pytest.mark.parametrize("text", FORMULAS)
def test_canonical_text_round_trips(text):
    f = parse_formula(text)
    assert Formula.parse(f.to_text()) == f
