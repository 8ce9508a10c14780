"""DQN on NChain-9 with reward translated from NChain-5 (paper A.4.1, Fig. 9).

The NRT pipeline on the chain: the shipped NChain-5 source artifact (machine + Eq. 5 potentials of a
tabular agent, made by ``recipes/train_source.py --env NChain-5``), graph matching to NChain-9's
machine (isomorphic: both chains share the A.2.2 structure), the translated edge-reward table
(Eq. 7), DQN on ``reward + δ`` (Eq. 3), greedy evaluation of the success rate (the accepting RM
state reached: the flag grabbed) and the true task return, checkpoints, a results file and a plot.

``variant``: ``dqn`` (the task's reward only), ``dqn-nrt-reward`` (the translated reward), and the
same two with counterfactual experiences (``dqn-crm``, ``dqn-nrt-crm``: every sampled step replayed
from each RM state, :class:`torchrl_nrt.replay.CounterfactualReplayBuffer`).

Run::

    python recipes/dqn_nchain.py                                  # the defaults in config_dqn_nchain.yaml
    python recipes/dqn_nchain.py variant=dqn seed=1 logger.backend=csv
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import torch
from tensordict.nn import TensorDictSequential
from torchrl.modules import EGreedyModule
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate
from utils_common import (
    RunRecord,
    evaluate_checkpoint,
    load_config,
    make_collector,
    make_run_dir,
    resume,
    setup_torch,
)
from utils_dqn import evaluate_batched, make_nchain_env, make_qvalue_actor, make_replay_buffer
from utils_ppo import accepting_indices, maybe_translate, target_machine, train_metrics, uses_translation
from variants import DQN_VARIANTS

CONFIG = Path(__file__).resolve().parent / "config_dqn_nchain.yaml"


def main(argv: list[str]) -> dict[str, float]:
    cfg = load_config(CONFIG, argv, DQN_VARIANTS)
    setup_torch(cfg)
    exp_name, run_dir = make_run_dir(cfg)

    # ---------------------------------------------------------------- reward translation
    table = maybe_translate(cfg, uses_translation(cfg.variant))
    accepting = accepting_indices(cfg)
    num_states = len(target_machine(cfg)[0].states)

    # ---------------------------------------------------------------- envs:
    # a batch of chains to train, one per evaluation episode
    make_train_env = functools.partial(make_nchain_env, cfg, table, cfg.env.num_envs)
    train_env = make_train_env()
    eval_env = make_nchain_env(cfg, table, cfg.eval.episodes)

    # ---------------------------------------------------------------- models, loss, optimiser, replay buffer
    actor = make_qvalue_actor(cfg, train_env)  # greedy: evaluation
    greedy = EGreedyModule(
        actor.spec,
        eps_init=cfg.exploration.eps_init,
        eps_end=cfg.exploration.eps_end,
        annealing_num_steps=cfg.exploration.annealing_frames,
    )
    explore = TensorDictSequential(actor, greedy)  # ε-greedy: collection
    loss_module = DQNLoss(actor, loss_function=cfg.loss.loss_function, delay_value=True, double_dqn=cfg.loss.double_dqn)
    loss_module.make_value_estimator(gamma=cfg.loss.gamma)
    if table is not None:  # train on the translated reward; "reward" stays the task's for logging
        loss_module.set_keys(reward="shaped_reward")
    if cfg.loss.hard_update_interval > 0:
        target_updater = HardUpdate(loss_module, value_network_update_interval=cfg.loss.hard_update_interval)
    else:
        target_updater = SoftUpdate(loss_module, tau=cfg.loss.tau)
    optim = torch.optim.Adam(loss_module.parameters(), lr=cfg.optim.lr)
    buffer = make_replay_buffer(cfg, table)  # *-crm: each sampled step replayed from every RM state
    state = {"loss": loss_module, "optim": optim, "exploration": greedy}
    saved_buffer = buffer if cfg.checkpoint.buffer else None

    frames = resume(cfg, state, saved_buffer)
    evaluate = functools.partial(evaluate_batched, eval_env, actor, cfg.env.max_steps, accepting)
    if cfg.eval.only:
        return evaluate_checkpoint(cfg, run_dir, frames, evaluate)

    # ---------------------------------------------------------------- collector, logger, schedule
    remaining = max(cfg.collector.total_frames - frames, cfg.collector.frames_per_batch)
    collector = make_collector(
        cfg, make_train_env, train_env, explore,
        frames_per_batch=cfg.collector.frames_per_batch, total_frames=remaining,
        # a resume refills with its policy
        init_random_frames=0 if cfg.checkpoint.resume else cfg.collector.init_random_frames,
    )  # fmt: skip
    run = RunRecord(cfg, run_dir, exp_name, frames, state, saved_buffer)  # logger, results, checkpoints, schedule
    warmup = min(cfg.collector.init_random_frames, cfg.buffer.size)  # no updates before the buffer holds this many
    updates = 0
    visited = torch.zeros(num_states, dtype=torch.bool)

    # ---------------------------------------------------------------- training loop
    for data in collector:
        frames += data.numel()
        metrics = train_metrics(data, num_states, accepting, table is not None)
        visited |= torch.bincount(data["next", "rm_state"].reshape(-1), minlength=num_states) > 0
        buffer.extend(data.reshape(-1))
        if len(buffer) >= warmup:
            greedy.step(data.numel())  # ε anneals over the frames after the random ones
            for _ in range(cfg.loss.num_updates):
                out = loss_module(buffer.sample())
                optim.zero_grad()
                out["loss"].backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), cfg.optim.max_grad_norm)
                optim.step()
                target_updater.step()
                updates += 1
            metrics["train/loss"] = float(out["loss"].detach())
        collector.update_policy_weights_()

        metrics.update(
            {"train/updates": updates, "train/epsilon": float(greedy.eps), "rm/coverage": float(visited.float().mean())}
        )
        metrics.update(run.timing(frames))
        if run.evaluation_due(frames):  # every eval.interval frames; the last evaluation follows the loop
            metrics.update(evaluate())
            run.evaluated(frames, metrics, echo=False)
        if run.batch_done(frames, data.numel(), metrics, eps=round(float(greedy.eps), 3)):  # a stop signal: leave
            break
    collector.shutdown()
    if run.stop_signal is not None:
        return run.stopped(frames)

    # ---------------------------------------------------------------- final evaluation, checkpoint, curve
    return run.finish(frames, evaluate())


if __name__ == "__main__":
    main(sys.argv[1:])
