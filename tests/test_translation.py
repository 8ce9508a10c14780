from __future__ import annotations

import json
import math
import random
import subprocess
import sys
import warnings

import networkx as nx
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from torchrl_nrt import RewardMachine
from torchrl_nrt.envs import load_rm, load_source, make_env, paired_source
from torchrl_nrt.errors import NRTError, RewardTableError
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.rm.text_format import Edge
from torchrl_nrt.translation import (
    MatchError,
    all_rm_homomorphisms,
    all_rm_isomorphisms,
    approximate_match,
    is_rm_isomorphic,
    match,
    translate,
)
from torchrl_nrt.translation.artifact import SourceArtifact
from torchrl_nrt.translation.estimates import ProductValues, potentials_from_rollout
from torchrl_nrt.translation.matching import state_kinds, transition_graph
from torchrl_nrt.translation.potentials import machine_values

from .nrt_cli import nrt
from .strategies import machines

MUJOCO = ["SparseHalfCheetah", "SparseHopper", "SparseCheetahDMC"]  # the A.3 machine (SparseAnt: eight checkpoints)


def assert_valid(source, target, state_map, kind):
    """The map keeps kinds and edges (iso: both ways; homo: smaller edges become image-free paths)."""
    ks, kt = state_kinds(source), state_kinds(target)
    gs, gt = transition_graph(source), transition_graph(target)
    images = [v for v in state_map.values() if v is not None]
    assert len(images) == len(set(images)), "not injective"
    assert set(state_map) == set(target.states)
    for t, s in state_map.items():
        if s is not None:
            assert kt[t] == ks[s]
    assert state_map[target.initial_state] == source.initial_state
    if kind == "isomorphic":
        assert len(images) == len(source.states)
        assert {(state_map[u], state_map[v]) for u, v in gt.edges} == set(gs.edges)
        return
    if len(target.states) <= len(source.states):
        small, large, m = gt, gs, state_map
    else:
        small, large = gs, gt
        m = {s: t for t, s in state_map.items() if s is not None}
    image = set(m.values())
    for u, v in small.edges:
        inner = large.subgraph((set(large) - image) | {m[u], m[v]})
        assert nx.has_path(inner, m[u], m[v]), f"edge {u}->{v} is not a path {m[u]}->{m[v]}"


