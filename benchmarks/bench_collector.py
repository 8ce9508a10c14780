"""Collection frames/s of the PPO recipe's env and policy in one ``Collector``, with and without its per-step checks.

The env is ``recipes/ppo_ant.py``'s (``make_target_env``: the copies of ``--task``, the RM stack, the
translated reward, the fixed observation normalisation), the policy its compiled actor. Arms, each a
fresh ``Collector`` over the same env and policy:

* ``default``: TorchRL's defaults (the policy's outputs checked, trajectory ids tracked);
* ``recipe``: ``utils_common.make_collector``'s collector (``trust_policy=True``,
  ``track_traj_ids=False``).

Each arm collects ``--warmup`` batches (compilation included), then ``--batches`` timed ones; the
best batch gives its frames/s. The arms run in the order given, twice (``a b a b``), so a drift of
the machine shows. One torch thread. No assertion is made on the timings.

Run (from the repository root)::

    python benchmarks/bench_collector.py --task SparseHalfCheetah --num-envs 4
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch
from torchrl.collectors import Collector

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "recipes"))

from utils_common import load_config, make_collector  # noqa: E402
from utils_ppo import make_models, make_target_env, maybe_translate, observation_stats  # noqa: E402
from variants import PPO_VARIANTS  # noqa: E402

ARMS = ("default", "recipe")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="SparseHalfCheetah")
    parser.add_argument("--num-envs", type=int, default=4, help="env copies in the one process")
    parser.add_argument("--frames-per-batch", type=int, default=1024)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--batches", type=int, default=6)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    overrides = [f"env.name={args.task}", f"env.num_envs={args.num_envs}", "collector.num_workers=1"]
    cfg = load_config(ROOT / "recipes" / "config_ppo_ant.yaml", overrides, PPO_VARIANTS)
    env = make_target_env(
        cfg, maybe_translate(cfg, True), observation_stats(cfg, cfg.seed), cfg.seed, num_envs=args.num_envs
    )
    assert env.batch_size == (args.num_envs,) or args.num_envs == 1, env.batch_size
    actor, _ = make_models(cfg, env)
    print(f"{args.task}, {args.num_envs} copies, batches of {args.frames_per_batch} frames, one thread")
    print("| arm | frames/s (best batch) |\n|---|---:|")
    for name in [*ARMS, *ARMS]:
        if name == "recipe":  # the recipes' own collector (one process: collector.num_workers=1)
            collector = make_collector(
                cfg, None, env, actor, compile_policy=True, frames_per_batch=args.frames_per_batch, total_frames=-1
            )
        else:
            collector = Collector(
                env, actor, frames_per_batch=args.frames_per_batch, total_frames=-1,
                auto_register_policy_transforms=False, compile_policy=True,
            )  # fmt: skip
        batches = iter(collector)
        for _ in range(args.warmup):
            next(batches)
        best = float("inf")
        for _ in range(args.batches):
            start = time.perf_counter()
            next(batches)
            best = min(best, time.perf_counter() - start)
        print(f"| {name} | {args.frames_per_batch / best:,.0f} |", flush=True)
        collector.shutdown(close_env=False)
    env.close()


if __name__ == "__main__":
    main()
