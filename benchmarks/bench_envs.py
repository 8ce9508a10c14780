"""Env-steps per second of the shipped envs, with and without the RM transforms.

For the tensor envs (NChain-5, NChain-F, TextSign, SignWithTrap) at batch sizes 1, 256 and 4096,
and for the gymnasium/dm-control envs at batch 1: ``--steps`` calls of ``step_and_maybe_reset``
(what TorchRL's collectors call, partial resets included) with uniformly random actions, the data
not stored, best of ``--repeats`` after a warm-up. "bare" is ``make_env(name, rm_transforms=False)``;
"RM" adds the labeler and RM state transform (``make_env(name)``); the ratio is bare/RM time per
step. The project target for the tensor envs: >= 1M env-steps/s at batch 4096 on 2 cores. No
assertion is made on timings.

Run (from the repository root)::

    python benchmarks/bench_envs.py
    python benchmarks/bench_envs.py --steps 200 --repeats 3 --json bench_envs.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from torchrl_nrt.envs import make_env

TENSOR_ENVS = ("NChain-5", "NChain-F", "TextSign", "SignWithTrap")
SIM_ENVS = ("SparseHalfCheetah", "SparseAnt", "SparseHopper", "SparseCheetahDMC")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 256, 4096])
    parser.add_argument("--steps", type=int, default=300, help="rollout steps per timed run (tensor envs)")
    parser.add_argument("--sim-steps", type=int, default=1000, help="rollout steps per timed run (simulators)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--json", type=Path, default=None)
    return parser.parse_args(argv)


def random_policy(env: EnvBase):
    """Uniform random actions drawn by the action spec (the same cost with and without transforms)."""
    spec = env.full_action_spec["action"]

    def policy(td: TensorDictBase) -> TensorDictBase:
        return td.set("action", spec.rand())

    return policy


def steps_per_second(env: EnvBase, steps: int, repeats: int) -> float:
    """Env-steps per second (batch × steps / wall time), best of ``repeats`` after a warm-up."""
    policy = random_policy(env)

    def run(n: int) -> None:
        td = env.reset()
        for _ in range(n):
            _, td = env.step_and_maybe_reset(policy(td))

    run(min(steps, 50))
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        run(steps)
        best = min(best, time.perf_counter() - start)
    return max(env.batch_size.numel(), 1) * steps / best


def measure(name: str, batch: int | None, steps: int, repeats: int) -> dict[str, object]:
    """One row: bare and RM throughput of env ``name``."""
    options = {} if batch is None else {"batch_size": [batch] if batch > 1 else []}
    row: dict[str, object] = {"env": name, "batch": batch or 1}
    for label, rm in (("bare", False), ("rm", True)):
        env = make_env(name, rm_transforms=rm, **options)
        row[label] = steps_per_second(env, steps, repeats)
        env.close()
    row["ratio"] = row["bare"] / row["rm"]  # type: ignore[operator]
    return row


def markdown_table(rows: list[dict[str, object]]) -> str:
    """The rows as a markdown table."""
    lines = ["| env | batch | bare (env-steps/s) | with RM transforms | bare / RM |", "|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['env']} | {r['batch']} | {r['bare']:.3g} | {r['rm']:.3g} | {r['ratio']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {platform.python_implementation()} {platform.python_version()}, "
        f"threads {torch.get_num_threads()}, steps {args.steps} (simulators {args.sim_steps}), best of {args.repeats}"
    )
    rows = []
    for name in TENSOR_ENVS:
        for batch in args.batch_sizes:
            rows.append(measure(name, batch, args.steps, args.repeats))
            print(rows[-1])
    for name in SIM_ENVS:
        rows.append(measure(name, None, args.sim_steps, args.repeats))
        print(rows[-1])
    print()
    print(markdown_table(rows))
    if args.json is not None:
        args.json.write_text(
            json.dumps({"config": vars(args) | {"json": str(args.json)}, "results": rows}, indent=2) + "\n"
        )
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