def test_matching_and_translation_load_without_torchrl_and_every_name_resolves():
    code = (
        "import sys\n"
        "from torchrl_nrt.translation import SourceArtifact, match, translate\n"
        "loaded = sorted({'torchrl', 'tensordict'} & set(sys.modules))\n"
        "assert not loaded, f'matching and translation imported {loaded}'\n"
        "import torchrl_nrt.translation as t\n"
        "assert all(getattr(t, n) is not None for n in t.__all__)\n"
        "assert set(t.__all__) <= set(dir(t))\n"
        "try:\n"
        "    t.no_such_name\n"
        "except AttributeError as e:\n"
        "    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "module 'torchrl_nrt.translation' has no attribute 'no_such_name'"


# ---------------------------------------------------------------- the paper's pairs
def test_nchain5_to_nchain9_is_isomorphic_in_checkpoint_order():
    found = match(load_rm("NChain-5"), load_rm("NChain-9"))
    assert found.kind == "isomorphic"
    assert found.state_map == {s: s for s in range(6)}
    assert found.proposition_map == {p: p for p in ("a", "b", "c", "d", "g", "grab")}
    assert_valid(load_rm("NChain-5"), load_rm("NChain-9"), found.state_map, found.kind)


@pytest.mark.parametrize("target", MUJOCO)
def test_nchain_f_to_sparse_mujoco_is_homomorphic(target):
    source = load_rm("NChain-F")
    found = match(source, load_rm(target))
    assert found.kind == "homomorphic"
    assert found.state_map == {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 6}  # the goal maps to F's terminal
    assert found.proposition_map == {"c": "A", "e": "B", "f": "C", "g": "D", "a": "F"}
    assert_valid(source, load_rm(target), found.state_map, found.kind)
    assert len(list(all_rm_homomorphisms(source, load_rm(target)))) == 5  # which stage is skipped


def test_nchain_f_onto_sparse_ants_eight_checkpoints_pays_every_checkpoint():
    """SparseAnt's default chain has more states than NChain-F: a homomorphic match, the rest interpolated."""
    source, target = load_source("NChain-F"), load_rm("SparseAnt")
    found = match(source.rm, target)
    assert found.kind == "homomorphic" and len(target.states) == 10
    assert found.state_map[0] == 0 and found.state_map[9] == 6  # start to start, goal to F's terminal
    assert None in found.state_map.values()  # some checkpoints have no source state
    table = translate(source.potentials, found, target, gamma=source.gamma, shaping="progress")
    phi = table.potentials.tolist()
    assert phi[0] == 0.0 and all(b > a for a, b in zip(phi[:9], phi[1:9], strict=False))  # every checkpoint pays


def test_sign_pairs_are_isomorphic_and_the_trap_maps_to_the_trap():
    found = match(load_rm("TextSign"), load_rm("MiniworldSign"))
    assert found.kind == "isomorphic" and found.state_map == {0: 0, 1: 1, 2: 2, 3: 3}
    trap = match(load_rm("SignWithTrap"), load_rm("MiniworldSignWithTrap"))
    assert trap.kind == "isomorphic" and trap.state_map[4] == 4 and trap.proposition_map["trap"] == "trap"
    assert state_kinds(load_rm("SignWithTrap"))[4] == "failing"


def test_accepting_and_failing_terminals_never_mix():
    # one machine whose only terminal is accepting, one whose only terminal is a failing trap
    good = RewardMachine.from_text("0\n[1]\n(0, 1, 'a', ConstantRewardFunction(1))\n")
    bad = RewardMachine.from_text("0\n[1]\n(0, 1, 'a', ConstantRewardFunction(-10))\n")
    assert not is_rm_isomorphic(good, bad)
    with pytest.raises(
        MatchError,
        match=r"state kinds: source \{'accepting': 1, 'initial': 1\}, target \{'failing': 1, 'initial': 1\}",
    ):
        match(good, bad)


def test_no_match_error_names_sizes_and_degrees():
    with pytest.raises(
        MatchError,
        match=r"sizes: source 6 states / 9 edges, target 6 / 5; .*out-degrees: source \[0, 1, 2, 2, 2, 2\]",
    ):
        match(load_rm("NChain-5"), load_rm("SparseHopper"))


def test_approximate_mode_reports_a_score():
    found = match(load_rm("NChain-5"), load_rm("SparseHopper"), approximate=True)
    assert found.kind == "approximate" and 0.0 <= found.score < 1.0
    assert found.state_map[0] == 0 and found.state_map[5] == 5  # initial and accepting kept by the kind costs
    exact = approximate_match(load_rm("TextSign"), load_rm("MiniworldSign"))
    assert exact.score == 1.0


# ---------------------------------------------------------------- random machines, permuted and relabelled
def permuted(rm, seed):
    rng = random.Random(seed)
    ids = list(rm.states)
    new_ids = rng.sample(range(100, 100 + 3 * len(ids)), len(ids))
    rename = dict(zip(ids, new_ids, strict=True))
    props = {p: f"q{i}" for i, p in enumerate(rng.sample(list(rm.propositions), len(rm.propositions)))}
    text = rm.to_text()
    edges = [
        Edge(rename[e.source], rename[e.target], _relabel(e.formula, props), e.reward) for e in rm.edges
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = RewardMachine(rename[rm.initial_state], [rename[t] for t in rm.terminal_states], edges)
    assert text  # the original is untouched
    return out, rename


def _relabel(formula, props):
    from torchrl_nrt.rm.formula import Formula

    text = formula.to_text()
    for old, new in sorted(props.items(), key=lambda kv: -len(kv[0])):
        text = _replace_word(text, old, new)
    return Formula.parse(text)


def _replace_word(text, old, new):
    import re

    return re.sub(rf"\b{re.escape(old)}\b", new, text)


@settings(max_examples=60, deadline=None)
@given(machines(max_states=6), st.integers(0, 10_000))
def test_random_machines_match_their_permuted_copies(rm, seed):
    copy, rename = permuted(rm, seed)
    maps = list(all_rm_isomorphisms(rm, copy))
    graph = transition_graph(rm)
    reachable_initial = graph.nodes[rm.initial_state]["kind"] == "initial"
    assert reachable_initial
    assert maps, "a permuted copy must be isomorphic"
    for m in maps:
        assert_valid(rm, copy, m, "isomorphic")
    assert {rename[s]: s for s in rm.states} in maps
    chosen = match(rm, copy)
    assert chosen.kind == "isomorphic"
    assert_valid(rm, copy, chosen.state_map, chosen.kind)


# ---------------------------------------------------------------- potentials
def test_machine_values_on_a_chain_are_discounted_goal_rewards():
    values = machine_values(load_rm("NChain-F"), gamma=0.5).as_dict()
    assert values == {0: 31.25, 1: 62.5, 2: 125.0, 3: 250.0, 4: 500.0, 5: 1000.0, 6: 0.0}


def test_product_values_of_nchain5_follow_the_shortest_path():
    pv = ProductValues(make_env("NChain-5", max_steps=1000), gamma=0.9)
    r = 1 - 1 / 1000  # the first step's reward, with the step counter frozen
    phi = pv.potentials().as_dict()
    # g -> a -> b -> grab: 3 steps from the start (state 0); from c (state 3) one more, from d (4) two more
    assert phi[0] == pytest.approx(0.9**2 * r) and phi[2] == pytest.approx(r)
    assert phi[3] == pytest.approx(0.9**3 * r) and phi[4] == pytest.approx(0.9**4 * r)


def q_learning_nchain5(steps=600, batch=64, gamma=0.9, seed=0):
    """Tabular Q-learning on the batched NChain-5 (positions × RM states), ε-greedy."""
    torch.manual_seed(seed)
    env = make_env("NChain-5", batch_size=[batch], max_steps=1000)
    q = torch.zeros(5, 6, 3)
    td = env.reset()
    samples = []
    for _ in range(steps):
        pos, u = td["position"], td["rm_state"]
        greedy = q[pos, u].argmax(-1)
        action = torch.where(torch.rand(batch) < 0.3, torch.randint(3, (batch,)), greedy)
        out = env.step(td.set("action", action))
        nxt = out["next"]
        target = (
            nxt["reward"].squeeze(-1)
            + gamma * (~nxt["terminated"].squeeze(-1)) * q[nxt["position"], nxt["rm_state"]].max(-1).values
        )
        q[pos, u, action] += 0.5 * (target - q[pos, u, action])
        samples.append(td.select("position", "used_steps", "rm_state").clone())
        td = env.step_mdp(out)
        td = env.reset(td.set("_reset", nxt["done"])) if nxt["done"].any() else td
    data = torch.stack(samples[-200:], 0)
    return q, data


def test_learned_potentials_on_nchain5_match_the_exact_product_values():
    q, data = q_learning_nchain5()
    rm = load_rm("NChain-5")
    learned = potentials_from_rollout(data, lambda td: q[td["position"], td["rm_state"]].max(-1).values, rm, gamma=0.9)
    exact = potentials_from_rollout(
        data, ProductValues(make_env("NChain-5", max_steps=1000), 0.9).value_of, rm, gamma=0.9
    )
    assert learned.unvisited == [] and exact.unvisited == []  # the terminal state (never a root sample) gets 0
    assert learned.as_dict()[5] == 0.0
    for s in range(5):
        assert learned.as_dict()[s] == pytest.approx(exact.as_dict()[s], abs=0.01)  # stated tolerance: 0.01
    assert torch.equal(learned.counts, exact.counts)


def test_unvisited_states_are_reported_not_zero():
    rm = load_rm("NChain-5")
    from tensordict import TensorDict

    data = TensorDict({"rm_state": torch.tensor([0, 0, 1])}, batch_size=[3])
    pots = potentials_from_rollout(data, lambda td: torch.tensor([1.0, 3.0, 5.0]), rm, gamma=0.9)
    assert pots.as_dict()[0] == 2.0 and pots.as_dict()[1] == 5.0
    assert pots.unvisited == [2, 3, 4] and math.isnan(pots.as_dict()[2]) and pots.as_dict()[5] == 0.0
    with pytest.raises(RewardTableError, match=r"target state 2 maps to source state 2, which has no potential"):
        translate(pots, match(rm, load_rm("NChain-9")), load_rm("NChain-9"), gamma=0.9)


# ---------------------------------------------------------------- translation (Eq. 7, 8, 9)
def discounted(values, gamma):
    return sum(gamma**t * v for t, v in enumerate(values))


@pytest.mark.parametrize(
    ("source", "target"), [("NChain-F", "SparseHopper"), ("NChain-5", "NChain-9"), ("TextSign", "SignWithTrap")]
)
def test_eq8_translated_sums_equal_the_source_sums_along_mapped_trajectories(source, target):
    src, tgt = load_rm(source), load_rm(target)
    gamma = 0.9
    pots = machine_values(src, gamma)
    found = match(src, tgt)
    table = translate(pots, found, tgt, gamma=gamma, scale=2.0, shaping="paper")
    compiled = tgt.compile()
    gen = torch.Generator().manual_seed(0)
    for _ in range(20):
        u = torch.tensor(tgt.initial_index)
        rewards, states = [], [tgt.initial_state]
        for _ in range(30):
            labels = torch.rand(len(tgt.propositions), generator=gen) < 0.3
            u_next, t = compiled.step(u, labels)
            ended = bool(compiled.terminal[u_next])
            rewards.append(float(table.reward(u, u_next, t, torch.tensor(ended))))
            states.append(tgt.states[int(u_next)])
            u = u_next
            if ended:
                break
        phi = pots.as_dict()
        mapped = [found.state_map[s] for s in states]
        if any(m is None for m in mapped):  # left the map (the trap): the target's own rewards apply (Eq. 9)
            assert rewards[-1] == pytest.approx(RewardTable.from_machine(tgt).constant_coef[int(t)].item())
            continue
        end = 0.0 if ended else gamma ** (len(states) - 1) * phi[mapped[-1]]
        assert discounted(rewards, gamma) == pytest.approx(2.0 * (end - phi[mapped[0]]), rel=1e-5, abs=1e-4)


def test_translated_table_runs_in_the_target_env():
    from torchrl.envs.utils import check_env_specs

    from torchrl_nrt.transforms import RewardMachineReward

    src, tgt = load_rm("NChain-5"), load_rm("NChain-9")
    table = translate(machine_values(src, 0.9), match(src, tgt), tgt, gamma=0.9, shaping="paper")
    env = make_env("NChain-9")
    env.append_transform(RewardMachineReward(table))
    check_env_specs(env, break_when_any_done="both")
    actions = iter([0, 0, 0, 0, 2])
    data = env.rollout(5, lambda td: td.set("action", torch.tensor(next(actions))))
    shaped = data["next", "shaped_reward"].squeeze(-1)
    # with φ = V of the source machine, staying costs (γ - 1)φ and advancing along the optimal path pays 0
    assert shaped[0].item() == pytest.approx((0.9 - 1) * 0.81)
    assert shaped[1].item() == pytest.approx(0.0, abs=1e-6)
    # the grab ends the episode: the env's reward minus φ(b) = 1
    assert shaped[-1].item() == pytest.approx(data["next", "reward"][-1].item() - 1.0)


# ---------------------------------------------------------------- artifact and CLI
def test_artifact_round_trip_and_errors(tmp_path):
    art = SourceArtifact.from_potentials(machine_values(load_rm("NChain-F"), 0.9), {"env": "NChain-F"})
    back = SourceArtifact.load(art.save(tmp_path / "a.json"))
    assert (
        back.rm == art.rm
        and back.potentials == pytest.approx(art.potentials)
        and back.provenance == {"env": "NChain-F"}
    )
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "torchrl_nrt.source/1", "machine": "0\n[1]\n", "gamma": 0.9}))
    with pytest.raises(NRTError, match=r"bad\.json: missing key 'potentials'"):
        SourceArtifact.load(bad)
    bad.write_text("{not json")
    with pytest.raises(NRTError, match=r"bad\.json: not JSON"):
        SourceArtifact.load(bad)
    bad.write_text(json.dumps({"format": "something/9"}))
    with pytest.raises(NRTError, match=r"not a source artifact \(format 'something/9'"):
        SourceArtifact.load(bad)


