"""The PPO recipe's update of one collected batch, with its loss and with TorchRL's default (functional) loss.

The batch: ``--frames`` frames of ``recipes/ppo_ant.py``'s env (``--task``, 8 copies, the RM stack
and translated reward) played by the recipe's untrained actor. Each arm runs ``utils_ppo.ppo_epochs``
on it (GAE, then ``loss.ppo_epochs`` shuffled passes of 64-row mini-batches, each step through
``utils_ppo.make_update`` with the loss forward compiled) from the same initial networks:

* ``functional``: ``utils_ppo.make_ppo_loss(..., functional=True)``, TorchRL's default (the
  parameters held in ``TensorDictParams`` and swapped into the modules on each call), the recipe's
  other settings;
* ``td-output``: ``functional=False``, with the update of the recipe before the compiled region
  returned a plain ``dict``: the loss module itself compiled, its ``TensorDict`` output detached
  (:func:`td_output_update`);
* ``recipe``: ``utils_ppo.make_ppo_loss`` (``functional=False``) and ``utils_ppo.make_update``.

Before the timing every arm takes one pass from the same networks and the same shuffles, and the
script prints whether their parameters after it are equal (bit for bit). The arms then alternate
over ``--rounds`` rounds; the table gives each arm's median and best ms per batch and per
mini-batch step and the recipe's speed against ``functional``. One torch thread. No assertion is
made on the timings.

Run (from the repository root)::

    python benchmarks/bench_ppo_update.py --task SparseHalfCheetah --rounds 6
"""

from __future__ import annotations

import argparse
import copy
import functools
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "recipes"))

from utils_common import Config, load_config  # noqa: E402
from utils_ppo import (  # noqa: E402
    make_models,
    make_ppo_loss,
    make_target_env,
    make_update,
    maybe_translate,
    observation_stats,
    ppo_epochs,
)
from variants import PPO_VARIANTS  # noqa: E402

ARMS = ("functional", "td-output", "recipe")


def td_output_update(
    loss_module: ClipPPOLoss, optim: torch.optim.Optimizer, max_grad_norm: float
) -> Callable[[TensorDictBase], TensorDictBase]:
    """The recipe's update before its compiled region returned a ``dict``: the loss module compiled, its
    output detached."""
    params = list(loss_module.parameters())
    loss = torch.compile(loss_module)
    terms: list[str] = []

    def update(batch: TensorDictBase) -> TensorDictBase:
        optim.zero_grad(set_to_none=True)
        out = loss(batch)
        if not terms:
            terms.extend(key for key in out.keys() if key.startswith("loss_"))
        functools.reduce(torch.add, [out.get(key) for key in terms]).backward()
        torch.nn.utils.clip_grad_norm_(params, max_grad_norm)
        optim.step()
        return out.detach()

    return update


def build(
    cfg: Config, actor: ProbabilisticActor, critic: ValueOperator, arm: str
) -> tuple[ClipPPOLoss, GAE, torch.optim.Optimizer, Callable[[TensorDictBase], Any]]:
    """The arm's loss, GAE, optimiser and update on copies of ``actor`` and ``critic``."""
    actor, critic = copy.deepcopy(actor), copy.deepcopy(critic)
    loss, advantage = make_ppo_loss(cfg, actor, critic, functional=arm == "functional")
    optim = torch.optim.Adam(loss.parameters(), lr=cfg.optim.lr, eps=1e-5, fused=True)
    if arm == "td-output":
        return loss, advantage, optim, td_output_update(loss, optim, cfg.optim.max_grad_norm)
    return loss, advantage, optim, make_update(loss, optim, cfg.optim.max_grad_norm, compile=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="SparseHalfCheetah")
    parser.add_argument("--frames", type=int, default=2048, help="frames per batch (8 copies)")
    parser.add_argument("--rounds", type=int, default=6)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    overrides = [f"env.name={args.task}", f"collector.frames_per_batch={args.frames}", "collector.num_workers=1"]
    cfg = load_config(ROOT / "recipes" / "config_ppo_ant.yaml", overrides, PPO_VARIANTS)
    table = maybe_translate(cfg, True)
    env = make_target_env(cfg, table, observation_stats(cfg, cfg.seed), cfg.seed, num_envs=8)
    torch.manual_seed(cfg.seed)
    actor, critic = make_models(cfg, env)
    with torch.no_grad():
        data = env.rollout(args.frames // 8, actor, break_when_any_done=False)
    data["next", "train_reward"] = data["next", "shaped_reward"]
    env.close()
    arms = {arm: build(cfg, actor, critic, arm) for arm in ARMS}
    steps = cfg.loss.ppo_epochs * (args.frames // cfg.loss.mini_batch_size)
    after = {}
    for arm, (loss, advantage, optim, update) in arms.items():  # compiles, and the same first pass
        torch.manual_seed(1)
        ppo_epochs(cfg, data.clone(), advantage, loss, update, optim, 0, 10**9)
        after[arm] = torch.cat([p.detach().flatten() for p in loss.parameters()])
    same = all(torch.equal(after["functional"], after[arm]) for arm in ARMS)
    print(f"{args.task}, {args.frames} frames, {steps} mini-batch steps per batch, one thread")
    print(f"parameters after the first pass equal bit for bit: {'yes' if same else 'no'}")
    times: dict[str, list[float]] = {arm: [] for arm in ARMS}
    for _ in range(args.rounds):
        for arm, (loss, advantage, optim, update) in arms.items():
            start = time.perf_counter()
            ppo_epochs(cfg, data.clone(), advantage, loss, update, optim, 0, 10**9)
            times[arm].append(time.perf_counter() - start)
    print("| arm | ms per batch (median / best) | ms per mini-batch step (median) | speed vs functional |")
    print("|---|---:|---:|---:|")
    base = statistics.median(times["functional"])
    for arm in ARMS:
        med = statistics.median(times[arm])
        row = (
            f"| {arm} | {med * 1e3:,.0f} / {min(times[arm]) * 1e3:,.0f} | {med / steps * 1e3:.2f} | {base / med:.2f}x |"
        )
        print(row, flush=True)


if __name__ == "__main__":
    main()
