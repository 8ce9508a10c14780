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
from pathlib import Path

import torch
from offpolicy_loop import train_offpolicy
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.objectives import SACLoss, SoftUpdate
from utils_common import load_config, make_run_dir, setup_torch
from utils_dqn import uses_translation
from utils_ppo import (
    accepting_indices,
    evaluation,
    make_target_env,
    maybe_translate,
    observation_stats,
    target_machine,
)
from utils_sac import SAC_VARIANTS, make_sac_models

CONFIG = Path(__file__).resolve().parent / "config_sac_ant.yaml"


def main(argv: list[str]) -> None:
    cfg = load_config(CONFIG, argv, SAC_VARIANTS)
    setup_torch(cfg)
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

    state = {"loss": loss_module, "optim": optim}

    def update(batch_frames: int) -> tuple[int, dict[str, float]]:
        steps = max(int(batch_frames * cfg.loss.utd_ratio), 1)
        for _ in range(steps):
            out = loss_module(buffer.sample())
            loss = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
            optim.zero_grad()
            loss.backward()
            if cfg.optim.max_grad_norm > 0:
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), cfg.optim.max_grad_norm)
            optim.step()
            target_updater.step()
        metrics = {f"train/{k}": float(v.detach()) for k, v in out.items() if k.startswith("loss_")}
        metrics["train/alpha"] = float(out["alpha"].detach())
        metrics["train/entropy"] = float(out["entropy"].detach())
        return steps, metrics

    # ---------------------------------------------------------------- the loop (offpolicy_loop.train_offpolicy)
    train_offpolicy(
        cfg,
        run_dir,
        exp_name,
        make_train_env,
        train_env,
        actor,
        state,
        buffer,
        update,
        lambda: evaluation(cfg, eval_env, actor, accepting),
        accepting=accepting,
        num_states=num_states,
        shaped=table is not None,
    )

if __name__ == "__main__":
    main(sys.argv[1:])
