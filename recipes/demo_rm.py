"""Demo: the reward-machine transforms composed on a real MuJoCo env, printing RM states and rewards.

Sparse HalfCheetah-v5 with the paper's appendix A.3 machine (the env's default checkpoints at x = 1,
3, 5, 7, goal at x = 10; the paper's are 2, 4, 6, 8). The policy is an open-loop gait (a sine per
joint, alternating phases), not a learner: it runs forward, so the machine walks through its states.
Each step the stack

1. labels s' from ``x_position`` (read from the env's info dict),
2. steps the RM state, ending the episode on the terminal state,
3. adds the RM reward to the env reward (the machine's own edge rewards: control cost, 1000 at the
   goal) plus potential shaping ``γφ(u') − φ(u)`` with illustrative potentials,
4. exposes the RM state as a one-hot observation.

Run (from the repository root)::

    python recipes/demo_rm.py [--steps 1000] [--gamma 0.99]
"""

from __future__ import annotations

import argparse
import math

import torch
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import Compose, GymEnv, StepCounter, TransformedEnv
from torchrl.envs.libs.gym import default_info_dict_reader

from torchrl_nrt.envs import load_rm
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.transforms import (
    LabelingTransform,
    RewardMachineReward,
    RewardMachineStateObservation,
    RewardMachineTransform,
)

CHECKPOINTS = {"c": 2.0, "e": 4.0, "f": 6.0, "g": 8.0, "a": 10.0}


def make_env(rm: RewardMachine, gamma: float, max_steps: int) -> TransformedEnv:
    """HalfCheetah-v5 with the x position and control cost read from info, and the RM stack."""
    env = GymEnv("HalfCheetah-v5")
    env.set_info_dict_reader(
        default_info_dict_reader(
            ["x_position", "reward_ctrl"], spec=[Unbounded((), dtype=torch.float64), Unbounded((), dtype=torch.float32)]
        )
    )
    conditions = {p: {"key": "x_position", "op": ">", "value": x} for p, x in CHECKPOINTS.items()}
    # illustrative potentials: each checkpoint is one chain step closer to the goal (state k -> 0.99^(5-k))
    potentials = [100.0 * 0.99 ** (len(rm.states) - 1 - rm.state_index(s)) for s in rm.states]
    table = RewardTable.potential_shaping(rm, potentials, gamma, keep_machine_rewards=True)
    return TransformedEnv(
        env,
        Compose(
            StepCounter(max_steps),
            LabelingTransform(rm, conditions),
            RewardMachineTransform(rm),
            RewardMachineReward(table, add_env_reward=False),
            RewardMachineStateObservation(rm),
        ),
    )


def gait_policy(td: TensorDictBase) -> TensorDictBase:
    """Open-loop gait: joint j follows sin(0.5 t + π·(j mod 2))."""
    t = float(td["step_count"].item())
    phases = torch.tensor([0.0, math.pi] * 3)
    return td.set("action", torch.sin(0.5 * t + phases))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--gamma", type=float, default=0.99)
    args = parser.parse_args()

    rm = load_rm("SparseHalfCheetah")
    env = make_env(rm, args.gamma, args.steps)
    env.set_seed(0)
    data = env.rollout(args.steps, gait_policy)

    nxt = data["next"]
    states, x = nxt["rm_state"], nxt["x_position"]
    reward = nxt["shaped_reward"].squeeze(-1)
    print(f"machine: {rm}")
    print(f"{'step':>5} {'x':>7} {'RM state':>8} {'labels':>12} {'RM reward':>10}")
    previous = data["rm_state"][0].item()
    for t in range(len(data)):
        u = states[t].item()
        if u != previous or t == 0 or t == len(data) - 1:
            labels = (
                "".join(p for p, on in zip(rm.propositions, nxt["rm_labels"][t].tolist(), strict=True) if on) or "-"
            )
            print(f"{t + 1:5d} {x[t].item():7.2f} {rm.states[u]:8d} {labels:>12} {reward[t].item():10.3f}")
        previous = u
    ended = bool(nxt["terminated"][-1])
    print(f"steps: {len(data)}, final RM state: {rm.states[states[-1].item()]}, terminated: {ended}")
    print(f"return of the RM reward: {reward.sum().item():.2f}; env reward (dense run reward): "
          f"{nxt['reward'].sum().item():.2f}; one-hot of the last state: {nxt['rm_state_onehot'][-1].tolist()}")


if __name__ == "__main__":
    main()
