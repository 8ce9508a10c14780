"""SAC on sparse Ant (or HalfCheetah, Hopper, DMC cheetah) with reward translated from NChain-F (paper Fig. 14).

The NRT pipeline of ``ppo_ant.py`` with an off-policy learner: the shipped NChain-F source artifact
(machine + Eq. 5 potentials), graph matching to the target's machine (homomorphic), the translated
edge-reward table (Eq. 7/9), SAC on ``reward + δ`` (Eq. 3) from a replay buffer, deterministic
evaluation of the success rate (the accepting RM state reached) and the true task return,
checkpoints, a results file and a plot.

``variant``: ``sac`` (sparse reward only) or ``sac-nrt-reward`` (the translated reward).

Run::

    python recipes/sac_ant.py                                   # the defaults in config_sac_ant.yaml
    python recipes/sac_ant.py variant=sac env.name=SparseHalfCheetah seed=1 logger.backend=csv
"""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path

import torch
import tqdm
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.objectives import SACLoss, SoftUpdate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plot_results import plot_runs  # noqa: E402
from utils_common import append_result, load_checkpoint, load_config, make_collector, make_logger, make_run_dir, result_row, results_file, save_checkpoint  # noqa: E402
from utils_dqn import uses_translation  # noqa: E402
from utils_ppo import (  # noqa: E402  (the recipe's own helpers, next to this file)
    accepting_indices,
    evaluate,
    make_target_env,
    maybe_translate,
    observation_stats,
    target_machine,
    train_metrics,
)
from utils_sac import SAC_VARIANTS, make_sac_models  # noqa: E402

CONFIG = Path(__file__).resolve().parent / "config_sac_ant.yaml"