def machine_file(name):
    from importlib import resources

    from torchrl_nrt.envs import env_spec

    return str(resources.files("torchrl_nrt.envs") / "machines" / env_spec(name).machine)


def test_cli_match_json_and_failure():
    ok = nrt("match", machine_file("NChain-F"), machine_file("SparseHopper"), "--json")
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout) == {
        "kind": "homomorphic",
        "state_map": {"0": 0, "1": 1, "2": 2, "3": 3, "4": 4, "5": 6},
        "proposition_map": {"a": "F", "c": "A", "e": "B", "f": "C", "g": "D"},
        "score": 1.0,
    }
    text = nrt("match", machine_file("NChain-F"), machine_file("SparseHopper"))
    assert "target state 5 -> source state 6" in text.stdout.splitlines()
    assert "target proposition 'a' -> source proposition 'F'" in text.stdout.splitlines()
    fail = nrt("match", machine_file("NChain-5"), machine_file("SparseHopper"))
    assert fail.returncode == 1 and "no isomorphic or homomorphic match" in fail.stderr
    approx = nrt("match", machine_file("NChain-5"), machine_file("SparseHopper"), "--json", "--approximate")
    assert json.loads(approx.stdout)["kind"] == "approximate"


def test_cli_translate_writes_a_table(tmp_path):
    art = SourceArtifact.from_potentials(machine_values(load_rm("NChain-F"), 0.9), {"env": "NChain-F"}).save(
        tmp_path / "s.json"
    )
    out = tmp_path / "t.json"
    target = ["--target", machine_file("SparseHalfCheetah"), "-o", str(out)]
    result = nrt("translate", "--source", str(art), *target, "--scale", "0.5", "--shaping", "paper")
    assert result.returncode == 0, result.stderr
    data = json.loads(out.read_text())
    table = RewardTable.from_json(data)
    assert table.potentials.tolist()[5] == 0.0 and table.potentials[4].item() == pytest.approx(0.5 * 900.0)
    assert table.gamma == pytest.approx(0.9) and table.terminal_potential == "zero"
    assert data["match"]["kind"] == "homomorphic"
    result = nrt("translate", "--source", str(art), *target, "--fraction", "0.2")
    assert result.returncode == 0, result.stderr
    table = RewardTable.from_json(json.loads(out.read_text()))
    assert table.potentials.tolist()[0] == 0.0 and table.potentials[4].item() == pytest.approx(0.2 * 1000.0)
    assert table.gamma == 1.0 and table.terminal_potential == "keep"
    assert table.failure_penalty == pytest.approx(100.0)
    args = ("translate", "--source", str(art), "--target", machine_file("SparseHopper"), "-o", str(out))
    result = nrt(*args, "--failure", "0", "--terminal-potential", "zero")
    assert result.returncode == 0, result.stderr
    table = RewardTable.from_json(json.loads(out.read_text()))
    assert table.failure_penalty == 0.0 and table.terminal_potential == "zero" and table.gamma == 1.0


