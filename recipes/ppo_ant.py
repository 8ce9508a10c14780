"""PPO on sparse Ant (or HalfCheetah, Hopper, DMC cheetah) with reward translated from NChain-F.

The whole NRT pipeline (paper 5.2): the shipped NChain-F source artifact (machine + Eq. 5
potentials), graph matching to the target's machine (homomorphic), the translated edge-reward
table (Eq. 7/9), PPO on ``reward + δ`` (Eq. 3), deterministic evaluation of the success rate (the
accepting RM state reached) and the true task return, checkpoints, a results file and a plot.

``variant`` selects the paper's ablation: ``ppo`` (sparse reward only), ``ppo-rm`` (RM state in the
observation), ``ppo-nrt-reward`` (translated reward), ``ppo-nrt-rm-reward`` (both).

Run::

    python recipes/ppo_ant.py                                   # the defaults in config_ppo_ant.yaml
    python recipes/ppo_ant.py variant=ppo env.name=SparseHalfCheetah seed=1 logger.backend=csv
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import torch
from utils_common import (
    RunRecord,
    compile_enabled,
    copies_per_worker,
    evaluate_checkpoint,
    load_config,
    make_collector,
    make_run_dir,
    resume,
    setup_torch,
)
from utils_ppo import (
    accepting_indices,
    evaluation,
    make_models,
    make_ppo_loss,
    make_reward_norm,
    make_target_env,
    make_update,
    maybe_translate,
    observation_norms,
    policy_key,
    ppo_epochs,
    target_machine,
    train_metrics,
    training_reward,
    uses_translation,
)
from variants import PPO_VARIANTS

CONFIG = Path(__file__).resolve().parent / "config_ppo_ant.yaml"


def main(argv: list[str]) -> dict[str, float]:
    cfg = load_config(CONFIG, argv, PPO_VARIANTS)
    setup_torch(cfg)
    exp_name, run_dir = make_run_dir(cfg)

    # ---------------------------------------------------------------- reward translation
    table = maybe_translate(cfg, uses_translation(cfg.variant))
    reward_key = "shaped_reward" if table is not None else "reward"  # what the agent is trained on
    accepting = accepting_indices(cfg)
    num_states = len(target_machine(cfg)[0].states)

    # ---------------------------------------------------------------- envs:
    # train copies and one copy per evaluation episode
    stats, norm = observation_norms(cfg, cfg.seed)  # model.obs_norm: fixed in the envs, or running
    train_env = make_target_env(cfg, table, stats, cfg.seed, num_envs=cfg.env.num_envs)
    eval_env = make_target_env(cfg, table, stats, cfg.seed + 10_000, num_envs=cfg.eval.episodes)

    # ---------------------------------------------------------------- models, loss, optimiser
    actor, critic = make_models(cfg, train_env, norm)
    loss_module, advantage = make_ppo_loss(cfg, actor, critic)
    optim = torch.optim.Adam(loss_module.parameters(), lr=cfg.optim.lr, eps=1e-5, fused=True)
    compiled = compile_enabled(cfg)
    update = make_update(loss_module, optim, cfg.optim.max_grad_norm, compile=compiled)

    reward_norm = make_reward_norm(cfg)  # None unless loss.reward_norm
    state = {"loss": loss_module, "optim": optim} | ({"reward_norm": reward_norm} if reward_norm is not None else {})
    frames = resume(cfg, state)
    if cfg.eval.only:
        return evaluate_checkpoint(cfg, run_dir, frames, lambda: evaluation(cfg, eval_env, actor, accepting))

    # ---------------------------------------------------------------- collector, logger, schedule
    remaining = max(cfg.collector.total_frames - frames, cfg.collector.frames_per_batch)
    make_train_env = functools.partial(make_target_env, cfg, table, stats, cfg.seed, num_envs=copies_per_worker(cfg))
    collector = make_collector(
        cfg, make_train_env, train_env, actor, compile_policy=compiled,
        frames_per_batch=cfg.collector.frames_per_batch, total_frames=remaining,
    )  # fmt: skip
    run = RunRecord(cfg, run_dir, exp_name, frames, state, first_eval=cfg.eval.first)  # results, checkpoints, schedule
    mini_batches = cfg.collector.frames_per_batch // cfg.loss.mini_batch_size
    total_updates = cfg.collector.total_frames // cfg.collector.frames_per_batch * cfg.loss.ppo_epochs * mini_batches
    updates = frames // cfg.collector.frames_per_batch * cfg.loss.ppo_epochs * mini_batches  # a resumed run goes on
    visited = torch.zeros(num_states, dtype=torch.bool)

    # ---------------------------------------------------------------- training loop
    for data in collector:
        frames += data.numel()
        metrics = train_metrics(data, num_states, accepting, table is not None)
        visited |= torch.bincount(data["next", "rm_state"].reshape(-1), minlength=num_states) > 0
        metrics.update(training_reward(data, data["next", reward_key], cfg, reward_norm))  # reward_scale, reward_norm
        losses, updates, epochs = ppo_epochs(cfg, data, advantage, loss_module, update, optim, updates, total_updates)
        if norm is not None:  # after the batch's passes: its own loss saw the statistics it was collected with
            norm.update(data[policy_key(cfg)])
        collector.update_policy_weights_()

        metrics.update({f"train/{k}": float(v) for k, v in losses.items() if k.startswith("loss_") or k == "kl_approx"})
        metrics["train/epochs"] = epochs  # fewer than loss.ppo_epochs when loss.target_kl stopped the passes
        metrics.update({"train/lr": optim.param_groups[0]["lr"], "rm/coverage": float(visited.float().mean())})
        metrics.update(run.timing(frames))
        if run.evaluation_due(frames):  # every eval.interval frames; the last evaluation follows the loop
            metrics.update(evaluation(cfg, eval_env, actor, accepting))
            run.evaluated(frames, metrics)
        if run.batch_done(frames, data.numel(), metrics):  # checkpoint, logger, bar; a stop signal: leave
            break
    collector.shutdown()
    if run.stop_signal is not None:
        return run.stopped(frames)

    # ---------------------------------------------------------------- final evaluation, checkpoint, curve
    return run.finish(frames, evaluation(cfg, eval_env, actor, accepting))


if __name__ == "__main__":
    main(sys.argv[1:])
