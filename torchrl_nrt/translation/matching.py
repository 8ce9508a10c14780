"""Matching two reward machines (paper section 4, Def. 4.1 and 4.3), modelled on networkx's API.

Each machine is reduced to its *transition graph*: the states, with a ``kind`` per state
(``"initial"``, ``"accepting"``, ``"failing"`` or ``"inner"``) and one directed edge per pair of
distinct states joined by at least one edge (self-loops and parallel edges carry no structure).
A terminal state is *accepting* when some edge into it pays a positive constant reward, *failing*
otherwise (a trap paying −10, or nothing); pass ``accepting=`` to say it explicitly.

A match maps every **target** state to a source state (``state_map``), kinds kept:

* **isomorphic** (Def. 4.1): a bijection preserving every edge both ways (networkx VF2).
* **homomorphic** (Def. 4.3): an injection of the smaller machine's states into the larger's that
  keeps the initial state and the terminal kinds, where each edge of the smaller machine becomes a
  path of the larger one through states outside the image (a longer chain embeds a shorter one by
  skipping stages). When the target is the larger machine, its states outside the image map to
  ``None`` (they keep their own rewards, Eq. 9).
* **approximate**: an assignment on structural features (depth from the initial state, distance
  to an accepting state, degrees; scipy's Hungarian solver) that keeps kinds: initial to initial,
  accepting to accepting, failing to failing, an inner state to an inner state or the initial one,
  never to a terminal (a state without a partner of its kind stays unmapped); then, along the
  target's shortest paths from its initial state, a state whose image lies shallower in the
  source than the image of the state before it is left unmapped, so depth never decreases along
  a path. ``score`` is the share of the smaller machine's edges preserved; :meth:`RMMatch.explain`
  lists the kept and the lost ones.

Among several exact matches the choice is deterministic: the one whose proposition map is most
consistent (see :func:`proposition_map`), then the lexicographically smallest list of source
states in target-state order.

Examples:
    >>> from torchrl_nrt.envs import load_rm
    >>> m = match(load_rm("NChain-F"), load_rm("SparseHalfCheetah"))
    >>> m.kind, m.state_map
    ('homomorphic', {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 6})
    >>> m.proposition_map
    {'a': 'F', 'c': 'A', 'e': 'B', 'f': 'C', 'g': 'D'}
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Literal

import networkx as nx
import numpy as np
from networkx.algorithms.isomorphism import DiGraphMatcher

from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.machine import RewardMachine

__all__ = [
    "MatchError",
    "RMMatch",
    "all_rm_homomorphisms",
    "all_rm_isomorphisms",
    "approximate_match",
    "is_rm_homomorphic",
    "is_rm_isomorphic",
    "match",
    "proposition_map",
    "rm_homomorphism",
    "rm_isomorphism",
    "state_kinds",
    "transition_graph",
]

Kind = Literal["isomorphic", "homomorphic", "approximate"]


class MatchError(NRTError):
    """No exact match exists between two machines; the message says why."""


@dataclass(frozen=True)
class RMMatch:
    """A map from target states (and propositions) to source ones.

    Attributes:
        kind: ``"isomorphic"``, ``"homomorphic"`` or ``"approximate"``.
        state_map: target state → source state, or ``None`` for a target state outside the map.
        proposition_map: target proposition → source proposition, or ``None``.
        score: share of edges preserved (1.0 for exact matches).
    """

    kind: Kind
    state_map: dict[int, int | None]
    proposition_map: dict[str, str | None] = field(default_factory=dict)
    score: float = 1.0

    def explain(self, source: RewardMachine, target: RewardMachine) -> list[str]:
        """One line per target edge between distinct states (kept or not) and per unmapped target state."""
        g_src, g_tgt = transition_graph(source), transition_graph(target)
        lines = []
        for u, v in sorted(g_tgt.edges):
            a, b = self.state_map.get(u), self.state_map.get(v)
            if a is None or b is None:
                gone = [f"target state {x}" for x, y in ((u, a), (v, b)) if y is None]
                lines.append(f"target edge {u} -> {v}: not kept ({' and '.join(gone)} unmapped)")
            elif a == b or g_src.has_edge(a, b):
                lines.append(
                    f"target edge {u} -> {v}: kept as source edge {a} -> {b}"
                    if a != b
                    else f"target edge {u} -> {v}: both ends on source state {a}"
                )
            else:
                lines.append(f"target edge {u} -> {v}: not kept (source states {a} -> {b} share no edge)")
        lines += [f"target state {t}: unmapped" for t, s in self.state_map.items() if s is None]
        return lines

    def to_json(self) -> dict[str, object]:
        """The JSON form printed by ``nrt match --json``."""
        return {
            "kind": self.kind,
            "state_map": {str(k): v for k, v in self.state_map.items()},
            "proposition_map": dict(self.proposition_map),
            "score": self.score,
        }


def state_kinds(rm: RewardMachine, accepting: Iterable[int] | None = None) -> dict[int, str]:
    """``"initial"``, ``"accepting"``, ``"failing"`` or ``"inner"`` for each state (see the module docstring)."""
    good = set(rm.accepting_states if accepting is None else accepting)
    kinds = {}
    for s in rm.states:
        if s == rm.initial_state:
            kinds[s] = "initial"
        elif s in rm.terminal_states:
            kinds[s] = "accepting" if s in good else "failing"
        else:
            kinds[s] = "inner"
    return kinds


def transition_graph(rm: RewardMachine, accepting: Iterable[int] | None = None) -> nx.DiGraph:
    """The machine's states and edges between distinct states, each node with its ``kind``."""
    graph = nx.DiGraph()
    for state, kind in state_kinds(rm, accepting).items():
        graph.add_node(state, kind=kind)
    graph.add_edges_from((e.source, e.target) for e in rm.edges if e.source != e.target)
    return graph