@pytest.mark.parametrize("name", ["NChain-5", "NChain-F", "TextSign", "SignWithTrap"])
def test_shipped_source_artifacts(name):
    art = load_source(name)
    assert art.rm == load_rm(name)
    assert art.provenance["env"] == name and art.provenance["greedy_return"] > 0
    assert not any(math.isnan(v) for v in art.potentials.values())
    # potentials grow toward the goal along the task's main path (Eq. 5: φ grows with V)
    path = {
        "NChain-5": [0, 1, 2], "NChain-F": [0, 1, 2, 3, 4, 5], "TextSign": [0, 1, 2], "SignWithTrap": [0, 1, 2]
    }[name]
    values = [art.potentials[s] for s in path]
    assert values == sorted(values)


@pytest.mark.parametrize(
    "target",
    ["NChain-9", "SparseHalfCheetah", "SparseHopper", "SparseCheetahDMC", "MiniworldSign", "MiniworldSignWithTrap"],
)
def test_paired_sources_match_every_target_state(target):
    """The paper's pairs: the paired source's machine matches the target's exactly, no state left unmapped."""
    found = match(load_source(paired_source(target)).rm, load_rm(target))
    assert found.kind in ("isomorphic", "homomorphic")
    assert None not in found.state_map.values() and sorted(found.state_map) == list(range(len(load_rm(target).states)))


