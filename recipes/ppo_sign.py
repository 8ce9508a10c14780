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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ppo_loop import train_ppo  # noqa: E402  (the recipe's own helpers, next to this file)
from utils_common import load_config, make_run_dir  # noqa: E402
from utils_ppo import accepting_indices, maybe_translate, target_machine, uses_translation  # noqa: E402
from utils_sign import VARIANTS, make_sign_env, make_sign_models  # noqa: E402

CONFIG = Path(__file__).resolve().parent / "config_ppo_sign.yaml"


def main(argv: list[str]) -> None:
    cfg = load_config(CONFIG, argv, VARIANTS)
    torch.manual_seed(cfg.seed)
    exp_name, run_dir = make_run_dir(cfg)

    # ---------------------------------------------------------------- reward translation
    table = maybe_translate(cfg, uses_translation(cfg.variant))

    # ---------------------------------------------------------------- envs
    make_train_env = functools.partial(make_sign_env, cfg, table, cfg.seed)
    train_env = make_train_env()
    eval_env = make_sign_env(cfg, table, cfg.seed + 10_000)
    accepting = accepting_indices(cfg)
    num_states = len(target_machine(cfg)[0].states)

    # ---------------------------------------------------------------- models, then the PPO loop (ppo_loop.train_ppo)
    actor, critic = make_sign_models(cfg, train_env)
    train_ppo(cfg, run_dir, exp_name, make_train_env, train_env, eval_env, actor, critic, table, accepting, num_states)


if __name__ == "__main__":
    main(sys.argv[1:])
