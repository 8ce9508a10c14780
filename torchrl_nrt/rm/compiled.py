r"""A reward machine compiled to tensors: batched stepping as a few tensor ops.

Transitions are numbered: edge ``e`` (in text order) is transition ``e``, and "no edge fired in
state index ``i``" (stay, reward 0) is transition ``num_edges + i``. A step maps ``(u, labels)`` to a
transition id, and the id to the next state; rewards per transition id live in
:class:`~torchrl_nrt.rm.reward_table.RewardTable`.

Two representations, picked by the number of propositions ``P``:

* **table** (``P <= max_table_bits``): ``next_table[u, label_bits]`` holds the transition id, with
  ``label_bits = sum_i labels[..., i] << i``. A step packs the labels with one matrix-vector product
  (on the CPU over the bool labels viewed as uint8 when ``P <= 8``, else int32; float32 on other
  devices: exact, since codes stay below ``2**max_table_bits``) and reads the next state and the
  transition id, packed in one int64, from one flat ``[U * 2**P]`` table at ``u * 2**P + label_bits``
  (one ``torch.take``, then a shift and a mask).
* **clauses** (larger ``P``): every edge formula as a DNF; a clause fires when all its required
  literals hold; the first firing edge of the state wins. A step is a few broadcast ops and one
  matrix product; memory grows with the number of clauses, not with ``2**P``.

Examples:
    >>> import torch
    >>> from torchrl_nrt import RewardMachine
    >>> rm = RewardMachine.from_text("0\n[2]\n(0, 1, 'a', ConstantRewardFunction(0))\n"
    ...                              "(1, 2, 'b', ConstantRewardFunction(1))")
    >>> compiled = rm.compile()
    >>> u = torch.tensor([0, 0, 1])
    >>> labels = torch.tensor([[True, False], [False, False], [False, True]])
    >>> compiled.step(u, labels)
    (tensor([1, 0, 2]), tensor([0, 2, 1]))
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import torch
from torch import nn

from torchrl_nrt.errors import LabelError

if TYPE_CHECKING:
    from torchrl_nrt.rm.machine import RewardMachine

__all__ = ["CompiledRewardMachine", "DEFAULT_MAX_TABLE_BITS"]

#: Above this many propositions the machine compiles to clauses instead of a full table.
DEFAULT_MAX_TABLE_BITS = 12


def all_assignments(num_props: int) -> torch.Tensor:
    """Every label vector over ``num_props`` propositions, row ``k`` having bit ``i`` of ``k`` at column ``i``."""
    codes = torch.arange(2**num_props).unsqueeze(-1)
    return (codes >> torch.arange(num_props)) & 1 == 1


class CompiledRewardMachine(nn.Module):
    """Tensor tables of a :class:`~torchrl_nrt.RewardMachine`, as registered buffers (``.to(device)`` works).

    Args:
        rm: the machine.
        max_table_bits: the largest proposition count compiled to a full ``[U, 2**P]`` table.

    Buffers:
        transition_target: ``[T]`` state index each transition leads to.
        transition_source: ``[T]`` state index each transition leaves.
        terminal: ``[U]`` bool, terminal states.
        next_table: ``[U, 2**P]`` transition ids (table mode only).
        flat_step: ``[U * 2**P]`` the next state index and the transition id at ``u * 2**P + label_bits``,
            packed in one int64 as ``next << transition_bits | transition`` (table mode only).
        flat_next: ``[U * 2**P]`` the next state index alone at the same positions (table mode only).
        clause_pos, clause_neg: ``[C, P]`` bool literals of each clause (clause mode only).
        clause_to_edge: ``[C, E]`` float incidence matrix (clause mode only).
        edge_source: ``[E]`` state index each edge leaves (clause mode only).
    """

    def __init__(self, rm: RewardMachine, *, max_table_bits: int = DEFAULT_MAX_TABLE_BITS) -> None:
        super().__init__()
        self.num_props = len(rm.propositions)
        self.num_states = len(rm.states)
        self.num_edges = len(rm.edges)
        self.mode = "table" if self.num_props <= max_table_bits else "clauses"
        index = {state: i for i, state in enumerate(rm.states)}
        sources = [index[e.source] for e in rm.edges] + list(range(self.num_states))
        targets = [index[e.target] for e in rm.edges] + list(range(self.num_states))
        self.register_buffer("transition_source", torch.tensor(sources, dtype=torch.int64))
        self.register_buffer("transition_target", torch.tensor(targets, dtype=torch.int64))
        self.register_buffer("terminal", torch.tensor([s in rm.terminal_states for s in rm.states], dtype=torch.bool))
        self.register_buffer("powers", 2 ** torch.arange(self.num_props, dtype=torch.int64))
        self.register_buffer("powers_int32", self.powers.to(torch.int32))
        self.register_buffer("powers_uint8", self.powers.to(torch.uint8) if self.num_props <= 8 else None)
        self.register_buffer("powers_float", self.powers.to(torch.float32))
        if self.mode == "table":
            self._build_table(rm, sources)
        else:
            self._build_clauses(rm, sources)

    def _build_table(self, rm: RewardMachine, sources: list[int]) -> None:
        assignments = all_assignments(self.num_props)
        table = torch.arange(self.num_states).unsqueeze(-1).repeat(1, len(assignments)) + self.num_edges
        taken = torch.zeros_like(table, dtype=torch.bool)
        for e, edge in enumerate(rm.edges):
            fires = edge.formula.evaluate_tensor(assignments, rm.propositions) & ~taken[sources[e]]
            table[sources[e], fires] = e
            taken[sources[e]] |= fires  # the earlier line wins
        self.register_buffer("next_table", table)
        flat = table.reshape(-1)
        #: bits of the transition id in a packed entry of ``flat_step``
        self.transition_bits = max(int(self.num_edges + self.num_states - 1).bit_length(), 1)
        self._transition_mask = (1 << self.transition_bits) - 1
        self.register_buffer("flat_next", self.transition_target[flat])
        self.register_buffer("flat_step", (self.flat_next << self.transition_bits) | flat)

    def _build_clauses(self, rm: RewardMachine, sources: list[int]) -> None:
        col = {name: i for i, name in enumerate(rm.propositions)}
        rows: list[tuple[int, frozenset[str], frozenset[str]]] = [
            (e, pos, neg) for e, edge in enumerate(rm.edges) for pos, neg in edge.formula.dnf()
        ]
        pos = torch.zeros(len(rows), self.num_props, dtype=torch.bool)
        neg = torch.zeros_like(pos)
        incidence = torch.zeros(len(rows), self.num_edges)
        for c, (e, p, n) in enumerate(rows):
            pos[c, [col[x] for x in p]] = True
            neg[c, [col[x] for x in n]] = True
            incidence[c, e] = 1.0
        self.register_buffer("clause_pos", pos)
        self.register_buffer("clause_neg", neg)
        self.register_buffer("clause_to_edge", incidence)
        self.register_buffer("edge_source", torch.tensor(sources[: self.num_edges], dtype=torch.int64))

    def check_labels(self, u: torch.Tensor, labels: torch.Tensor) -> None:
        """Raises :class:`~torchrl_nrt.errors.LabelError` unless ``labels`` is bool ``[*u.shape, P]``."""
        if labels.dtype != torch.bool:
            raise LabelError(f"labels must be a bool tensor, got dtype {labels.dtype!r}")
        if labels.ndim == 0 or labels.shape[-1] != self.num_props:
            raise LabelError(
                f"labels must have {self.num_props} entries in their last dim (one per proposition), "
                f"got shape {tuple(labels.shape)!r}"
            )
        if labels.shape[:-1] != u.shape:
            raise LabelError(
                f"labels of shape {tuple(labels.shape)!r} do not match states of shape {tuple(u.shape)!r}: "
                f"expected labels of shape {(*u.shape, self.num_props)!r}"
            )

    def label_bits(self, labels: torch.Tensor) -> torch.Tensor:
        """``sum_i labels[..., i] << i`` for bool ``[..., P]`` labels, as one matrix-vector product.

        On the CPU the bool labels are viewed (not copied) as uint8 when ``P <= 8`` (codes fit a byte),
        else converted to int32; other devices have no integer matmul and use float32 (exact below
        ``2**24``).
        """
        if labels.device.type == "cpu":
            if self.powers_uint8 is not None:
                return labels.view(torch.uint8) @ self.powers_uint8
            return labels.to(torch.int32) @ self.powers_int32
        return (labels.to(torch.float32) @ self.powers_float).to(torch.int64)

    def _flat_index(self, u: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """The positions ``u * 2**P + label_bits`` of ``flat_step`` / ``flat_next`` for ``u`` on ``labels``."""
        return torch.add(self.label_bits(labels), u, alpha=2**self.num_props)  # int64, as u

    def _table_step(self, u: torch.Tensor, labels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        packed = torch.take(self.flat_step, self._flat_index(u, labels))
        return packed >> self.transition_bits, packed & self._transition_mask

    def transition(self, u: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Transition ids taken from state indices ``u`` on ``labels`` (bool ``[*u.shape, P]``)."""
        self.check_labels(u, labels)
        if self.mode == "table":
            return self._table_step(u, labels)[1]
        stay = u + self.num_edges
        if self.num_edges == 0:
            return stay
        lab = labels.unsqueeze(-2)
        clause_ok = ~((lab & self.clause_neg).any(-1) | (~lab & self.clause_pos).any(-1))
        fires = (clause_ok.to(self.clause_to_edge.dtype) @ self.clause_to_edge > 0) & (
            self.edge_source == u.unsqueeze(-1)
        )
        first = fires.to(torch.uint8).argmax(-1)  # argmax returns the first maximum: the earliest edge
        return torch.where(fires.any(-1), first, stay)

    def step(self, u: torch.Tensor, labels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(next state indices, transition ids)`` from state indices ``u`` on ``labels``."""
        if self.mode == "table":
            self.check_labels(u, labels)
            return self._table_step(u, labels)
        transition = self.transition(u, labels)
        return self.transition_target[transition], transition

    def next_state(self, u: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """The next state indices of :meth:`step` alone (in table mode one lookup in ``flat_next``)."""
        if self.mode == "table":
            self.check_labels(u, labels)
            return torch.take(self.flat_next, self._flat_index(u, labels))
        return self.transition_target[self.transition(u, labels)]

    def fused_step(self) -> Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
        """:meth:`step` through ``torch.compile``: one fused kernel per batch shape, compiled on first use.

        Compiling costs time once per batch shape and pays only for large batches; where it does is
        measured by ``benchmarks/bench_next_state.py`` (figures in ``docs/benchmarks.md``).
        """
        return torch.compile(self.step, dynamic=False)
