"""Train a source agent on a tabular task and write its source artifact (machine, Eq. 5 potentials, γ).

The agent is tabular Q-learning over the product of the env's state and its RM state, on a batched
tensor env (thousands of envs at once); the potentials are Eq. 5, the mean of ``max_a Q(s, u)`` over
the states an ε-greedy rollout of the trained agent visits, per RM state. The artifact records the
env, frames, seed, command and commit, and is what the target recipes (and ``nrt translate``) read.

The artifacts shipped in ``torchrl_nrt/envs/sources/`` were made with::

    python recipes/train_source.py --env NChain-5 --out torchrl_nrt/envs/sources/NChain-5.json
    python recipes/train_source.py --env NChain-F --out torchrl_nrt/envs/sources/NChain-F.json
    python recipes/train_source.py --env TextSign --out torchrl_nrt/envs/sources/TextSign.json
    python recipes/train_source.py --env SignWithTrap --out torchrl_nrt/envs/sources/SignWithTrap.json
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from torchrl_nrt.envs import env_spec, list_envs, make_env
from torchrl_nrt.translation.artifact import SourceArtifact
from torchrl_nrt.translation.estimates import potentials_from_rollout
from torchrl_nrt.translation.tabular import TabularQ


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="NChain-F", choices=[n for n in list_envs() if env_spec(n).state_keys])
    parser.add_argument("--frames", type=int, default=256_000, help="env steps of training, summed over the batch")
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--max-steps", type=int, default=100, help="episode limit of the source task")
    parser.add_argument("--gamma", type=float, default=0.9)
    parser.add_argument("--lr", type=float, default=0.3)
    parser.add_argument("--epsilon", type=float, default=0.1, help="final exploration rate (and of the Eq. 5 rollout)")
    parser.add_argument("--rollout-steps", type=int, default=200, help="steps of the Eq. 5 rollout (per env)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("source.json"))
    return parser.parse_args()


def commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> None:
    args = parse_args()
    env = make_env(args.env, batch_size=[args.num_envs], max_steps=args.max_steps)
    agent = TabularQ(env, env_spec(args.env).state_keys, gamma=args.gamma, lr=args.lr, epsilon=args.epsilon)
    stats = agent.train(args.frames, seed=args.seed)
    greedy = agent.greedy_return(args.max_steps)
    data = agent.rollout(args.rollout_steps, epsilon=args.epsilon, seed=args.seed)
    rm = env.transform[1].rm
    potentials = potentials_from_rollout(data, agent.value, rm, gamma=args.gamma)
    provenance = {
        "env": args.env,
        "agent": "tabular Q-learning (torchrl_nrt.translation.tabular.TabularQ)",
        "frames": args.frames,
        "num_envs": args.num_envs,
        "seed": args.seed,
        "max_steps": args.max_steps,
        "epsilon": args.epsilon,
        "rollout_steps": args.rollout_steps,
        "greedy_return": greedy,
        "training_episodes": stats["episodes"],
        "samples_per_state": dict(zip(map(str, rm.states), potentials.counts.tolist(), strict=True)),
        "command": "python recipes/train_source.py " + " ".join(sys.argv[1:]),
        "commit": commit(),
    }
    path = SourceArtifact.from_potentials(potentials, provenance).save(args.out)
    print(f"env {args.env}: greedy return {greedy:.3f}, training episodes {stats['episodes']}")
    print(f"potentials: {{{', '.join(f'{s}: {v:.4g}' for s, v in potentials.as_dict().items())}}}")
    if potentials.unvisited:
        print(f"unvisited RM states (no potential): {potentials.unvisited}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