def test_paired_source_of_an_unpaired_target():
    with pytest.raises(
        NRTError, match=r"no source task is paired with 'TextSign'; paired targets: \['MiniworldSign', "
    ):
        paired_source("TextSign")


def test_learned_nchain5_potentials_are_close_to_exact():
    art = load_source("NChain-5")
    exact = ProductValues(make_env("NChain-5", max_steps=100), 0.9).potentials().as_dict()
    for s in range(5):
        # learned with the time-dependent reward 1 - used/100, exact with the first step's reward
        assert art.potentials[s] == pytest.approx(exact[s], abs=0.03)


def test_cli_draw_with_match(tmp_path):
    out = tmp_path / "m.png"
    result = nrt("draw", machine_file("NChain-F"), "--match", machine_file("SparseHopper"), "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert out.read_bytes()[:4] == b"\x89PNG" and out.stat().st_size > 20_000


def subdivided(rm, seed):
    """``rm`` with one edge ``u -> v`` (``u != v``) split into ``u -> w -> v`` through a new state ``w``."""
    rng = random.Random(seed)
    candidates = [i for i, e in enumerate(rm.edges) if e.source != e.target]
    if not candidates:
        return None
    i = rng.choice(candidates)
    e = rm.edges[i]
    w = max(rm.states) + 1
    edges = (
        list(rm.edges[:i])
        + [Edge(e.source, w, e.formula, e.reward), Edge(w, e.target, e.formula, e.reward)]
        + list(rm.edges[i + 1 :])
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return RewardMachine(rm.initial_state, rm.terminal_states, edges)


@settings(max_examples=60, deadline=None)
@given(machines(max_states=6), st.integers(0, 10_000))
def test_random_machines_embed_homomorphically_into_a_longer_copy(rm, seed):
    longer = subdivided(rm, seed)
    if longer is None:
        return
    for source, target in ((longer, rm), (rm, longer)):  # the smaller side is the target, then the source
        maps = list(all_rm_homomorphisms(source, target))
        assert maps, "the shorter machine must embed into the one with a split edge"
        for m in maps[:20]:
            assert_valid(source, target, m, "homomorphic")
        chosen = match(source, target)
        assert_valid(source, target, chosen.state_map, chosen.kind)


# ---------------------------------------------------------------- progress shaping (the default)
@pytest.mark.parametrize(
    ("source", "target"), [("NChain-F", "SparseHalfCheetah"), ("NChain-5", "NChain-9"), ("TextSign", "SignWithTrap")]
)
def test_progress_potentials_start_at_zero_keep_the_order_and_span_the_fraction(source, target):
    src, tgt = load_rm(source), load_rm(target)
    pots = machine_values(src, 0.9)
    found = match(src, tgt)
    paper = translate(pots, found, tgt, gamma=0.9, shaping="paper")
    table = translate(pots, found, tgt, fraction=0.25, agent_gamma=0.99, shaping="progress")
    kinds = state_kinds(tgt)
    phi = dict(zip(tgt.states, table.potentials.tolist(), strict=True))
    raw = dict(zip(tgt.states, paper.potentials.tolist(), strict=True))
    inner = [s for s in tgt.states if kinds[s] in ("initial", "inner") and found.state_map.get(s) is not None]
    acyclic = nx.is_directed_acyclic_graph(transition_graph(tgt))
    assert table.gamma == (1.0 if acyclic else 0.99) and table.terminal_potential == "keep"
    for a in inner:  # the source's ordering of states is kept (an affine map with a positive factor)
        for b in inner:
            assert (phi[a] > phi[b]) == (raw[a] > raw[b])
    assert min(phi[s] for s in inner) == 0.0  # non-negative, the lowest inner state at 0
    if acyclic:  # the chains start at their lowest state
        assert phi[tgt.initial_state] == 0.0
    task = max(e.reward.coefficients[0] for e in tgt.edges)
    assert max(phi[s] for s in inner) - min(phi[s] for s in inner) == pytest.approx(0.25 * task, rel=1e-5)
    for s, kind in kinds.items():
        if kind == "accepting":
            assert phi[s] == pytest.approx(max(phi[i] for i in inner))
        if kind == "failing" and found.state_map.get(s) is not None:
            assert phi[s] == pytest.approx(min(phi[i] for i in inner))


def test_progress_shaping_sums_to_the_progress_made_even_on_termination():
    src, tgt = load_rm("NChain-F"), load_rm("SparseHalfCheetah")
    table = translate(machine_values(src, 0.9), match(src, tgt), tgt)
    compiled = tgt.compile()
    gen = torch.Generator().manual_seed(1)
    for episode in range(30):
        u = torch.tensor(tgt.initial_index)
        total = 0.0
        for step in range(40):
            labels = torch.rand(len(tgt.propositions), generator=gen) < 0.4
            u_next, t = compiled.step(u, labels)
            # the env may also terminate on its own (e.g. an unhealthy Ant): the progress is kept,
            # and the fall pays the failure penalty (0.1 x the task reward of 1000)
            fell = episode % 3 == 0 and step == 10 and not bool(compiled.terminal[u_next])
            ended = bool(compiled.terminal[u_next]) or fell
            total += float(table.reward(u, u_next, t, torch.tensor(ended), control=torch.tensor(0.0)))
            u = u_next
            if ended:
                break
        progress = float(table.potentials[u] - table.potentials[tgt.initial_index])
        assert total == pytest.approx(progress - (100.0 if fell else 0.0), abs=1e-3)
        assert progress >= 0.0
    assert table.failure_penalty == 100.0


def test_progress_shaping_with_a_zero_terminal_potential_takes_the_progress_back_on_termination():
    """``terminal_potential="zero"`` under progress shaping: an ended episode's shaping sums to −φ(u0) = 0."""
    src, tgt = load_rm("NChain-F"), load_rm("SparseHalfCheetah")
    pots, found = machine_values(src, 0.9), match(src, tgt)
    kept = translate(pots, found, tgt)
    table = translate(pots, found, tgt, terminal_potential="zero")
    assert table.terminal_potential == "zero" and table.gamma == 1.0
    assert torch.equal(table.potentials, kept.potentials)  # only the end differs
    compiled = tgt.compile()
    u = torch.tensor(tgt.initial_index)
    totals = {"zero": 0.0, "keep": 0.0}
    for prop in ["c", "e", "f", "g", "a"]:  # the checkpoints in order, then the goal
        labels = torch.tensor([p == prop for p in tgt.propositions])
        u_next, t = compiled.step(u, labels)
        done = torch.tensor(bool(compiled.terminal[u_next]))
        for name, tab in (("zero", table), ("keep", kept)):
            totals[name] += float(tab.reward(u, u_next, t, done, control=torch.tensor(0.0)))
        u = u_next
    assert bool(compiled.terminal[u])
    assert totals["zero"] == pytest.approx(0.0, abs=1e-3)  # progress paid on the way, all taken back at the goal
    assert totals["keep"] == pytest.approx(500.0, abs=1e-3)  # fraction 0.5 x 1000 kept
    with pytest.raises(
        RewardTableError, match=r"terminal_potential must be one of \('zero', 'keep'\) or None, got 'drop'"
    ):
        translate(pots, found, tgt, terminal_potential="drop")


def test_failure_penalty_share_of_the_task_reward():
    src, tgt = load_rm("NChain-F"), load_rm("SparseHopper")
    pots, found = machine_values(src, 0.9), match(src, tgt)
    assert translate(pots, found, tgt, failure=0.25).failure_penalty == 250.0
    assert translate(pots, found, tgt, failure=0.0).failure_penalty == 0.0
    assert translate(pots, found, tgt, shaping="paper", gamma=0.9).failure_penalty == 0.0  # the paper's reading: none
    with pytest.raises(RewardTableError, match=r"failure must be a finite number >= 0, got -0.5"):
        translate(pots, found, tgt, failure=-0.5)


@pytest.mark.parametrize("failure", [0.1, 0.0])
def test_a_step_into_the_trap_pays_the_failure_penalty(failure):
    """Failing terminals take φ(u0): the penalty is what makes the trap cost something from the start."""
    art, tgt = load_source("SignWithTrap"), load_rm("MiniworldSignWithTrap")
    table = translate(art.potentials, match(art.rm, tgt), tgt, source_gamma=art.gamma, failure=failure)
    phi, penalty = table.potentials.tolist(), failure * 1000.0
    assert phi[4] == phi[0] == 0.0 and phi[3] == phi[2] > phi[1] > 0.0  # trap = start, goal = last inner state
    ends = {tgt.transition_endpoints(t): t for t in range(tgt.num_transitions)}

    def paid(u, v):
        t = torch.tensor(ends[(u, v)])
        return float(table.reward(torch.tensor(u), torch.tensor(v), t, torch.tensor(v in (3, 4))))

    for u in (0, 1, 2):  # into the trap: the penalty on top of losing the progress made
        assert paid(u, 4) == pytest.approx(-penalty - phi[u])
    assert paid(2, 3) == pytest.approx(phi[3] - phi[2])  # the goal: no penalty (its own 1000 is the env's)
    assert paid(0, 1) == pytest.approx(phi[1]) and paid(1, 1) == 0.0


def test_translate_rejects_bad_options():
    src, tgt = load_rm("NChain-F"), load_rm("SparseHopper")
    pots, found = machine_values(src, 0.9), match(src, tgt)
    with pytest.raises(
        RewardTableError, match=r"shaping must be one of \('auto', 'progress', 'paper'\), got 'potential'"
    ):
        translate(pots, found, tgt, shaping="potential")
    with pytest.raises(RewardTableError, match=r"shaping='paper' needs gamma"):
        translate(pots.as_dict(), found, tgt, shaping="paper")  # a plain mapping carries no γ
    with pytest.raises(RewardTableError, match=r"fraction must be a positive number, got -1.0"):
        translate(pots, found, tgt, fraction=-1.0)


def test_terminal_potential_is_checked_and_round_trips_through_json():
    src, tgt = load_rm("NChain-F"), load_rm("SparseHopper")
    table = translate(machine_values(src, 0.9), match(src, tgt), tgt)
    again = RewardTable.from_json(table.to_json(tgt))
    assert again.terminal_potential == "keep" and torch.equal(again.potentials, table.potentials)
    old = {k: v for k, v in table.to_json().items() if k != "terminal_potential"}  # a table written before the option
    assert RewardTable.from_json(old).terminal_potential == "zero"
    with pytest.raises(RewardTableError, match=r"terminal_potential must be one of \('zero', 'keep'\), got 'drop'"):
        RewardTable(table.coefficients, table.shaping, table.potentials, 1.0, "drop")


def test_progress_shaping_on_a_machine_with_cycles_uses_the_agents_gamma_so_round_trips_do_not_pay():
    src, tgt = load_rm("NChain-5"), load_rm("NChain-9")
    pots, found = machine_values(src, 0.9), match(src, tgt)
    with pytest.raises(
        RewardTableError, match=r"the target machine has cycles between distinct states.*pass agent_gamma"
    ):
        translate(pots, found, tgt, shaping="progress")
    gamma = 0.99
    table = translate(pots, found, tgt, agent_gamma=gamma, shaping="progress")
    assert table.gamma == gamma
    rise = translate(pots, found, tgt, gamma=1.0, shaping="progress")  # what γ_R = 1 would pay
    phi = table.potentials
    checked = 0
    for a, b in nx.DiGraph(transition_graph(tgt)).edges:  # u -> v -> u, one step each, from φ(u) >= 0
        if (b, a) not in transition_graph(tgt).edges:
            continue
        ia, ib = tgt.state_index(a), tgt.state_index(b)
        def trip(t, ia=ia, ib=ib):
            return (
                float(t.gamma * t.potentials[ib] - t.potentials[ia])
                + gamma * float(t.gamma * t.potentials[ia] - t.potentials[ib])
            )
        assert trip(table) <= 1e-6 and phi[ia] >= 0
        checked += 1
        if phi[ib] > phi[ia]:
            assert trip(rise) > 0  # the exploit γ_R = 1 would open
    assert checked >= 2


def test_auto_shaping_is_progress_on_acyclic_machines_and_the_papers_on_cyclic_ones():
    chain = translate(
        machine_values(load_rm("NChain-F"), 0.9),
        match(load_rm("NChain-F"), load_rm("SparseHopper")),
        load_rm("SparseHopper"),
    )
    assert chain.gamma == 1.0 and chain.terminal_potential == "keep"
    src, tgt = load_rm("NChain-5"), load_rm("NChain-9")
    pots = machine_values(src, 0.9)
    auto = translate(pots, match(src, tgt), tgt)
    paper = translate(pots, match(src, tgt), tgt, gamma=0.9, shaping="paper")
    assert auto.gamma == 0.9 and auto.terminal_potential == "zero" and torch.equal(auto.potentials, paper.potentials)


def _chain(length: int, props: str, goal_reward: float = 1000.0) -> RewardMachine:
    """A chain 0 → 1 → ... → length (terminal), a stay edge in each inner state, the task reward at the end."""
    lines = ["0", f"[{length}]"]
    for i in range(length):
        lines.append(f"({i}, {i}, '!{props[i]}', ConstantRewardFunction(0))")
        lines.append(f"({i}, {i + 1}, '{props[i]}', ConstantRewardFunction({goal_reward if i == length - 1 else 0}))")
    return RewardMachine.from_text("\n".join(lines))


@pytest.mark.parametrize(("n", "m"), [(n, m) for n in range(3, 8) for m in range(2, n)])
def test_every_target_checkpoint_pays_under_progress_shaping(n, m):
    """A target chain of n edges with a source chain of m < n embedded: unmapped states get interpolated potentials."""
    from torchrl_nrt.translation.potentials import machine_values

    source, target = _chain(m, "abcdefgh"), _chain(n, "pqrstuvw")
    found = match(source, target)
    assert found.kind == "homomorphic" and None in found.state_map.values()
    phi = machine_values(source, 0.9).as_dict()
    table = translate(phi, found, target)
    values = table.potentials.tolist()
    inner = values[:n]
    assert inner[0] == 0.0
    assert all(b > a for a, b in zip(inner, inner[1:], strict=False)), values  # strictly rising along the chain
    assert values[n] == pytest.approx(max(inner))  # the accepting state keeps the top potential
    # the mapped inner states keep their progress-shaping values: offset to the start, span 0.5 x 1000
    mapped = {u: s for u, s in found.state_map.items() if s is not None and u < n}
    low, top = phi[found.state_map[0]], max(phi[s] for s in mapped.values())
    for u, s in mapped.items():
        assert values[u] == pytest.approx((phi[s] - low) * 500.0 / (top - low), rel=1e-5)
    assert bool(table.shaping.all())  # every transition is a shaped one now
    paper = translate(phi, found, target, shaping="paper", gamma=0.9)
    assert [values_u for u, values_u in enumerate(paper.potentials.tolist()) if found.state_map[u] is None] == [0.0] * (
        list(found.state_map.values()).count(None)
    )  # the paper's reading keeps unmapped states at 0


def _chain_with_extras(rng: random.Random, length: int, props: str, trap: bool) -> RewardMachine:
    """A chain to an accepting state, a few random forward edges, and (``trap``) a failing terminal reachable from every
    inner state."""
    lines = ["0", f"[{length}, {length + 1}]" if trap else f"[{length}]"]
    for i in range(length):
        lines.append(f"({i}, {i + 1}, '{props[i]}', ConstantRewardFunction({1000 if i == length - 1 else 0}))")
        if trap:
            lines.append(f"({i}, {length + 1}, 'z', ConstantRewardFunction(-10))")
        if i + 2 < length and rng.random() < 0.3:
            lines.append(f"({i}, {i + 2}, '{props[i + 1]}&{props[i]}', ConstantRewardFunction(0))")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return RewardMachine.from_text("\n".join(lines))


@pytest.mark.parametrize("seed", range(25))
def test_approximate_match_keeps_kinds_and_depth_order(seed):
    rng = random.Random(seed)
    trap_in_source = seed % 2 == 0
    source = _chain_with_extras(rng, rng.randint(2, 6), "abcdefgh", trap=trap_in_source)
    target = _chain_with_extras(rng, rng.randint(2, 6), "pqrstuvw", trap=not trap_in_source)
    found = approximate_match(source, target)
    k_src, k_tgt = state_kinds(source), state_kinds(target)
    for t, s in found.state_map.items():
        if s is None:
            continue
        assert k_src[s] != "failing" and k_tgt[t] != "failing"  # the trap is on one side only: never matched
        assert k_src[s] == k_tgt[t] or (k_tgt[t] == "inner" and k_src[s] == "initial")
    assert found.state_map[target.initial_state] == source.initial_state
    g_src, g_tgt = transition_graph(source), transition_graph(target)
    d_src = nx.single_source_shortest_path_length(g_src, source.initial_state)
    d_tgt = nx.single_source_shortest_path_length(g_tgt, target.initial_state)
    for u, v in g_tgt.edges:
        a, b = found.state_map[u], found.state_map[v]
        if d_tgt.get(v) == d_tgt.get(u, -2) + 1 and a is not None and b is not None:
            assert d_src[b] >= d_src[a], (found.state_map, u, v)
    lines = found.explain(source, target)
    assert len([line for line in lines if line.startswith("target edge")]) == g_tgt.number_of_edges()


def test_approximate_match_leaves_the_trap_out_when_the_target_has_none():
    found = approximate_match(load_rm("SignWithTrap"), load_rm("SparseHopper"))
    assert 4 not in found.state_map.values()  # SignWithTrap's trap
    assert found.state_map[5] == 3  # accepting to accepting
    assert "target edge 0 -> 1: kept as source edge 0 -> 1" in found.explain(
        load_rm("SignWithTrap"), load_rm("SparseHopper")
    )
