"""Cost of counterfactual replay: sampling from ``CounterfactualReplayBuffer`` against a plain
``TensorDictReplayBuffer``.

Both buffers hold the same stored steps of the sparse HalfCheetah task (the A.3 machine: 6 states,
5 non-terminal), collected once with a random policy through ``make_stacked_env`` with the labels
and the env's own ``terminated`` written. Timed, one after another in one process, each the best of
``--repeats`` runs of ``--samples`` draws:

* **plain**: ``TensorDictReplayBuffer.sample()`` of ``--batch`` rows;
* **CRM, same stored rows**: ``CounterfactualReplayBuffer.sample()`` of ``--batch`` stored rows, which
  returns ``--batch × 5`` rows;
* **CRM, same rows out**: ``--batch // 5`` stored rows, ``--batch`` rows out (what ``dqn_nchain.py``'s
  ``*-crm`` variants draw per gradient step).

Also printed: the bytes one stored step takes (the storage holds one row per real step with or
without counterfactual replay; the expansion exists only in the sampled batch) and the bytes of the
sampled batches. No assertion is made on the timings.

Run (from the repository root)::

    .venv/bin/python benchmarks/bench_crm.py --threads 1
"""

from __future__ import annotations

import argparse
import time

import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_nrt.envs import load_rm, make_stacked_env
from torchrl_nrt.replay import CounterfactualReplayBuffer
from torchrl_nrt.rm.reward_table import RewardTable


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--stored", type=int, default=4000, help="steps collected into the buffers")
    parser.add_argument("--samples", type=int, default=200, help="draws per timed run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None)
    return parser.parse_args()


def best_us(fn, samples: int, repeats: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(samples):
            fn()
        best = min(best, (time.perf_counter() - start) / samples)
    return best * 1e6


def main() -> None:
    args = parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rm = load_rm("SparseHalfCheetah")
    table = RewardTable.from_machine(rm)
    env = make_stacked_env(
        "SparseHalfCheetah", table, one_hot=True, write_labels=True, write_env_terminated=True, num_envs=4, seed=0
    )
    data = env.rollout(args.stored // 4, break_when_any_done=False).reshape(-1)
    env.close()
    plain = TensorDictReplayBuffer(storage=LazyTensorStorage(len(data)), batch_size=args.batch)
    crm = CounterfactualReplayBuffer(rm, table, storage=LazyTensorStorage(len(data)), batch_size=args.batch)
    crm_small = CounterfactualReplayBuffer(
        rm, table, storage=LazyTensorStorage(len(data)), batch_size=args.batch // crm.num_counterfactuals
    )
    for rb in (plain, crm, crm_small):
        rb.extend(data)
    k = crm.num_counterfactuals
    t_plain = best_us(plain.sample, args.samples, args.repeats)
    t_crm = best_us(crm.sample, args.samples, args.repeats)
    t_small = best_us(crm_small.sample, args.samples, args.repeats)
    row_bytes = data[0].bytes()
    print(
        f"machine: A.3 ({len(rm.states)} states, K = {k} counterfactual states); {len(data)} stored steps; "
        f"torch threads {torch.get_num_threads()}"
    )
    print("| draw | rows out | µs per sample() | / plain |")
    print("|---|---:|---:|---:|")
    print(f"| plain, {args.batch} rows | {args.batch} | {t_plain:.0f} | 1.00 |")
    print(f"| CRM, {args.batch} stored rows | {args.batch * k} | {t_crm:.0f} | {t_crm / t_plain:.2f} |")
    print(f"| CRM, {args.batch // k} stored rows | {args.batch // k * k} | {t_small:.0f} | {t_small / t_plain:.2f} |")
    print(f"bytes per stored step: {row_bytes} (with or without CRM: the storage holds the real steps only);")
    print(
        f"a sampled batch: plain {plain.sample().bytes()} B, CRM of {args.batch} stored rows {crm.sample().bytes()} B"
    )


if __name__ == "__main__":
    main()