def _same_kind(a: dict[str, str], b: dict[str, str]) -> bool:
    return a["kind"] == b["kind"]


def proposition_map(
    source: RewardMachine, target: RewardMachine, state_map: dict[int, int | None]
) -> dict[str, str | None]:
    """Target proposition → source proposition, voted by mapped edges.

    Each target edge ``u → v`` (``u != v``) whose formula has one positive literal ``p`` votes for the
    positive literals of the source edges that arrive at ``state_map[v]`` on the shortest source path
    from ``state_map[u]`` (its last hop: the event that completes the stage). The most voted source
    proposition wins (ties: sorted name); a target proposition with no vote maps to ``None``.
    """
    graph = transition_graph(source)
    votes: dict[str, Counter[str]] = {p: Counter() for p in target.propositions}
    for edge in target.edges:
        a, b = state_map.get(edge.source), state_map.get(edge.target)
        if edge.source == edge.target or a is None or b is None:
            continue
        try:
            path = nx.shortest_path(graph, a, b)
        except nx.NetworkXNoPath:
            continue
        before = path[-2] if len(path) > 1 else a
        src_props = {p for e in source.edges if (e.source, e.target) == (before, b) for p in _positives(e)}
        for p in _positives(edge):
            votes[p].update(src_props)
    return {p: (min(c, key=lambda s: (-c[s], s)) if c else None) for p, c in votes.items()}


def _positives(edge: object) -> set[str]:
    return {pos for clause in edge.formula.dnf() for pos in clause[0]}  # type: ignore[attr-defined]


def _consistency(source: RewardMachine, target: RewardMachine, state_map: dict[int, int | None]) -> int:
    """How many target propositions get a source proposition no other target proposition takes."""
    props = proposition_map(source, target, state_map)
    taken = Counter(v for v in props.values() if v is not None)
    return sum(1 for v in props.values() if v is not None and taken[v] == 1)


def _pick(
    source: RewardMachine, target: RewardMachine, maps: Iterable[dict[int, int | None]]
) -> dict[int, int | None] | None:
    """The deterministic choice among several maps (most consistent propositions, then smallest images)."""
    best, best_key = None, None
    for m in maps:
        images = tuple(-1 if m[s] is None else m[s] for s in target.states)
        key = (-_consistency(source, target, m), images)
        if best_key is None or key < best_key:
            best, best_key = m, key
    return best


# ---------------------------------------------------------------- isomorphism
def all_rm_isomorphisms(
    source: RewardMachine,
    target: RewardMachine,
    *,
    accepting: tuple[Iterable[int] | None, Iterable[int] | None] = (None, None),
) -> Iterator[dict[int, int | None]]:
    """Every bijection target state → source state preserving edges and kinds (Def. 4.1)."""
    g_src, g_tgt = transition_graph(source, accepting[0]), transition_graph(target, accepting[1])
    for mapping in DiGraphMatcher(g_tgt, g_src, node_match=_same_kind).isomorphisms_iter():
        yield dict(sorted(mapping.items()))


