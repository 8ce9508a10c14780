"""PPO on MiniworldSign (3D, first-person pixels) with reward translated from TextSign (paper 5.1).

The NRT pipeline on the paper's cross-domain pair: the shipped TextSign source artifact (a grid
game: machine + Eq. 5 potentials), graph matching to the Miniworld target's machine (isomorphic:
red key → blue box → red box), the translated edge-reward table, PPO with a CNN on the RGB image,
deterministic evaluation of the success rate (all three objects, in order) and the task return.
``env.name=MiniworldSignWithTrap`` runs the trap pair (with its paired source, SignWithTrap, unless
``nrt.source`` names another).

``variant``: ``ppo`` (task reward), ``ppo-rm`` (RM state joins the CNN features), ``ppo-nrt-reward``
(translated reward), ``ppo-nrt-rm-reward`` (both), ``naive-shaping`` (+10 per object, Fig. 11).

Miniworld renders with OpenGL: run under a display (``xvfb-run -a``).

Run::

    xvfb-run -a python recipes/ppo_sign.py
    xvfb-run -a python recipes/ppo_sign.py variant=ppo seed=1 logger.backend=csv
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import torch
from utils_common import (
    RunRecord,
    compile_enabled,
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
    make_ppo_loss,
    make_reward_norm,
    make_update,
    maybe_translate,
    ppo_epochs,
    target_machine,
    train_metrics,
    training_reward,
    uses_translation,
)
from utils_sign import make_sign_env, make_sign_models
from variants import SIGN_VARIANTS

CONFIG = Path(__file__).resolve().parent / "config_ppo_sign.yaml"


def main(argv: list[str]) -> dict[str, float]:
    cfg = load_config(CONFIG, argv, SIGN_VARIANTS)
    setup_torch(cfg)
    exp_name, run_dir = make_run_dir(cfg)

    # ---------------------------------------------------------------- reward translation
    table = maybe_translate(cfg, uses_translation(cfg.variant))
    reward_key = "shaped_reward" if table is not None else "reward"  # what the agent is trained on
    accepting = accepting_indices(cfg)
    num_states = len(target_machine(cfg)[0].states)

    # ---------------------------------------------------------------- envs (Miniworld renders one env per process)
    train_env = make_sign_env(cfg, table, cfg.seed)
    eval_env = make_sign_env(cfg, table, cfg.seed + 10_000)

    # ---------------------------------------------------------------- models, loss, optimiser
    actor, critic = make_sign_models(cfg, train_env)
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
    make_train_env = functools.partial(make_sign_env, cfg, table, cfg.seed)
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
