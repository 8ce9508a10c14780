"""Per-step overhead of the full reward-machine transform stack on a TorchRL ``GymEnv("Ant-v5")`` rollout.

The arms, measured side by side in one run:

* **(a) bare**: ``GymEnv("Ant-v5")`` with an info dict reader for ``x_position`` and ``reward_ctrl``;
* **(b) StepCounter**: the same env in a ``TransformedEnv`` with ``StepCounter()`` only, the cost of a
  cheap, standard TorchRL transform;
* **(c) RM stack**: the same env with ``LabelingTransform`` (five ``x_position`` thresholds) +
  ``RewardMachineTransform`` + ``RewardMachineReward`` (the A.3 machine's own rewards, which read
  ``reward_ctrl``) + ``RewardMachineStateObservation``, on the shipped A.3 machine (``load_rm("SparseAnt")``);
* **(d) four no-ops**: four transforms that each write one constant key, the floor cost of any
  four-transform stack in TorchRL's ``Compose`` (context for the ratio);
* **(e) fused stack**: the same four stages as one :class:`~torchrl_nrt.transforms.RewardMachineStack`
  (one fused step; the labels and transition id kept local, so two entries fewer);
* **(f) fused, all entries**: (e) writing the labels and transition id too (the fused step alone);
* **(g) one no-op, (e)'s entries**: one transform writing constant entries of the shapes (e) writes
  (the RM state, declared as a state entry, the one-hot and a reward entry): the floor of (e);
* **(h) fused, tensor path**: (e) with its single-env Python path (``transforms/_scalar.py``) off, so
  the stack runs its batched tensor step on the one env: what that path buys is (e) − (h).

Each timed run is ``env.rollout(--steps, policy, break_when_any_done=False)`` with a
``RandomPolicy`` over the same action spec (the same sampling cost in each arm) after seeding torch
and the env with ``--seed``, so every arm replays the same trajectory (checked: "trajectories
equal"). The arms are interleaved over ``--repeats`` rounds, in a rotating order, to cancel drift.
Reported: the median µs/step of each arm, the overheads (x − a) as medians of the per-round paired
differences, and the ratios (x − a) / (b − a) (project target for the RM stack: <= 1.5). Each arm is
checked once with ``torchrl.envs.utils.check_env_specs`` and warmed up before timing. No assertion
is made on the timings.

Run (from the repository root)::

    .venv/bin/python benchmarks/bench_stack_overhead.py
    .venv/bin/python benchmarks/bench_stack_overhead.py --steps 2000 --repeats 9 --threads 1 \\
        --json bench_stack_overhead.json
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Compose, EnvBase, GymEnv, StepCounter, Transform, TransformedEnv
from torchrl.envs.libs.gym import default_info_dict_reader
from torchrl.envs.utils import RandomPolicy, check_env_specs

from torchrl_nrt import RewardMachine
from torchrl_nrt.envs import load_rm
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.transforms import (
    LabelingTransform,
    RewardMachineReward,
    RewardMachineStack,
    RewardMachineStateObservation,
    RewardMachineTransform,
)

THRESHOLDS = {"c": 2.0, "e": 4.0, "f": 6.0, "g": 8.0, "a": 10.0}
ARMS = (
    "bare", "StepCounter", "RM stack", "4 no-ops", "fused stack", "fused, all entries", "no-op, (e)'s entries",
    "fused, tensor path",
)  # fmt: skip


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="Ant-v5")
    parser.add_argument("--steps", type=int, default=2000, help="rollout length of each timed run")
    parser.add_argument("--repeats", type=int, default=9, help="interleaved rounds (one run per arm each)")
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers to this file")
    return parser.parse_args(argv)


def base_env(name: str) -> GymEnv:
    """The gym env with ``x_position`` (float64) and ``reward_ctrl`` (float32) read from its info dict."""
    env = GymEnv(name)
    reader = default_info_dict_reader(
        ["x_position", "reward_ctrl"],
        spec=[Unbounded((), dtype=torch.float64), Unbounded((), dtype=torch.float32)],
    )
    env.set_info_dict_reader(reader)
    return env


def conditions() -> dict[str, dict[str, object]]:
    """The five ``x_position`` thresholds of the A.3 machine."""
    return {p: {"key": "x_position", "op": ">", "value": v} for p, v in THRESHOLDS.items()}


def fused_stack(rm: RewardMachine, *, all_entries: bool, scalar_path: bool = True) -> RewardMachineStack:
    """The same four stages as :func:`rm_stack`, fused."""
    table = RewardTable.from_machine(rm)
    return RewardMachineStack(
        rm, conditions(), table, one_hot=True, write_labels=all_entries, write_transition=all_entries,
        scalar_path=scalar_path,
    )  # fmt: skip


def rm_stack(rm: RewardMachine) -> Compose:
    """Labeler + RM state + RM reward + one-hot RM state observation."""
    return Compose(
        LabelingTransform(rm, conditions()),
        RewardMachineTransform(rm),
        RewardMachineReward(RewardTable.from_machine(rm)),
        RewardMachineStateObservation(rm),
    )


class NoOp(Transform):
    """Writes one constant scalar entry at reset and step: the floor cost of one transform and one key."""

    def __init__(self, key: str) -> None:
        super().__init__(in_keys=[], out_keys=[key])
        self.value = torch.zeros(())

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict.set(self.out_keys[0], self.value)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset.set(self.out_keys[0], self.value)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.out_keys[0]] = Unbounded(observation_spec.shape, device=observation_spec.device)
        return observation_spec


class NoOpEntries(Transform):
    """Writes (e)'s entries as constants: an int64 state (also a state-spec entry), a one-hot, a reward."""

    def __init__(self, num_states: int) -> None:
        super().__init__(in_keys=[], out_keys=["rm_state", "rm_state_onehot", "shaped_reward"])
        self.state = torch.zeros((), dtype=torch.int64)
        self.onehot = torch.zeros(num_states)
        self.reward = torch.zeros(1)

    def _write(self, td: TensorDictBase) -> TensorDictBase:
        return td.set("rm_state", self.state.clone()).set("rm_state_onehot", self.onehot.clone())

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._write(next_tensordict).set("shaped_reward", next_tensordict["reward"] + 0.0)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._write(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec["rm_state"] = Unbounded(
            observation_spec.shape, dtype=torch.int64, device=observation_spec.device
        )
        observation_spec["rm_state_onehot"] = Unbounded(
            (*observation_spec.shape, self.onehot.numel()), device=observation_spec.device
        )
        return observation_spec

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        reward_spec["shaped_reward"] = reward_spec["reward"].clone()
        return reward_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        state = input_spec.get("full_state_spec", None)
        if state is None:
            state = Composite(shape=input_spec.shape, device=input_spec.device)
        state["rm_state"] = Unbounded(input_spec.shape, dtype=torch.int64, device=input_spec.device)
        input_spec["full_state_spec"] = state
        return input_spec


def build_arms(name: str, rm: RewardMachine) -> dict[str, EnvBase]:
    """The arms, each on its own env instance."""
    return {
        "bare": base_env(name),
        "StepCounter": TransformedEnv(base_env(name), StepCounter()),
        "RM stack": TransformedEnv(base_env(name), rm_stack(rm)),
        "4 no-ops": TransformedEnv(base_env(name), Compose(*(NoOp(f"noop_{i}") for i in range(4)))),
        "fused stack": TransformedEnv(base_env(name), fused_stack(rm, all_entries=False)),
        "fused, all entries": TransformedEnv(base_env(name), fused_stack(rm, all_entries=True)),
        "no-op, (e)'s entries": TransformedEnv(base_env(name), NoOpEntries(len(rm.states))),
        "fused, tensor path": TransformedEnv(base_env(name), fused_stack(rm, all_entries=False, scalar_path=False)),
    }


def timed_rollout(env: EnvBase, policy: RandomPolicy, steps: int, seed: int) -> tuple[float, float]:
    """Seconds per step of one seeded rollout, and a checksum of its observations."""
    torch.manual_seed(seed)
    env.set_seed(seed)
    start = time.perf_counter()
    td = env.rollout(steps, policy, break_when_any_done=False)
    elapsed = time.perf_counter() - start
    return elapsed / steps, float(td["next", "observation"].sum())


def rotated(items: tuple[str, ...], k: int) -> tuple[str, ...]:
    """``items`` rotated left by ``k``."""
    k %= len(items)
    return items[k:] + items[:k]


def run(args: argparse.Namespace) -> dict[str, object]:
    """Checks, warms up and times the arms; returns the figures."""
    rm = load_rm("SparseAnt")
    envs = build_arms(args.env, rm)
    policies = {arm: RandomPolicy(env.action_spec) for arm, env in envs.items()}
    for env in envs.values():
        check_env_specs(env, seed=args.seed)
    for arm in ARMS:
        timed_rollout(envs[arm], policies[arm], min(args.steps, 200), args.seed)
    per_step: dict[str, list[float]] = {arm: [] for arm in ARMS}
    checksums: set[float] = set()
    for r in range(args.repeats):
        for arm in rotated(ARMS, r):
            seconds, checksum = timed_rollout(envs[arm], policies[arm], args.steps, args.seed)
            per_step[arm].append(seconds * 1e6)
            checksums.add(checksum)
    for env in envs.values():
        env.close()
    return summarize(per_step, len(checksums) == 1)


def summarize(per_step: dict[str, list[float]], same_trajectory: bool) -> dict[str, object]:
    """Medians per arm and of the per-round paired overheads, and the ratios to StepCounter's."""
    bare = per_step["bare"]
    overhead = {arm: statistics.median(x - a for a, x in zip(bare, per_step[arm], strict=True)) for arm in ARMS[1:]}
    counter = overhead["StepCounter"]
    return {
        "us_per_step": {arm: statistics.median(v) for arm, v in per_step.items()},
        "us_per_step_all": per_step,
        "overhead_us": overhead,
        "ratio": {arm: (v / counter if counter > 0 else float("nan")) for arm, v in overhead.items()},
        "trajectories_equal": same_trajectory,
    }


def markdown_table(res: dict[str, object]) -> str:
    """The results as a markdown table."""
    us, overhead, ratio = res["us_per_step"], res["overhead_us"], res["ratio"]
    labels = {
        "StepCounter": "(b) + StepCounter",
        "RM stack": "(c) + RM stack, four transforms (labels, state, reward, one-hot)",
        "4 no-ops": "(d) + four no-op transforms, one key each",
        "fused stack": "(e) + RewardMachineStack (the four stages fused; labels, transition kept local)",
        "fused, all entries": "(f) + RewardMachineStack writing every entry of (c)",
        "no-op, (e)'s entries": "(g) + one no-op transform writing (e)'s entries (the floor of (e))",
        "fused, tensor path": "(h) (e) with its single-env Python path off (the tensor step on one env)",
    }
    rows = [
        "| arm | µs/step | overhead vs bare (µs/step) | overhead / StepCounter's |",
        "|---|---:|---:|---:|",
        f"| (a) bare GymEnv + info reader | {us['bare']:.1f} | — | — |",
    ]
    rows += [f"| {labels[arm]} | {us[arm]:.1f} | {overhead[arm]:.1f} | {ratio[arm]:.2f} |" for arm in ARMS[1:]]
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {platform.python_implementation()} {platform.python_version()}, "
        f"env {args.env}, torch threads: {torch.get_num_threads()}, steps: {args.steps}, "
        f"repeats: {args.repeats} (interleaved, medians), seed: {args.seed}"
    )
    res = run(args)
    print(f"trajectories equal: {res['trajectories_equal']}\n")
    print(markdown_table(res))
    if args.json is not None:
        config = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        config["torch_threads"] = torch.get_num_threads()
        args.json.write_text(json.dumps({"config": config, "results": res}, indent=2) + "\n", encoding="utf-8")
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
