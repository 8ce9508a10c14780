"""The PPO training loop shared by ``ppo_ant.py`` and ``ppo_sign.py`` (TorchRL's MuJoCo PPO recipe shape).

GAE, ``ClipPPOLoss`` (advantages normalised per mini-batch unless ``loss.normalize_advantage`` is
off), Adam with linear LR decay, the collector of ``collector.backend``, periodic deterministic
evaluation (success rate and task return), checkpoints it can resume from, the logger,
``results.jsonl`` and the learning curve.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import torch
import tqdm
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from plot_results import plot_runs
from utils_common import Config, append_result, evaluate_checkpoint, load_checkpoint, make_collector, make_logger, result_row, results_file, save_checkpoint
from utils_ppo import evaluation, train_metrics


def train_ppo(
    cfg: Config,
    run_dir: Path,
    exp_name: str,
    make_train_env: Callable[[], Any],
    train_env: Any,
    eval_env: Any,
    actor: Any,
    critic: Any,
    table: Any,
    accepting: list[int],
    num_states: int,
) -> dict[str, float]:
    """Trains ``actor``/``critic`` with PPO on ``cfg``; returns the final evaluation's metrics.

    With ``eval.only`` it evaluates the checkpoint of ``checkpoint.resume`` instead (no training).

    ``table`` is the translated reward table (the loss then trains on ``"shaped_reward"``) or ``None``.
    """
    advantage = GAE(gamma=cfg.loss.gamma, lmbda=cfg.loss.gae_lambda, value_network=critic, average_gae=False)
    loss_module = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=cfg.loss.clip_epsilon,
        entropy_coeff=cfg.loss.entropy_coeff,
        critic_coeff=cfg.loss.critic_coeff,
        loss_critic_type=cfg.loss.loss_critic_type,
        normalize_advantage=cfg.loss.normalize_advantage,
    )
    # train on "train_reward" = reward_scale x (translated or task reward); "reward" stays the task's for logging
    reward_key = "shaped_reward" if table is not None else "reward"
    advantage.set_keys(reward="train_reward")
    loss_module.set_keys(reward="train_reward")
    optim = torch.optim.Adam(loss_module.parameters(), lr=cfg.optim.lr, eps=1e-5)

    # ---------------------------------------------------------------- resume
    frames = 0
    if cfg.checkpoint.resume:
        frames, _ = load_checkpoint(cfg.checkpoint.resume, {"loss": loss_module, "optim": optim})
        print(f"resumed from {cfg.checkpoint.resume} at {frames} frames")
    if cfg.eval.only:
        return evaluate_checkpoint(cfg, run_dir, frames, lambda: evaluation(cfg, eval_env, actor, accepting))

    # ---------------------------------------------------------------- collector, buffer, logger
    remaining = max(cfg.collector.total_frames - frames, cfg.collector.frames_per_batch)
    common = {"frames_per_batch": cfg.collector.frames_per_batch, "total_frames": remaining}
    collector = make_collector(cfg, make_train_env, train_env, actor, **common)
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(cfg.collector.frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=cfg.loss.mini_batch_size,
    )
    logger = make_logger(cfg, run_dir, exp_name)
    results = results_file(run_dir, resumed=bool(cfg.checkpoint.resume))

    # ---------------------------------------------------------------- training loop
    num_batches = cfg.collector.frames_per_batch // cfg.loss.mini_batch_size
    updates_per_batch = cfg.loss.ppo_epochs * num_batches
    # the learning rate anneals over the whole run: a resumed run goes on from where its schedule was
    total_updates = (cfg.collector.total_frames // cfg.collector.frames_per_batch) * updates_per_batch
    updates = (frames // cfg.collector.frames_per_batch) * updates_per_batch
    next_eval, next_ckpt = frames + cfg.eval.interval, frames + (cfg.checkpoint.every or remaining + 1)
    visited = torch.zeros(num_states, dtype=torch.bool)
    bar = tqdm.tqdm(total=cfg.collector.total_frames, initial=frames, desc=exp_name, mininterval=2.0)
    start = time.time()
    for data in collector:
        frames += data.numel()
        metrics = train_metrics(data, num_states, accepting, table is not None)
        data["next", "train_reward"] = data["next", reward_key] * cfg.loss.reward_scale
        visited |= torch.bincount(data["next", "rm_state"].reshape(-1), minlength=num_states) > 0
        for _ in range(cfg.loss.ppo_epochs):
            with torch.no_grad():
                advantage(data)
            buffer.extend(data.reshape(-1))
            for _ in range(num_batches):
                batch = buffer.sample()
                out = loss_module(batch)
                loss = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                optim.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), cfg.optim.max_grad_norm)
                optim.step()
                updates += 1
                if cfg.optim.anneal_lr:
                    for group in optim.param_groups:
                        group["lr"] = cfg.optim.lr * max(0.0, 1 - updates / max(total_updates, 1))
        collector.update_policy_weights_()
        metrics.update({f"train/{k}": float(v.detach()) for k, v in out.items() if k.startswith("loss_")})
        metrics["train/lr"] = optim.param_groups[0]["lr"]
        metrics["time/fps"] = (frames - bar.initial) / max(time.time() - start, 1e-6)
        metrics["rm/coverage"] = float(visited.float().mean())
        if next_eval <= frames < cfg.collector.total_frames:  # the last evaluation follows the loop
            metrics.update(evaluation(cfg, eval_env, actor, accepting))
            append_result(results, result_row(cfg, frames, metrics))
            next_eval += cfg.eval.interval
        if frames >= next_ckpt:
            save_checkpoint(run_dir, {"loss": loss_module, "optim": optim}, frames)
            next_ckpt += cfg.checkpoint.every
        if logger is not None:
            for key, value in metrics.items():
                logger.log_scalar(key, value, step=frames)
        bar.update(data.numel())
        bar.set_postfix(ret=metrics.get("train/episode_reward", float("nan")), success=metrics.get("eval/success_rate", "-"), rm_cov=metrics["rm/coverage"])
    bar.close()
    collector.shutdown()

    # ---------------------------------------------------------------- final evaluation, checkpoint, plot
    final = evaluation(cfg, eval_env, actor, accepting)
    append_result(results, result_row(cfg, frames, final))
    save_checkpoint(run_dir, {"loss": loss_module, "optim": optim}, frames)
    picture = plot_runs([results], run_dir / "learning_curve.png", title=exp_name)
    print(f"final: success {final['eval/success_rate']:.2f}, return {final['eval/return']:.1f} after {frames} frames")
    print(f"results: {results}; curve: {picture}")
    return final