def main(argv: list[str]) -> None:
    cfg = load_config(CONFIG, argv, SAC_VARIANTS)
    torch.manual_seed(cfg.seed)
    exp_name, run_dir = make_run_dir(cfg)

    # ---------------------------------------------------------------- reward translation
    table = maybe_translate(cfg, uses_translation(cfg.variant))

    # ---------------------------------------------------------------- envs
    stats = observation_stats(cfg, cfg.seed)
    make_train_env = functools.partial(make_target_env, cfg, table, stats, cfg.seed)
    train_env = make_train_env()
    eval_env = make_target_env(cfg, table, stats, cfg.seed + 10_000)
    accepting = accepting_indices(cfg)
    num_states = len(target_machine(cfg)[0].states)

    # ---------------------------------------------------------------- models, loss, optimiser
    actor, qvalue = make_sac_models(cfg, train_env)
    loss_module = SACLoss(
        actor,
        qvalue,
        num_qvalue_nets=2,
        loss_function=cfg.loss.loss_function,
        alpha_init=cfg.loss.alpha_init,
        delay_qvalue=True,
        action_spec=train_env.full_action_spec_unbatched["action"],
    )
    loss_module.make_value_estimator(gamma=cfg.loss.gamma)
    if table is not None:  # train on the translated reward; "reward" stays the task's for logging
        loss_module.set_keys(reward="shaped_reward")
    target_updater = SoftUpdate(loss_module, tau=cfg.loss.tau)
    optim = torch.optim.Adam(loss_module.parameters(), lr=cfg.optim.lr)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.buffer.size), batch_size=cfg.buffer.batch_size)

    # ---------------------------------------------------------------- resume
    frames, restored = 0, False
    state = {"loss": loss_module, "optim": optim}
    if cfg.checkpoint.resume:
        frames, restored = load_checkpoint(cfg.checkpoint.resume, state, buffer if cfg.checkpoint.buffer else None)
        print(f"resumed from {cfg.checkpoint.resume} at {frames} frames (buffer {'restored' if restored else 'empty'})")

    # ---------------------------------------------------------------- collector, logger
    remaining = max(cfg.collector.total_frames - frames, cfg.collector.frames_per_batch)
    # random actions only on a fresh start; a resumed run refills an empty buffer with its policy
    random_frames = 0 if cfg.checkpoint.resume else cfg.collector.init_random_frames
    warmup = min(cfg.collector.init_random_frames, cfg.buffer.size)  # no updates before the buffer holds this many
    common = {
        "frames_per_batch": cfg.collector.frames_per_batch,
        "total_frames": remaining,
        "init_random_frames": random_frames,
    }
    collector = make_collector(cfg, make_train_env, train_env, actor, **common)
    logger = make_logger(cfg, run_dir, exp_name)
    results = results_file(run_dir, resumed=bool(cfg.checkpoint.resume))

    # ---------------------------------------------------------------- training loop
    start_frames = frames
    next_eval, next_ckpt = frames + cfg.eval.interval, frames + (cfg.checkpoint.every or remaining + 1)
    visited = torch.zeros(num_states, dtype=torch.bool)
    bar = tqdm.tqdm(total=cfg.collector.total_frames, initial=frames, desc=exp_name, mininterval=2.0)
    start = time.time()
    updates = 0
    out = None
    for data in collector:
        frames += data.numel()
        metrics = train_metrics(data, num_states, accepting, table is not None)
        visited |= torch.bincount(data["next", "rm_state"].reshape(-1), minlength=num_states) > 0
        buffer.extend(data.reshape(-1))
        if len(buffer) >= warmup:
            for _ in range(max(int(data.numel() * cfg.loss.utd_ratio), 1)):
                out = loss_module(buffer.sample())
                loss = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
                optim.zero_grad()
                loss.backward()
                if cfg.optim.max_grad_norm > 0:
                    torch.nn.utils.clip_grad_norm_(loss_module.parameters(), cfg.optim.max_grad_norm)
                optim.step()
                target_updater.step()
                updates += 1
        collector.update_policy_weights_()
        if out is not None:
            metrics.update({f"train/{k}": float(v.detach()) for k, v in out.items() if k.startswith("loss_")})
            metrics["train/alpha"] = float(out["alpha"].detach())
            metrics["train/entropy"] = float(out["entropy"].detach())
        metrics["train/updates"] = updates
        metrics["time/fps"] = (frames - start_frames) / max(time.time() - start, 1e-6)
        metrics["rm/coverage"] = float(visited.float().mean())
        if next_eval <= frames < cfg.collector.total_frames:  # the last evaluation follows the loop
            metrics.update(evaluate(eval_env, actor, cfg.eval.episodes, accepting))
            append_result(results, result_row(cfg, frames, metrics))
            next_eval += cfg.eval.interval
        if frames >= next_ckpt:
            save_checkpoint(run_dir, state, frames, buffer if cfg.checkpoint.buffer else None)
            next_ckpt += cfg.checkpoint.every
        if logger is not None:
            for key, value in metrics.items():
                logger.log_scalar(key, value, step=frames)
        bar.update(data.numel())
        bar.set_postfix(
            ret=metrics.get("train/episode_reward", float("nan")),
            success=metrics.get("eval/success_rate", "-"),
            rm_cov=metrics["rm/coverage"],
            refresh=False,  # the bar redraws every mininterval seconds, not every batch
        )
    bar.close()
    collector.shutdown()

    # ---------------------------------------------------------------- final evaluation, checkpoint, plot
    final = evaluate(eval_env, actor, cfg.eval.episodes, accepting)
    append_result(results, result_row(cfg, frames, final))
    if logger is not None:
        for key, value in final.items():
            logger.log_scalar(key, value, step=frames)
    save_checkpoint(run_dir, state, frames, buffer if cfg.checkpoint.buffer else None)
    picture = plot_runs([results], run_dir / "learning_curve.png", title=exp_name)
    print(f"final: success {final['eval/success_rate']:.2f}, return {final['eval/return']:.1f} after {frames} frames")
    print(f"results: {results}; curve: {picture}")


if __name__ == "__main__":
    main(sys.argv[1:])
