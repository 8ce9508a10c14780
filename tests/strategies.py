"""Hypothesis strategies and plain generators for random reward machines."""

from __future__ import annotations

import random
import warnings

from hypothesis import strategies as st

from torchrl_nrt import RewardMachine
from torchrl_nrt.rm.formula import And, Const, Formula, Not, Or, Var
from torchrl_nrt.rm.reward_functions import ConstantReward, RewardBackwards, RewardControl, RewardForward
from torchrl_nrt.rm.text_format import Edge

PROPS = ["a", "b", "c", "grab", "n1"]


def formulas(props=PROPS):
    leaves = st.one_of(st.sampled_from([Var(p) for p in props]), st.sampled_from([Const(True), Const(False)]))
    return st.recursive(
        leaves,
        lambda inner: st.one_of(
            inner.map(Not),
            st.lists(inner, min_size=2, max_size=3).map(lambda xs: And(tuple(xs))),
            st.lists(inner, min_size=2, max_size=3).map(lambda xs: Or(tuple(xs))),
        ),
        max_leaves=6,
    ).map(lambda node: Formula.parse(Formula(node).to_text()))  # canonical trees, as the parser builds them


rewards = st.one_of(
    st.floats(-100, 100, allow_nan=False).map(lambda v: ConstantReward(round(v, 3))),
    st.sampled_from([RewardControl(), RewardForward(), RewardBackwards()]),
)


@st.composite
def machines(draw, max_states=6):
    n = draw(st.integers(1, max_states))
    initial = draw(st.integers(0, n - 1))
    terminals = draw(st.sets(st.integers(0, n - 1).filter(lambda s: s != initial), max_size=max(0, n - 1)))
    live = [s for s in range(n) if s not in terminals]
    edges = draw(
        st.lists(
            st.tuples(st.sampled_from(live), st.integers(0, n - 1), formulas(), rewards),
            max_size=12,
        )
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return RewardMachine(initial, terminals, [Edge(*e) for e in edges])


def random_machine(rng: random.Random, num_states: int, props: list[str], num_edges: int) -> RewardMachine:
    """A random machine with literal-conjunction formulas (fast to build without hypothesis)."""
    terminals = {s for s in range(1, num_states) if rng.random() < 0.25}
    live = [s for s in range(num_states) if s not in terminals]
    edges = []
    for _ in range(num_edges):
        lits = rng.sample(props, rng.randint(1, min(3, len(props))))
        text = " & ".join(("!" if rng.random() < 0.4 else "") + p for p in lits)
        if rng.random() < 0.3:
            text = f"{text} | {rng.choice(props)}"
        edges.append(
            Edge(rng.choice(live), rng.randrange(num_states), Formula.parse(text), ConstantReward(rng.random()))
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return RewardMachine(0, terminals, edges, propositions=props)
