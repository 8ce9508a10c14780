"""One SAC gradient step of ``recipes/sac_ant.py``'s shape: TorchRL's ``SACLoss`` several ways, the recipe's loss,
plain torch.

The step: ``SACLoss`` (two Q nets, delayed Q targets, batch 256, 256-256 networks as the recipe
builds them) on a batch of sparse-Ant data, the three loss terms summed, backward, ``optim.step()``
and the soft target update. Arms:

* ``default``: ``torch.optim.Adam`` as constructed by default (the single-tensor loop on CPU);
* ``fused``: ``Adam(fused=True)`` (what the recipe uses);
* ``compiled``: fused Adam, and the loss's forward and backward through ``torch.compile`` (one
  function; Dynamo splits it at ``.backward()``; compiled before the timing);
* ``compiled-loss``: fused Adam, the loss module's forward through ``torch.compile`` and an eager
  backward (how the PPO recipe compiles its loss);
* ``no-vmap``: fused Adam, ``SACLoss(deactivate_vmap=True)`` (the Q nets called one after the other);
* ``recipe``: ``recipes/utils_sac.TanhNormalSACLoss``, what ``recipes/sac_ant.py`` trains with
  (``SACLoss``'s losses on the networks' tensors, TorchRL's ``TanhNormal`` for the actions), fused Adam;
* ``plain-torch``: the same mathematics written on plain ``nn.Sequential`` networks and tensors, no
  loss module (its own networks of the same sizes; a reference for the loss module's own cost).

The arms run interleaved over ``--rounds`` rounds of ``--steps`` steps each, one torch thread;
the table gives each arm's median ms per step and its speed against the first arm. ``--batch-size``
sets the rows per step (256 in the recipe; a counterfactual buffer returns ``K × 256`` rows, ``K`` the
machine's non-terminal states: 1,280 for HalfCheetah's, 2,304 for Ant's) and ``--arms`` the arms
run. No assertion is made on the timings.

Run (from the repository root)::

    python benchmarks/bench_sac_update.py --rounds 5 --steps 50
    python benchmarks/bench_sac_update.py --arms recipe --batch-size 2304 --rounds 3 --steps 20
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import torch
from torchrl.modules import ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "recipes"))

from utils_common import load_config  # noqa: E402
from utils_ppo import make_target_env  # noqa: E402
from utils_sac import TanhNormalSACLoss, make_sac_models  # noqa: E402
from variants import SAC_VARIANTS  # noqa: E402


def make_step(
    actor: torch.nn.Module, qvalue: torch.nn.Module, env: Any, batch: Any, *, fused: bool,
    compile: Literal["off", "step", "loss"] = "off", vmap: bool = True,
) -> Callable[[], None]:
    """One arm's gradient step on ``batch`` (its own loss module and optimiser over the shared networks).

    ``compile``: ``"step"`` compiles the loss's forward and backward as one function, ``"loss"`` the
    loss module's forward only (the backward eager), ``"off"`` neither.
    """
    loss = SACLoss(
        actor, qvalue, num_qvalue_nets=2, loss_function="l2", delay_qvalue=True,
        action_spec=env.full_action_spec_unbatched["action"], deactivate_vmap=not vmap,
    )  # fmt: skip
    loss.make_value_estimator(gamma=0.99)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4, fused=fused)
    target = SoftUpdate(loss, tau=0.005)

    # "loss": the loss module's forward compiled, the backward eager (as make_update does for PPO)
    loss_call = torch.compile(loss) if compile == "loss" else loss

    def forward_backward(data):
        out = loss_call(data)
        (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
        return out.detach()

    run = torch.compile(forward_backward) if compile == "step" else forward_backward

    def step() -> None:
        optim.zero_grad(set_to_none=True)
        run(batch)
        optim.step()
        target.step()

    return step


def make_recipe_step(
    actor_net: torch.nn.Module, q_nets: torch.nn.ModuleList, env: Any, batch: Any
) -> Callable[[], None]:
    """The recipe's step: :class:`utils_sac.TanhNormalSACLoss` (SACLoss's mathematics on the tensors), fused Adam."""
    space = env.full_action_spec_unbatched["action"].space
    loss = TanhNormalSACLoss(actor_net, q_nets, obs_key="observation", low=space.low, high=space.high, gamma=0.99)
    optim = torch.optim.Adam(loss.trainable_parameters(), lr=3e-4, fused=True)

    def step() -> None:
        optim.zero_grad(set_to_none=True)
        out = loss(batch)
        (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
        optim.step()
        loss.soft_update(0.005)

    return step


def make_plain_step(n_obs: int, n_act: int, batch: Any, hidden: int = 256) -> Callable[[], None]:
    """The same SAC mathematics on plain ``nn.Sequential`` networks and tensors (no TensorDict, no loss
    module): two Q nets and their delayed copies, a tanh-normal actor, the learnt temperature, fused
    Adam, the soft update. A reference for how much of the step is the loss module's own work."""

    def mlp(n_in: int, n_out: int) -> torch.nn.Module:
        return torch.nn.Sequential(
            torch.nn.Linear(n_in, hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, hidden), torch.nn.ReLU(),
            torch.nn.Linear(hidden, n_out),
        )  # fmt: skip

    actor, q_nets = mlp(n_obs, 2 * n_act), torch.nn.ModuleList([mlp(n_obs + n_act, 1) for _ in range(2)])
    targets = copy.deepcopy(q_nets).requires_grad_(False)
    log_alpha = torch.zeros((), requires_grad=True)
    params = [*actor.parameters(), *q_nets.parameters(), log_alpha]
    optim = torch.optim.Adam(params, lr=3e-4, fused=True)
    obs, action = batch["observation"], batch["action"]
    next_obs, reward = batch["next", "observation"], batch["next", "reward"]
    not_done = (~batch["next", "terminated"]).float()

    def sample(o: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, raw = actor(o).chunk(2, -1)
        scale = torch.nn.functional.softplus(raw) + 1e-4
        u = loc + scale * torch.randn_like(loc)
        a = torch.tanh(u)
        log_prob = torch.distributions.Normal(loc, scale).log_prob(u) - torch.log1p(-a.pow(2) + 1e-6)
        return a, log_prob.sum(-1, keepdim=True)

    def q_pair(nets: torch.nn.ModuleList, o: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([o, a], -1)
        return nets[0](x), nets[1](x)

    def step() -> None:
        alpha = log_alpha.exp()
        with torch.no_grad():
            next_a, next_lp = sample(next_obs)
            target = reward + 0.99 * not_done * (torch.min(*q_pair(targets, next_obs, next_a)) - alpha * next_lp)
        q1, q2 = q_pair(q_nets, obs, action)
        loss_q = (q1 - target).pow(2).mean() + (q2 - target).pow(2).mean()
        new_a, lp = sample(obs)
        q_nets.requires_grad_(False)
        loss_actor = (alpha.detach() * lp - torch.min(*q_pair(q_nets, obs, new_a))).mean()
        q_nets.requires_grad_(True)
        loss_alpha = -(log_alpha * (lp.detach() - n_act)).mean()
        optim.zero_grad(set_to_none=True)
        (loss_q + loss_actor + loss_alpha).backward()
        optim.step()
        with torch.no_grad():
            torch._foreach_lerp_(list(targets.parameters()), list(q_nets.parameters()), 0.005)

    return step


ARMS = ("default", "fused", "compiled", "compiled-loss", "no-vmap", "recipe", "plain-torch")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--batch-size", type=int, default=256, help="rows per gradient step")
    parser.add_argument("--arms", nargs="+", default=list(ARMS), choices=ARMS)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = load_config(ROOT / "recipes" / "config_sac_ant.yaml", ["env.name=SparseAnt"], SAC_VARIANTS)
    n_obs = 105  # Ant-v5's observation
    env = make_target_env(cfg, None, (torch.zeros(n_obs), torch.ones(n_obs)), 0)
    actor, actor_net, q_nets = make_sac_models(cfg, env)
    qvalue = ValueOperator(q_nets[0], in_keys=["action", "observation"])  # SACLoss makes the second Q net
    data = env.rollout(300, break_when_any_done=False)
    batch = data[torch.randint(0, data.shape[0], (args.batch_size,))].clone()
    builders: dict[str, Callable[[], Callable[[], None]]] = {
        "default": lambda: make_step(actor, qvalue, env, batch, fused=False),
        "fused": lambda: make_step(actor, qvalue, env, batch, fused=True),
        "compiled": lambda: make_step(actor, qvalue, env, batch, fused=True, compile="step"),
        "compiled-loss": lambda: make_step(actor, qvalue, env, batch, fused=True, compile="loss"),
        "no-vmap": lambda: make_step(actor, qvalue, env, batch, fused=True, vmap=False),
        "recipe": lambda: make_recipe_step(actor_net, q_nets, env, batch),
        "plain-torch": lambda: make_plain_step(n_obs, env.full_action_spec_unbatched["action"].shape[-1], batch),
    }
    arms = {name: builders[name]() for name in args.arms}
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
    base = statistics.median(times[args.arms[0]])
    print(f"SAC gradient step, batch {args.batch_size}, one thread, {args.rounds} rounds of {args.steps} steps")
    print(f"| arm | ms per step (median) | rounds | speed against {args.arms[0]} |\n|---|---:|---|---:|")
    for name, values in times.items():
        mid = statistics.median(values)
        print(f"| {name} | {mid:.1f} | {' '.join(f'{v:.1f}' for v in values)} | {base / mid:.2f}x |")
    env.close()


if __name__ == "__main__":
    main()
