from __future__ import annotations

import random

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from torchrl_nrt.errors import LabelError
from torchrl_nrt.rm.compiled import CompiledRewardMachine
from torchrl_nrt.rm.reference import ReferenceStepper

from .strategies import machines, random_machine


def reference_trace(rm, labels):
    """Next states and transitions of the reference stepper for labels [T, B, P], u0 everywhere."""
    ref = ReferenceStepper(rm)
    steps, batch, _ = labels.shape
    states = torch.empty(steps, batch, dtype=torch.int64)
    transitions = torch.empty_like(states)
    for b in range(batch):
        u = rm.initial_index
        for t in range(steps):
            props = frozenset(p for p, on in zip(rm.propositions, labels[t, b].tolist(), strict=True) if on)
            u, tr = ref.step(u, props)
            states[t, b], transitions[t, b] = u, tr
    return states, transitions


def compiled_trace(compiled, rm, labels):
    u = torch.full(labels.shape[1:2], rm.initial_index)
    states, transitions = [], []
    for row in labels:
        u, tr = compiled.step(u, row)
        states.append(u)
        transitions.append(tr)
    return torch.stack(states), torch.stack(transitions)


@pytest.mark.parametrize("mode_bits", [12, 0])  # table mode, clause mode
@pytest.mark.parametrize("seed", range(5))
def test_compiled_matches_reference_on_random_streams(seed, mode_bits):
    rng = random.Random(seed)
    props = ["a", "b", "c", "d", "grab"][: rng.randint(1, 5)]
    rm = random_machine(rng, rng.randint(2, 7), props, rng.randint(1, 14))
    compiled = CompiledRewardMachine(rm, max_table_bits=mode_bits)
    assert compiled.mode == ("table" if mode_bits else "clauses")
    gen = torch.Generator().manual_seed(seed)
    labels = torch.rand(200, 16, len(props), generator=gen) < 0.35  # 3,200 label vectors
    got = compiled_trace(compiled, rm, labels)
    want = reference_trace(rm, labels)
    assert torch.equal(got[0], want[0]) and torch.equal(got[1], want[1])


@settings(max_examples=60, deadline=None)
@given(machines(), st.integers(0, 2**31 - 1))
def test_table_and_clauses_agree_with_reference_on_random_machines(rm, seed):
    gen = torch.Generator().manual_seed(seed)
    u = torch.randint(len(rm.states), (64,), generator=gen)
    labels = torch.rand(64, len(rm.propositions), generator=gen) < 0.5
    table_rm, clause_rm = CompiledRewardMachine(rm), CompiledRewardMachine(rm, max_table_bits=-1)
    table, clauses = table_rm.step(u, labels), clause_rm.step(u, labels)
    ref = ReferenceStepper(rm)
    want = [
        ref.step(ui, frozenset(p for p, on in zip(rm.propositions, row, strict=True) if on))
        for ui, row in zip(u.tolist(), labels.tolist(), strict=True)
    ]
    assert list(zip(table[0].tolist(), table[1].tolist(), strict=True)) == want
    assert list(zip(clauses[0].tolist(), clauses[1].tolist(), strict=True)) == want
    next_states = [w[0] for w in want]  # next_state alone: the states of step, in both modes and through the machine
    assert table_rm.next_state(u, labels).tolist() == clause_rm.next_state(u, labels).tolist() == next_states
    assert rm.next_state(u, labels).tolist() == next_states


def test_any_batch_shape(cheetah_rm):
    u = torch.zeros(2, 3, 4, dtype=torch.int64)
    labels = torch.zeros(2, 3, 4, 5, dtype=torch.bool)
    labels[..., 1] = True  # 'c'
    assert cheetah_rm.next_state(u, labels).shape == (2, 3, 4)
    assert (cheetah_rm.next_state(u, labels) == 1).all()
    scalar = cheetah_rm.next_state(torch.tensor(0), torch.tensor([False, True, False, False, False]))
    assert scalar.shape == () and scalar.item() == 1


def test_label_errors_are_typed(cheetah_rm):
    u = torch.zeros(3, dtype=torch.int64)
    with pytest.raises(LabelError, match=r"labels must be a bool tensor, got dtype torch\.float32"):
        cheetah_rm.next_state(u, torch.zeros(3, 5))
    with pytest.raises(
        LabelError, match=r"labels must have 5 entries in their last dim \(one per proposition\), got shape \(3, 4\)"
    ):
        cheetah_rm.next_state(u, torch.zeros(3, 4, dtype=torch.bool))
    with pytest.raises(LabelError, match=r"labels of shape \(2, 5\) do not match states of shape \(3,\)"):
        cheetah_rm.next_state(u, torch.zeros(2, 5, dtype=torch.bool))


def test_buffers_follow_to(cheetah_rm):
    compiled = cheetah_rm.compile()
    names = {name for name, _ in compiled.named_buffers()}
    assert {"next_table", "transition_target", "terminal"} <= names
    assert compiled.next_table.shape == (6, 2**5)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_stepping_matches_cpu(nchain_rm):
    labels = torch.rand(4096, 6) < 0.3
    u = torch.randint(6, (4096,))
    cpu = nchain_rm.step(u, labels)
    gpu = nchain_rm.step(u.cuda(), labels.cuda())
    assert gpu[0].device.type == "cuda"
    assert torch.equal(cpu[0], gpu[0].cpu()) and torch.equal(cpu[1], gpu[1].cpu())


def test_fused_step_matches_eager(nchain_rm):
    compiled = nchain_rm.compile()
    fused = compiled.fused_step()
    gen = torch.Generator().manual_seed(0)
    u = torch.randint(len(nchain_rm.states), (512,), generator=gen)
    labels = torch.rand(512, len(nchain_rm.propositions), generator=gen) < 0.3
    eager = compiled.step(u, labels)
    out = fused(u, labels)
    assert torch.equal(out[0], eager[0]) and torch.equal(out[1], eager[1])
