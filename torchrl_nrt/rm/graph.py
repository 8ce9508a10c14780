r"""Reward machines as networkx graphs, and pictures of them (matplotlib).

Examples:
    >>> from torchrl_nrt import RewardMachine
    >>> rm = RewardMachine.from_text("0\n[1]\n(0, 0, '!a', RewardControl())\n(0, 1, 'a', ConstantRewardFunction(1000))")
    >>> g = to_networkx(rm)
    >>> sorted(g.nodes(data="terminal"))
    [(0, False), (1, True)]
    >>> [(u, v, d["formula"], d["reward"]) for u, v, d in g.edges(data=True)]
    [(0, 0, '!a', 'RewardControl()'), (0, 1, 'a', 'ConstantRewardFunction(1000.0)')]
"""

from __future__ import annotations

from collections import defaultdict
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING

import networkx as nx

if TYPE_CHECKING:
    from torchrl_nrt.rm.machine import RewardMachine

__all__ = ["draw", "draw_match", "to_networkx"]


def to_networkx(rm: RewardMachine) -> nx.MultiDiGraph:
    """The machine as a :class:`networkx.MultiDiGraph`.

    Nodes are the state ids, with attributes ``index`` (position in ``rm.states``), ``initial`` and
    ``terminal``. Edges are keyed by their formula text and carry ``formula``, ``reward`` (text),
    ``coefficients`` (constant, control, forward), ``transition`` (the transition id) and ``line``.
    Graph attributes: ``initial_state`` and ``propositions``.
    """
    graph = nx.MultiDiGraph(initial_state=rm.initial_state, propositions=rm.propositions)
    for i, state in enumerate(rm.states):
        graph.add_node(state, index=i, initial=state == rm.initial_state, terminal=state in rm.terminal_states)
    for t, edge in enumerate(rm.edges):
        graph.add_edge(
            edge.source,
            edge.target,
            key=edge.formula.to_text(),
            formula=edge.formula.to_text(),
            reward=edge.reward.to_text(),
            coefficients=edge.reward.coefficients,
            transition=t,
            line=edge.line,
        )
    return graph


def _depths(rm: RewardMachine) -> dict[int, int]:
    """Breadth-first depth of each state from the initial state; unreachable states go one column further."""
    graph = nx.DiGraph((e.source, e.target) for e in rm.edges)
    graph.add_nodes_from(rm.states)
    depth = nx.single_source_shortest_path_length(graph, rm.initial_state)
    last = max(depth.values(), default=0) + 1
    return {s: depth.get(s, last) for s in rm.states}


def _short_reward(text: str) -> str:
    if text.startswith("ConstantRewardFunction("):
        return text[len("ConstantRewardFunction(") : -1]
    return text.removesuffix("()")


def _edge_labels(rm: RewardMachine) -> dict[tuple[int, int], str]:
    labels: dict[tuple[int, int], list[str]] = defaultdict(list)
    for edge in rm.edges:
        labels[(edge.source, edge.target)].append(f"{edge.formula.to_text()} : {_short_reward(edge.reward.to_text())}")
    return {pair: "\n".join(texts) for pair, texts in labels.items()}


_NODE_SIZE = 1300  # matplotlib marker area, points^2


def _set_limits(ax: object, pos: dict[int, object], columns: int) -> None:
    """Fixes the data limits before anything is drawn in pixels (self-loops, the start arrow)."""
    xs = [float(p[0]) for p in pos.values()]
    ys = [float(p[1]) for p in pos.values()]
    step = (max(xs) - min(xs)) / max(columns - 1, 1) or 1.0
    ax.set_xlim(min(xs) - 0.7 * step, max(xs) + 0.5 * step)  # type: ignore[attr-defined]
    ax.set_ylim(min(ys) - 0.6 * step, max(ys) + 0.9 * step)  # type: ignore[attr-defined]


def _self_loop(ax: object, center: object, radius: float, label: str, box: dict[str, object]) -> None:
    """A small loop on top of a node, drawn in pixels so its size does not depend on the layout."""
    from matplotlib.patches import FancyArrowPatch

    x, y = ax.transData.transform(center)  # type: ignore[attr-defined]
    loop = FancyArrowPatch(
        (x - 0.55 * radius, y + 0.85 * radius),
        (x + 0.55 * radius, y + 0.85 * radius),
        connectionstyle="arc3,rad=-1.6",
        arrowstyle="-|>",
        mutation_scale=14,
        lw=1.0,
        transform=None,
    )
    ax.add_artist(loop)  # type: ignore[attr-defined]
    ax.annotate(  # type: ignore[attr-defined]
        label, (x, y + 2.2 * radius), xycoords="figure pixels", ha="center", va="bottom", fontsize=8, bbox=box
    )


