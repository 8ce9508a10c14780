"""The off-policy training loop shared by ``dqn_nchain.py`` and ``sac_ant.py``.

Replay buffer filled by the collector of ``collector.backend`` (random actions for the first
``collector.init_random_frames`` of a fresh run), the recipe's updates once the buffer holds that
many frames, periodic evaluation (success rate and task return), checkpoints it can resume from
(the buffer too with ``checkpoint.buffer``), the logger, ``results.jsonl`` and the learning curve.
The recipe brings its learner as two callables: ``update`` (one batch's gradient steps) and
``evaluate``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
import tqdm
from plot_results import plot_runs
from torchrl.data import ReplayBuffer
from utils_common import (
    Config,
    append_result,
    evaluate_checkpoint,
    load_checkpoint,
    make_collector,
    make_logger,
    result_row,
    results_file,
    save_checkpoint,
)
from utils_ppo import train_metrics

Update = Callable[[int], tuple[int, dict[str, float]]]  # frames of the batch -> (gradient steps, metrics)


def train_offpolicy(
    cfg: Config,
    run_dir: Path,
    exp_name: str,
    make_train_env: Callable[[], Any],
    train_env: Any,
    policy: Any,
    state: dict[str, Any],
    buffer: ReplayBuffer,
    update: Update,
    evaluate: Callable[[], dict[str, float]],
    *,
    accepting: list[int],
    num_states: int,
    shaped: bool,
    batch_metrics: Callable[[], dict[str, float]] | None = None,
    postfix: Callable[[], dict[str, Any]] | None = None,
) -> dict[str, float]:
    """Trains with ``update`` on replayed data from ``policy``'s collection; returns the final evaluation.

    With ``eval.only`` it evaluates the checkpoint of ``checkpoint.resume`` instead (no training).

    Args:
        state: the modules a checkpoint holds (restored from ``checkpoint.resume``).
        update: called once per batch when the buffer is warm; returns its gradient steps and metrics.
        evaluate: the evaluation metrics (``eval/success_rate``, ``eval/return``).
        shaped: the reward is translated (logs ``rm/shaping_reward``).
        batch_metrics: extra metrics logged every batch (e.g. the exploration ε).
        postfix: extra fields of the progress bar.
    """
    frames = 0
    if cfg.checkpoint.resume:
        frames, restored = load_checkpoint(cfg.checkpoint.resume, state, buffer if cfg.checkpoint.buffer else None)
        print(f"resumed from {cfg.checkpoint.resume} at {frames} frames (buffer {'restored' if restored else 'empty'})")
    if cfg.eval.only:
        return evaluate_checkpoint(cfg, run_dir, frames, evaluate)
    remaining = max(cfg.collector.total_frames - frames, cfg.collector.frames_per_batch)
    # random actions only on a fresh start; a resumed run refills an empty buffer with its own policy
    random_frames = 0 if cfg.checkpoint.resume else cfg.collector.init_random_frames
    warmup = min(cfg.collector.init_random_frames, cfg.buffer.size)  # no updates before the buffer holds this many
    collector = make_collector(
        cfg,
        make_train_env,
        train_env,
        policy,
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=remaining,
        init_random_frames=random_frames,
    )
    logger = make_logger(cfg, run_dir, exp_name)
    results = results_file(run_dir, resumed=bool(cfg.checkpoint.resume))
    saved_buffer = buffer if cfg.checkpoint.buffer else None

    start_frames, start, updates = frames, time.time(), 0
    next_eval, next_ckpt = frames + cfg.eval.interval, frames + (cfg.checkpoint.every or remaining + 1)
    visited = torch.zeros(num_states, dtype=torch.bool)
    bar = tqdm.tqdm(total=cfg.collector.total_frames, initial=frames, desc=exp_name, mininterval=2.0)
    for data in collector:
        frames += data.numel()
        metrics = train_metrics(data, num_states, accepting, shaped)
        visited |= torch.bincount(data["next", "rm_state"].reshape(-1), minlength=num_states) > 0
        buffer.extend(data.reshape(-1))
        if len(buffer) >= warmup:
            steps, learned = update(data.numel())
            updates += steps
            metrics.update(learned)
        collector.update_policy_weights_()
        metrics.update(batch_metrics() if batch_metrics is not None else {})
        metrics["train/updates"] = updates
        metrics["time/fps"] = (frames - start_frames) / max(time.time() - start, 1e-6)
        metrics["time/elapsed"] = time.time() - start
        metrics["rm/coverage"] = float(visited.float().mean())
        if next_eval <= frames < cfg.collector.total_frames:  # the last evaluation follows the loop
            metrics.update(evaluate())
            append_result(results, result_row(cfg, frames, metrics))
            next_eval += cfg.eval.interval
        if frames >= next_ckpt:
            save_checkpoint(run_dir, state, frames, saved_buffer)
            next_ckpt += cfg.checkpoint.every
        log(logger, metrics, frames)
        bar.update(data.numel())
        bar.set_postfix(
            ret=metrics.get("train/episode_reward", float("nan")),
            success=metrics.get("eval/success_rate", "-"),
            rm_cov=metrics["rm/coverage"],
            **(postfix() if postfix is not None else {}),
            refresh=False,  # the bar redraws every mininterval seconds, not every batch
        )
    bar.close()
    collector.shutdown()

    final = evaluate()
    append_result(results, result_row(cfg, frames, final))
    log(logger, final, frames)
    save_checkpoint(run_dir, state, frames, saved_buffer)
    picture = plot_runs([results], run_dir / "learning_curve.png", title=exp_name)
    print(f"final: success {final['eval/success_rate']:.2f}, return {final['eval/return']:.3f} after {frames} frames")
    print(f"results: {results}; curve: {picture}")
    return final


def log(logger: Any, metrics: dict[str, float], frames: int) -> None:
    """Every metric to ``logger`` (if any) at step ``frames``."""
    if logger is not None:
        for key, value in metrics.items():
            logger.log_scalar(key, value, step=frames)