def is_rm_isomorphic(source: RewardMachine, target: RewardMachine) -> bool:
    """Whether an isomorphism exists."""
    return next(all_rm_isomorphisms(source, target), None) is not None


def rm_isomorphism(source: RewardMachine, target: RewardMachine) -> RMMatch | None:
    """The chosen isomorphism, or ``None``."""
    chosen = _pick(source, target, all_rm_isomorphisms(source, target))
    if chosen is None:
        return None
    return RMMatch("isomorphic", chosen, proposition_map(source, target, chosen))


# ---------------------------------------------------------------- homomorphism
def _embeddings(small: nx.DiGraph, large: nx.DiGraph) -> Iterator[dict[int, int]]:
    """Injections small → large keeping kinds, each small edge a path of large through non-image states."""
    reached = list(nx.bfs_tree(small, _initial(small)))
    order = reached + [n for n in small if n not in set(reached)]  # the initial state first, then by depth
    candidates = {n: [m for m in large if large.nodes[m]["kind"] == small.nodes[n]["kind"]] for n in small}

    def ok(assign: dict[int, int]) -> bool:
        images = set(assign.values())
        for u, v in small.edges:
            if u in assign and v in assign and not _path_avoiding(large, assign[u], assign[v], images):
                return False
        return True

    def extend(i: int, assign: dict[int, int]) -> Iterator[dict[int, int]]:
        if i == len(order):
            yield dict(assign)
            return
        node = order[i]
        for cand in candidates[node]:
            if cand in assign.values():
                continue
            assign[node] = cand
            if ok(assign):
                yield from extend(i + 1, assign)
            del assign[node]

    yield from extend(0, {})


def _initial(graph: nx.DiGraph) -> int:
    return next(n for n, k in graph.nodes(data="kind") if k == "initial")


def _path_avoiding(graph: nx.DiGraph, a: int, b: int, images: set[int]) -> bool:
    """Whether ``b`` is reachable from ``a`` with every intermediate state outside ``images``."""
    if graph.has_edge(a, b):
        return True
    seen, frontier = {a}, [a]
    while frontier:
        nxt = []
        for n in frontier:
            for m in graph.successors(n):
                if m == b:
                    return True
                if m not in seen and m not in images:
                    seen.add(m)
                    nxt.append(m)
        frontier = nxt
    return False


def all_rm_homomorphisms(source: RewardMachine, target: RewardMachine) -> Iterator[dict[int, int | None]]:
    """Every homomorphic map target state → source state (``None`` outside the image), see the module docstring."""
    g_src, g_tgt = transition_graph(source), transition_graph(target)
    if len(g_tgt) <= len(g_src):
        yield from (dict(sorted(m.items())) for m in _embeddings(g_tgt, g_src))
        return
    for emb in _embeddings(g_src, g_tgt):  # source embeds into target: invert, unmapped target states -> None
        inverse: dict[int, int | None] = {t: None for t in target.states}
        inverse.update({t: s for s, t in emb.items()})
        yield inverse


def is_rm_homomorphic(source: RewardMachine, target: RewardMachine) -> bool:
    """Whether a homomorphic map exists."""
    return next(all_rm_homomorphisms(source, target), None) is not None


def rm_homomorphism(source: RewardMachine, target: RewardMachine) -> RMMatch | None:
    """The chosen homomorphic map, or ``None``."""
    chosen = _pick(source, target, all_rm_homomorphisms(source, target))
    if chosen is None:
        return None
    return RMMatch("homomorphic", chosen, proposition_map(source, target, chosen))


# ---------------------------------------------------------------- approximate
def _features(graph: nx.DiGraph) -> dict[int, np.ndarray]:
    init = _initial(graph)
    depth = nx.single_source_shortest_path_length(graph, init)
    goals = [n for n, k in graph.nodes(data="kind") if k == "accepting"]
    to_goal = {}
    for g in goals:
        for n, d in nx.single_source_shortest_path_length(graph.reverse(copy=False), g).items():
            to_goal[n] = min(d, to_goal.get(n, d))
    far = len(graph) + 1
    return {
        n: np.array([2.0 * depth.get(n, far), to_goal.get(n, far), graph.in_degree(n), graph.out_degree(n)])
        for n in graph
    }


#: target kind -> the source kinds it may map to
_ALLOWED = {
    "initial": ("initial",),
    "accepting": ("accepting",),
    "failing": ("failing",),
    "inner": ("inner", "initial"),
}
_FORBIDDEN = 1e9


