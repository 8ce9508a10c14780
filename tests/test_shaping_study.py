"""The failure of the paper's shaping on sparse MuJoCo, and why progress shaping fixes it, as tests.

docs/shaping_study.md measures it with PPO; here the mechanism is pinned on scripted episodes of the
SparseHalfCheetah machine (checkpoints c, e, f, g, goal a), through the project's own transforms:
the agent's discounted return (γ = 0.99, 1000 steps, truncated) of an episode that passes the
first checkpoints is compared with standing still.
"""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import TransformedEnv

from torchrl_nrt.envs import load_rm, load_source
from torchrl_nrt.testing import ScriptedLabelEnv, scripted_conditions
from torchrl_nrt.transforms import RewardMachineStack
from torchrl_nrt.translation import match, translate

AGENT_GAMMA = 0.99
STEPS = 1000


def discounted_shaping(table, passes: dict[str, int]) -> float:
    """The agent's discounted sum of the translated term over one scripted, truncated episode."""
    rm = load_rm("SparseHalfCheetah")
    labels = torch.zeros(STEPS + 1, len(rm.propositions), dtype=torch.bool)
    for prop, step in passes.items():  # a checkpoint's label holds from the step it is passed
        labels[step:, rm.propositions.index(prop)] = True
    stack = RewardMachineStack(rm, scripted_conditions(rm.propositions), table, add_env_reward=False, one_hot=False)
    env = TransformedEnv(ScriptedLabelEnv(labels), stack)
    data = env.rollout(STEPS, break_when_any_done=True)
    shaped = data["next", "shaped_reward"].squeeze(-1).double()
    return float((AGENT_GAMMA ** torch.arange(len(shaped), dtype=torch.float64) * shaped).sum())


def tables():
    artifact, target = load_source("NChain-F"), load_rm("SparseHalfCheetah")
    found = match(artifact.rm, target)
    paper = translate(artifact.potentials, found, target, gamma=artifact.gamma, shaping="paper")
    invariant = translate(artifact.potentials, found, target, gamma=AGENT_GAMMA, shaping="paper")
    progress = translate(artifact.potentials, found, target)
    return paper, invariant, progress


def test_the_papers_table_makes_passing_checkpoints_a_loss():
    paper, _, _ = tables()
    still = discounted_shaping(paper, {})
    two = discounted_shaping(paper, {"c": 50, "e": 150})
    # γ_R = 0.9 < γ: every step in u costs (0.9 − 1)·φ(u), and φ grows along the chain
    assert two < still - 100.0


def test_invariant_shaping_gives_no_lasting_incentive():
    _, invariant, _ = tables()
    still = discounted_shaping(invariant, {})
    two = discounted_shaping(invariant, {"c": 50, "e": 150})
    phi = invariant.potentials
    # γ_R = γ: the sum telescopes to γ^T φ(u_T) − φ(u0); progress only moves the tiny end term
    assert still == pytest.approx(AGENT_GAMMA**STEPS * float(phi[0]) - float(phi[0]), abs=1e-2)
    assert two == pytest.approx(AGENT_GAMMA**STEPS * float(phi[2]) - float(phi[0]), abs=1e-2)
    assert abs(two - still) < 0.01 * float(phi[0])


def test_progress_shaping_pays_each_checkpoint_once_and_earlier_is_better():
    _, _, progress = tables()
    phi = progress.potentials
    assert discounted_shaping(progress, {}) == 0.0
    two_early = discounted_shaping(progress, {"c": 50, "e": 150})
    two_late = discounted_shaping(progress, {"c": 300, "e": 600})
    expected = AGENT_GAMMA**50 * float(phi[1] - phi[0]) + AGENT_GAMMA**150 * float(phi[2] - phi[1])
    assert two_early == pytest.approx(expected, rel=1e-4)
    assert two_early > two_late > 0.0
