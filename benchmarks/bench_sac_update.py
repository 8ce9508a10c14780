"""One SAC gradient step of ``recipes/sac_ant.py``'s shape, three ways: Adam's default, fused Adam, a compiled loss.

The step: ``SACLoss`` (two Q nets, delayed Q targets, batch 256, 256-256 networks as the recipe
builds them) on a batch of sparse-Ant data, the three loss terms summed, backward, ``optim.step()``
and the soft target update. Arms:

* ``default``: ``torch.optim.Adam`` as constructed by default (the single-tensor loop on CPU);
* ``fused``: ``Adam(fused=True)`` (what the recipe uses);
* ``compiled``: fused Adam, and the loss's forward and backward through ``torch.compile`` (how the
  PPO recipes compile their loss; compiled before the timing).

The arms run interleaved over ``--rounds`` rounds of ``--steps`` steps each, one torch thread;
the table gives each arm's median ms per step and its speed against ``default``. No assertion is
made on the timings.

Run (from the repository root)::

    python benchmarks/bench_sac_update.py --rounds 5 --steps 50
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torchrl.objectives import SACLoss, SoftUpdate

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "recipes"))

from utils_common import load_config  # noqa: E402
from utils_ppo import make_target_env  # noqa: E402
from utils_sac import SAC_VARIANTS, make_sac_models  # noqa: E402


def make_step(
    actor: torch.nn.Module, qvalue: torch.nn.Module, env: Any, batch: Any, *, fused: bool, compile: bool
) -> Callable[[], None]:
    """One arm's gradient step on ``batch`` (its own loss module and optimiser over the shared networks)."""
    loss = SACLoss(
        actor, qvalue, num_qvalue_nets=2, loss_function="l2", delay_qvalue=True,
        action_spec=env.full_action_spec_unbatched["action"],
    )  # fmt: skip
    loss.make_value_estimator(gamma=0.99)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4, fused=fused)
    target = SoftUpdate(loss, tau=0.005)

    def forward_backward(data):
        out = loss(data)
        (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
        return out.detach()

    run = torch.compile(forward_backward) if compile else forward_backward

    def step() -> None:
        optim.zero_grad(set_to_none=True)
        run(batch)
        optim.step()
        target.step()

    return step


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=50)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = load_config(ROOT / "recipes" / "config_sac_ant.yaml", ["env.name=SparseAnt"], SAC_VARIANTS)
    n_obs = 105  # Ant-v5's observation
    env = make_target_env(cfg, None, (torch.zeros(n_obs), torch.ones(n_obs)), 0)
    actor, qvalue = make_sac_models(cfg, env)
    data = env.rollout(300, break_when_any_done=False)
    batch = data[torch.randint(0, data.shape[0], (256,))].clone()
    arms = {
        "default": make_step(actor, qvalue, env, batch, fused=False, compile=False),
        "fused": make_step(actor, qvalue, env, batch, fused=True, compile=False),
        "compiled": make_step(actor, qvalue, env, batch, fused=True, compile=True),
    }
    for step in arms.values():  # warm-up, compilation included
        for _ in range(3):
            step()
    times: dict[str, list[float]] = {name: [] for name in arms}
    for _ in range(args.rounds):
        for name, step in arms.items():
            start = time.perf_counter()
            for _ in range(args.steps):
                step()
            times[name].append((time.perf_counter() - start) / args.steps * 1e3)
    base = statistics.median(times["default"])
    print(f"SAC gradient step, batch 256, one thread, {args.rounds} rounds of {args.steps} steps")
    print("| arm | ms per step (median) | rounds | speed against default |\n|---|---:|---|---:|")
    for name, values in times.items():
        mid = statistics.median(values)
        print(f"| {name} | {mid:.1f} | {' '.join(f'{v:.1f}' for v in values)} | {base / mid:.2f}x |")
    env.close()


if __name__ == "__main__":
    main()