def _keep_depth_order(g_src: nx.DiGraph, g_tgt: nx.DiGraph, state_map: dict[int, int | None]) -> None:
    """Unmaps, in place, target states whose image is shallower than the image of a state before them.

    "Before" is along the target's shortest paths from its initial state (edges ``u -> v`` with
    ``depth(v) = depth(u) + 1``), visited in depth order, so unmapping one state lets its
    successors compare with the images further back.
    """
    src_depth = nx.single_source_shortest_path_length(g_src, _initial(g_src))
    tgt_depth = nx.single_source_shortest_path_length(g_tgt, _initial(g_tgt))
    far = len(g_src) + 1
    floor: dict[int, int] = {}  # the deepest image depth on a shortest path up to each target state
    for v in sorted(tgt_depth, key=lambda n: (tgt_depth[n], n)):
        before = [u for u in g_tgt.predecessors(v) if tgt_depth.get(u, -2) == tgt_depth[v] - 1]
        bound = max((floor[u] for u in before), default=0)
        image = state_map.get(v)
        if image is not None and src_depth.get(image, far) < bound:
            state_map[v] = None
            image = None
        floor[v] = bound if image is None else max(bound, src_depth.get(image, far))


def approximate_match(source: RewardMachine, target: RewardMachine) -> RMMatch:
    """A kind-keeping assignment of target states to source states; ``score`` = edges preserved."""
    from scipy.optimize import linear_sum_assignment

    g_src, g_tgt = transition_graph(source), transition_graph(target)
    f_src, f_tgt = _features(g_src), _features(g_tgt)
    src, tgt = list(g_src), list(g_tgt)
    kind_s, kind_t = nx.get_node_attributes(g_src, "kind"), nx.get_node_attributes(g_tgt, "kind")
    cost = np.array(
        [
            [np.abs(f_tgt[t] - f_src[s]).sum() if kind_s[s] in _ALLOWED[kind_t[t]] else _FORBIDDEN for s in src]
            for t in tgt
        ]
    )
    rows, cols = linear_sum_assignment(cost)
    state_map: dict[int, int | None] = {t: None for t in tgt}
    state_map.update({tgt[r]: src[c] for r, c in zip(rows, cols, strict=True) if cost[r, c] < _FORBIDDEN})
    _keep_depth_order(g_src, g_tgt, state_map)
    small = g_tgt if len(g_tgt) <= len(g_src) else g_src
    kept = sum(
        1
        for u, v in g_tgt.edges
        if state_map[u] is not None and state_map[v] is not None and g_src.has_edge(state_map[u], state_map[v])
    )
    score = kept / small.number_of_edges() if small.number_of_edges() else 1.0
    return RMMatch(
        "approximate", dict(sorted(state_map.items())), proposition_map(source, target, state_map), round(score, 4)
    )


# ---------------------------------------------------------------- front door
def _why(source: RewardMachine, target: RewardMachine) -> str:
    g_src, g_tgt = transition_graph(source), transition_graph(target)
    k_src, k_tgt = (
        Counter(nx.get_node_attributes(g_src, "kind").values()),
        Counter(nx.get_node_attributes(g_tgt, "kind").values()),
    )
    parts = [
        f"sizes: source {len(g_src)} states / {g_src.number_of_edges()} edges, "
        f"target {len(g_tgt)} / {g_tgt.number_of_edges()}"
    ]
    parts.append(f"state kinds: source {dict(sorted(k_src.items()))}, target {dict(sorted(k_tgt.items()))}")
    parts.append(
        f"out-degrees: source {sorted(d for _, d in g_src.out_degree())}, "
        f"target {sorted(d for _, d in g_tgt.out_degree())}"
    )
    return "; ".join(parts)


def match(source: RewardMachine, target: RewardMachine, *, approximate: bool = False) -> RMMatch:
    """The isomorphism if one exists, else the homomorphic map, else (with ``approximate``) an assignment.

    Raises:
        MatchError: no exact match and ``approximate`` is false; the message gives sizes, kinds and degrees.
    """
    for finder in (rm_isomorphism, rm_homomorphism):
        found = finder(source, target)
        if found is not None:
            return found
    if approximate:
        return approximate_match(source, target)
    raise MatchError(f"no isomorphic or homomorphic match between the machines ({_why(source, target)})")