def draw(rm: RewardMachine, path: str | PathLike[str], *, title: str | None = None) -> Path:
    """Draws the machine, left to right by distance from the initial state, and saves it.

    The initial state is green with an incoming arrow, terminal states have a double ring; each edge
    is labelled ``formula : reward`` (several edges between one pair share one label, one line each).

    Args:
        rm: the machine.
        path: output file; the suffix picks the format (``.png``, ``.svg``, ``.pdf``).
        title: text above the picture (default: the machine's source).

    Returns:
        The path written.
    """
    import matplotlib.pyplot as plt

    columns = max(_depths(rm).values()) + 1
    dpi = 130
    fig, ax = _figure(plt, 1, columns, dpi)
    _draw_on(ax, rm, title if title is not None else rm.source, dpi)
    out = Path(path)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def _figure(plt: object, rows: int, columns: int, dpi: int) -> tuple[object, object]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    return plt.subplots(rows, 1, figsize=(max(6.0, 2.6 * columns), 5.5 * rows), dpi=dpi)  # type: ignore[attr-defined]


def _layout(rm: RewardMachine) -> tuple[nx.DiGraph, dict[int, object], int]:
    depth = _depths(rm)
    simple = nx.DiGraph()
    for state in rm.states:
        simple.add_node(state, layer=depth[state])
    simple.add_edges_from((e.source, e.target) for e in rm.edges)
    pos = nx.multipartite_layout(simple, subset_key="layer", align="vertical", scale=1.0)
    return simple, pos, max(depth.values()) + 1


def _draw_on(ax: object, rm: RewardMachine, title: str, dpi: int) -> dict[int, object]:
    """Draws ``rm`` on ``ax``; returns the node positions (data coordinates)."""
    simple, pos, columns = _layout(rm)
    _set_limits(ax, pos, columns)
    colors = [
        "#b7e4a7" if s == rm.initial_state else "#f7c6c6" if s in rm.terminal_states else "#dde6f5" for s in simple
    ]
    nx.draw_networkx_nodes(
        simple, pos, ax=ax, node_size=_NODE_SIZE, node_color=colors, edgecolors="black", linewidths=1.5
    )
    terminal = [s for s in simple if s in rm.terminal_states]
    nx.draw_networkx_nodes(
        simple, pos, nodelist=terminal, ax=ax, node_size=1900, node_color="none", edgecolors="black", linewidths=1.2
    )
    nx.draw_networkx_labels(simple, pos, ax=ax, font_size=12, font_weight="bold")
    two_way = [(u, v) for u, v in simple.edges if u != v and simple.has_edge(v, u)]
    one_way = [(u, v) for u, v in simple.edges if u != v and not simple.has_edge(v, u)]
    labels = _edge_labels(rm)
    common = {"ax": ax, "arrows": True, "arrowsize": 16, "node_size": _NODE_SIZE}
    nx.draw_networkx_edges(simple, pos, edgelist=one_way, **common)
    nx.draw_networkx_edges(simple, pos, edgelist=two_way, connectionstyle="arc3,rad=0.25", **common)
    box = {"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.7", "alpha": 0.9}
    nx.draw_networkx_edge_labels(
        simple, pos, {e: labels[e] for e in one_way}, ax=ax, font_size=8, bbox=box, node_size=_NODE_SIZE
    )
    nx.draw_networkx_edge_labels(
        simple,
        pos,
        {e: labels[e] for e in two_way},
        ax=ax,
        font_size=8,
        bbox=box,
        connectionstyle="arc3,rad=0.25",
        node_size=_NODE_SIZE,
    )
    radius = (_NODE_SIZE**0.5) / 2 * dpi / 72  # node radius in pixels
    for u in (u for u, v in simple.edges if u == v):
        _self_loop(ax, pos[u], radius, labels[(u, u)], box)
    x0, y0 = ax.transData.transform(pos[rm.initial_state])
    start = {"xycoords": "figure pixels", "textcoords": "figure pixels"}
    ax.annotate(
        "", xy=(x0 - radius, y0), xytext=(x0 - 3.2 * radius, y0), arrowprops={"arrowstyle": "-|>", "lw": 1.5}, **start
    )
    ax.annotate("start", (x0 - 3.3 * radius, y0), ha="right", va="center", fontsize=9, **start)
    ax.set_title(title, fontsize=11)
    ax.axis("off")
    return pos


def draw_match(
    source: RewardMachine,
    target: RewardMachine,
    state_map: dict[int, int | None],
    path: str | PathLike[str],
    *,
    title: str | None = None,
) -> Path:
    """Draws the source machine above the target machine, with a dashed line per mapped state pair.

    Args:
        source: the source machine (top).
        target: the target machine (bottom).
        state_map: target state → source state (``None``: unmapped), as a match gives it.
        path: output file.
        title: text above the picture.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import ConnectionPatch

    columns = max(max(_depths(source).values()), max(_depths(target).values())) + 1
    dpi = 130
    fig, (top, bottom) = _figure(plt, 2, columns, dpi)
    pos_s = _draw_on(top, source, f"source: {source.source}", dpi)
    pos_t = _draw_on(bottom, target, f"target: {target.source}", dpi)
    for t, s in state_map.items():
        if s is None:
            continue
        line = ConnectionPatch(
            pos_t[t], pos_s[s], coordsA="data", coordsB="data", axesA=bottom, axesB=top, ls="--", color="0.45", lw=1.0
        )
        fig.add_artist(line)
    if title:
        fig.suptitle(title)
    out = Path(path)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
