"""DQN on NChain-9 with reward translated from NChain-5 (paper A.4.1, Fig. 9).

The NRT pipeline on the chain: the shipped NChain-5 source artifact (machine + Eq. 5 potentials of a
tabular agent, made by ``recipes/train_source.py --env NChain-5``), graph matching to NChain-9's
machine (isomorphic: both chains share the A.2.2 structure), the translated edge-reward table
(Eq. 7), DQN on ``reward + δ`` (Eq. 3), greedy evaluation of the success rate (the accepting RM
state reached: the flag grabbed) and the true task return, checkpoints, a results file and a plot.

``variant``: ``dqn`` (the task's reward only) or ``dqn-nrt-reward`` (the translated reward).

Run::

    python recipes/dqn_nchain.py                                  # the defaults in config_dqn_nchain.yaml
    python recipes/dqn_nchain.py variant=dqn seed=1 logger.backend=csv
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import torch
from offpolicy_loop import train_offpolicy
from tensordict.nn import TensorDictSequential
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import EGreedyModule
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate
from utils_common import load_config, make_run_dir, setup_torch
from utils_dqn import (
    DQN_VARIANTS,
    evaluate_batched,
    make_nchain_env,
    make_qvalue_actor,
    uses_translation,
)
from utils_ppo import accepting_indices, maybe_translate, target_machine

CONFIG = Path(__file__).resolve().parent / "config_dqn_nchain.yaml"


def main(argv: list[str]) -> None:
    cfg = load_config(CONFIG, argv, DQN_VARIANTS)
    setup_torch(cfg)
    exp_name, run_dir = make_run_dir(cfg)

    # ---------------------------------------------------------------- reward translation
    table = maybe_translate(cfg, uses_translation(cfg.variant))

    # ---------------------------------------------------------------- envs
    make_train_env = functools.partial(make_nchain_env, cfg, table, cfg.env.num_envs)
    train_env = make_train_env()
    eval_env = make_nchain_env(cfg, table, cfg.eval.episodes)
    accepting = accepting_indices(cfg)
    num_states = len(target_machine(cfg)[0].states)

    # ---------------------------------------------------------------- models, loss, optimiser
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
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.buffer.size), batch_size=cfg.buffer.batch_size)

    state = {"loss": loss_module, "optim": optim, "exploration": greedy}

    def update(batch_frames: int) -> tuple[int, dict[str, float]]:
        greedy.step(batch_frames)  # ε anneals over the frames after the random ones
        for _ in range(cfg.loss.num_updates):
            out = loss_module(buffer.sample())
            optim.zero_grad()
            out["loss"].backward()
            torch.nn.utils.clip_grad_norm_(loss_module.parameters(), cfg.optim.max_grad_norm)
            optim.step()
            target_updater.step()
        return cfg.loss.num_updates, {"train/loss": float(out["loss"].detach())}

    # ---------------------------------------------------------------- the loop (offpolicy_loop.train_offpolicy)
    train_offpolicy(
        cfg,
        run_dir,
        exp_name,
        make_train_env,
        train_env,
        explore,
        state,
        buffer,
        update,
        lambda: evaluate_batched(eval_env, actor, cfg.env.max_steps, accepting),
        accepting=accepting,
        num_states=num_states,
        shaped=table is not None,
        batch_metrics=lambda: {"train/epsilon": float(greedy.eps)},
        postfix=lambda: {"eps": round(float(greedy.eps), 3)},
    )

if __name__ == "__main__":
    main(sys.argv[1:])
