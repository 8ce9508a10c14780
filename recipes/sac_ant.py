"""SAC on sparse Ant (or HalfCheetah, Hopper, DMC cheetah) with reward translated from NChain-F (paper Fig. 14).

The NRT pipeline of ``ppo_ant.py`` with an off-policy learner: the shipped NChain-F source artifact
(machine + Eq. 5 potentials), graph matching to the target's machine (homomorphic), the translated
edge-reward table (Eq. 7/9), SAC on ``reward + δ`` (Eq. 3) from a replay buffer, deterministic
evaluation of the success rate (the accepting RM state reached) and the true task return,
checkpoints, a results file and a plot.

``variant``: ``sac`` (sparse reward only), ``sac-nrt-reward`` (the translated reward), and the same
two with counterfactual experiences (``sac-crm``, ``sac-nrt-crm``: actor and critic see the RM state,
every sampled step is replayed from each RM state, :class:`torchrl_nrt.replay.CounterfactualReplayBuffer`).

Run::

    python recipes/sac_ant.py                                   # the defaults in config_sac_ant.yaml
    python recipes/sac_ant.py variant=sac env.name=SparseHalfCheetah seed=1 logger.backend=csv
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
    replay_buffer,
    resume,
    setup_torch,
)
from utils_ppo import (
    accepting_indices,
    evaluation,
    make_target_env,
    maybe_translate,
    observation_stats,
    policy_key,
    tanh_normal_actor,
    target_machine,
    train_metrics,
    training_reward,
    uses_crm,
    uses_translation,
)
from utils_sac import TanhNormalSACLoss, actor_evaluation, make_actor_average, make_sac_models
from variants import SAC_VARIANTS

CONFIG = Path(__file__).resolve().parent / "config_sac_ant.yaml"


def main(argv: list[str]) -> dict[str, float]:
    cfg = load_config(CONFIG, argv, SAC_VARIANTS)
    setup_torch(cfg)
    exp_name, run_dir = make_run_dir(cfg)

    # ---------------------------------------------------------------- reward translation
    table = maybe_translate(cfg, uses_translation(cfg.variant))
    accepting = accepting_indices(cfg)
    num_states = len(target_machine(cfg)[0].states)

    # ---------------------------------------------------------------- envs
    stats = observation_stats(cfg, cfg.seed)  # a fixed observation normalisation shared by every env
    make_train_env = functools.partial(make_target_env, cfg, table, stats, cfg.seed)
    train_env = make_train_env()
    eval_env = make_target_env(cfg, table, stats, cfg.seed + 10_000, num_envs=cfg.eval.episodes)

    # ---------------------------------------------------------------- models, loss, optimiser, replay buffer
    actor, actor_net, q_nets = make_sac_models(cfg, train_env)
    action_spec = train_env.full_action_spec_unbatched["action"]
    average = make_actor_average(cfg, actor_net)  # eval.actor_ema > 0: the actor evaluated is on this average
    if average is not None:
        eval_actor = tanh_normal_actor(average.module, policy_key(cfg), action_spec, return_log_prob=False)
        actor_env = make_target_env(cfg, table, stats, cfg.seed + 10_000, num_envs=cfg.eval.episodes)
    else:
        eval_actor, actor_env = actor, None

    def evaluations() -> dict[str, float]:  # with an average also the actor's own, on a twin env (eval/actor_*)
        return evaluation(cfg, eval_env, eval_actor, accepting) | actor_evaluation(cfg, actor_env, actor, accepting)

    reward_key = "reward" if table is None else "shaped_reward"  # NRT: the translated reward; "reward" stays the task's
    action_space = action_spec.space
    loss_module = TanhNormalSACLoss(  # SACLoss's mathematics (two Q nets, delayed Q targets) on the tensors
        actor_net,  # the actor's network to (loc, scale), shared with it
        q_nets,
        obs_key=policy_key(cfg),
        low=action_space.low,
        high=action_space.high,
        gamma=cfg.loss.gamma,
        alpha_init=cfg.loss.alpha_init,
        loss_function=cfg.loss.loss_function,
        entropy_backup=cfg.loss.entropy_backup,  # false: the entropy in the actor's loss only, not the Q targets
        reward_key="train_reward",  # the sampled batch's reward_key times loss.reward_scale (training_reward)
    )
    optim = torch.optim.Adam(loss_module.trainable_parameters(), lr=cfg.optim.lr, fused=True)
    buffer = replay_buffer(cfg, target_machine(cfg)[0], table, crm=uses_crm(cfg.variant))  # *-crm: counterfactual rows
    state = {"loss": loss_module, "optim": optim} | ({} if average is None else {"actor_ema": average})
    saved_buffer = buffer if cfg.checkpoint.buffer else None

    frames = resume(cfg, state, saved_buffer)
    if cfg.eval.only:
        return evaluate_checkpoint(cfg, run_dir, frames, evaluations)

    # ---------------------------------------------------------------- collector, logger, schedule
    remaining = max(cfg.collector.total_frames - frames, cfg.collector.frames_per_batch)
    collector = make_collector(
        cfg, make_train_env, train_env, actor, compile_policy=compile_enabled(cfg),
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
            for _ in range(max(int(data.numel() * cfg.loss.utd_ratio), 1)):  # utd_ratio gradient steps per frame
                batch = buffer.sample()
                training_reward(batch, batch["next", reward_key], cfg, None)  # ("next", "train_reward")
                out = loss_module(batch)
                loss = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
                optim.zero_grad()
                loss.backward()
                if cfg.optim.max_grad_norm > 0:
                    torch.nn.utils.clip_grad_norm_(loss_module.trainable_parameters(), cfg.optim.max_grad_norm)
                optim.step()
                loss_module.soft_update(cfg.loss.tau)
                if average is not None:
                    average.update_parameters(actor_net)
                updates += 1
            metrics.update({f"train/{k}": float(v.detach()) for k, v in out.items() if k.startswith("loss_")})
            metrics.update(
                {"train/alpha": float(out["alpha"].detach()), "train/entropy": float(out["entropy"].detach())}
            )
        collector.update_policy_weights_()

        metrics.update({"train/updates": updates, "rm/coverage": float(visited.float().mean())})
        metrics.update(run.timing(frames))
        if run.evaluation_due(frames):  # every eval.interval frames; the last evaluation follows the loop
            metrics.update(evaluations())
            run.evaluated(frames, metrics)
        if run.batch_done(frames, data.numel(), metrics):  # checkpoint, logger, bar; a stop signal: leave
            break
    collector.shutdown()
    if run.stop_signal is not None:
        return run.stopped(frames)

    # ---------------------------------------------------------------- final evaluation, checkpoint, curve
    return run.finish(frames, evaluations())


if __name__ == "__main__":
    main(sys.argv[1:])
