"""Collection on TorchRL's RayCollector: a local Ray cluster of two workers, transforms inside them."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest
import torch
from torchrl.objectives import ClipPPOLoss

pytest.importorskip("ray")
pytestmark = [
    pytest.mark.ray,
    # workers start from the pickled policy
    pytest.mark.filterwarnings("ignore:RayCollector iteration started:UserWarning"),
    pytest.mark.filterwarnings("ignore::DeprecationWarning"),
    pytest.mark.filterwarnings("ignore::FutureWarning"),
]

RECIPES = Path(__file__).resolve().parent.parent / "recipes"


def test_ray_collector_runs_the_rm_stack_in_two_workers_and_takes_new_weights(monkeypatch):
    import ray

    monkeypatch.syspath_prepend(str(RECIPES))  # the recipes' modules, for this test only
    from utils_common import load_config, make_collector
    from utils_ppo import make_models, make_target_env, observation_stats, translated_table
    from variants import PPO_VARIANTS as VARIANTS

    overrides = ["env.name=SparseHalfCheetah", "collector.backend=ray", "collector.num_workers=2", "env.max_steps=50"]
    cfg = load_config(RECIPES / "config_ppo_ant.yaml", overrides, VARIANTS)
    torch.manual_seed(0)
    table, _ = translated_table(cfg)
    make_env = functools.partial(make_target_env, cfg, table, observation_stats(cfg, 0, steps=100), 0)
    env = make_env()
    actor, critic = make_models(cfg, env)
    ClipPPOLoss(actor, critic)  # as in the recipe: the loss takes the actor's parameters over
    collector = make_collector(cfg, make_env, env, actor, frames_per_batch=128, total_frames=512)
    batches = []
    try:
        for data in collector:  # as the recipes iterate: update the workers after each batch
            batches.append(data)
            if len(batches) == 1:
                with torch.no_grad():  # a policy that always pushes +1 (loc = +5, scale at its floor)
                    last = actor.module[0].module[0][-1]
                    last.weight.zero_()
                    last.bias.copy_(torch.cat([torch.full((6,), 5.0), torch.full((6,), -20.0)]))
            collector.update_policy_weights_()
    finally:
        collector.shutdown()
        ray.shutdown()
    first, last_batch = batches[0], batches[-1]
    assert len(batches) == 4 and first.shape == (2, 64)  # one row per remote collector
    for key in ("rm_state", "shaped_reward", "episode_reward"):
        assert key in first["next"].keys()
    assert first["action"].std() > 0.1  # the initial policy's noisy actions
    assert torch.allclose(last_batch["action"], torch.ones_like(last_batch["action"]), atol=0.05)
    # the shaped reward (task reward + translated term) is computed in the workers
    assert torch.isfinite(last_batch["next", "shaped_reward"] - last_batch["next", "reward"]).all()
