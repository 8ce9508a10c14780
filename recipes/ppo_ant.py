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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ppo_loop import train_ppo  # noqa: E402  (the recipe's own helpers, next to this file)
from utils_common import load_config, make_run_dir  # noqa: E402
from utils_ppo import (  # noqa: E402
    VARIANTS,
    accepting_indices,
    make_models,
    make_target_env,
    maybe_translate,
    observation_stats,
    target_machine,
    uses_translation,
)

CONFIG = Path(__file__).resolve().parent / "config_ppo_ant.yaml"


def main(argv: list[str]) -> None:
    cfg = load_config(CONFIG, argv, VARIANTS)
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

    # ---------------------------------------------------------------- models, then the PPO loop (ppo_loop.train_ppo)
    actor, critic = make_models(cfg, train_env)
    train_ppo(cfg, run_dir, exp_name, make_train_env, train_env, eval_env, actor, critic, table, accepting, num_states)


if __name__ == "__main__":
    main(sys.argv[1:])
