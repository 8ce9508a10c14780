"""``RewardMachine.next_state`` of this checkout against the same call at an earlier git revision.

The public step a user calls (``rm.next_state(u, labels)``: the compiled machine looked up for the
labels' device, the label check, the table step) is timed in two processes that import
``torchrl_nrt`` from different trees: the working tree, and the package of ``--against`` extracted
with ``git archive`` into a temporary folder (put first on ``PYTHONPATH``). Both step the A.2.2
NChain and A.3 HalfCheetah machines of ``tests/data`` through the same random label stream
(``[steps, batch, P]``, each proposition true with probability ``--p-true``), one call per time
step for the whole batch. The two processes alternate ``--rounds`` times (before, now, before,
now, ...) so a drift of the machine shows in both; each process keeps the best of ``--repeats``
timed passes after a warm-up. Each process also returns a digest of its whole next-state trace:
equal digests mean both revisions give the same states on every step. No assertion is made on
the timings.

Run (from the repository root)::

    python benchmarks/bench_rm_step_revisions.py --against a461d02~1
    python benchmarks/bench_rm_step_revisions.py --against a461d02~1 --batch-sizes 64 4096 --rounds 3 --threads 1
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
MACHINES = {
    "A.2.2 NChain": ROOT / "tests" / "data" / "nchain_a22.rm",
    "A.3 HalfCheetah": ROOT / "tests" / "data" / "halfcheetah_a3.rm",
}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--against", default=None, help="git revision whose torchrl_nrt is timed beside the working tree's"
    )
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[4096])
    parser.add_argument("--steps", type=int, default=300, help="time steps per timed pass")
    parser.add_argument("--repeats", type=int, default=5, help="timed passes per process (best is kept)")
    parser.add_argument("--rounds", type=int, default=2, help="before/now process pairs")
    parser.add_argument("--p-true", type=float, default=0.3, help="probability that each proposition holds")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads in both processes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="also write the rows to this file")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)  # one timing process
    return parser.parse_args(argv)


def time_public_step(args: argparse.Namespace) -> dict[str, object]:
    """Per-step seconds of ``rm.next_state`` per machine and batch size, with the trace digests."""
    import torchrl_nrt
    from torchrl_nrt import RewardMachine

    torch.set_num_threads(args.threads)
    rows = []
    for name, path in MACHINES.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the machines' overlapping-edge warnings
            rm = RewardMachine.from_file(path)
        for batch in args.batch_sizes:
            gen = torch.Generator().manual_seed(args.seed)
            labels = torch.rand(args.steps, batch, len(rm.propositions), generator=gen) < args.p_true
            u0 = torch.zeros(batch, dtype=torch.int64)

            def run(
                keep: bool = False, rm: RewardMachine = rm, labels: torch.Tensor = labels, u0: torch.Tensor = u0
            ) -> list[torch.Tensor]:
                u, trace = u0, []
                for t in range(args.steps):
                    u = rm.next_state(u, labels[t])
                    if keep:
                        trace.append(u)
                return trace

            digest = hashlib.sha256(torch.stack(run(keep=True)).numpy().tobytes()).hexdigest()[:16]
            with torch.inference_mode():
                run()
                best = float("inf")
                for _ in range(args.repeats):
                    start = time.perf_counter()
                    run()
                    best = min(best, time.perf_counter() - start)
            rows.append({"machine": name, "batch": batch, "us_per_step": best / args.steps * 1e6, "digest": digest})
    return {"package": str(Path(torchrl_nrt.__file__).resolve().parent.parent), "rows": rows}


def extract(revision: str, dest: Path) -> None:
    """Writes ``torchrl_nrt/`` as it was at ``revision`` under ``dest``."""
    archive = subprocess.run(["git", "archive", revision, "torchrl_nrt"], cwd=ROOT, capture_output=True, check=False)
    if archive.returncode != 0:
        raise SystemExit(f"git archive {revision} torchrl_nrt failed: {archive.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)


def timed_process(tree: Path, argv: list[str]) -> dict[str, object]:
    """Runs this script's worker with ``tree`` first on ``PYTHONPATH``; returns its JSON result."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), os.environ.get("PYTHONPATH", "")]))
    result = subprocess.run(
        [sys.executable, __file__, "--worker", *argv], env=env, capture_output=True, text=True, check=False
    )
    if result.returncode != 0:
        raise SystemExit(f"worker on {tree} failed:\n{result.stderr[-3000:]}")
    out = json.loads(result.stdout.strip().splitlines()[-1])
    if Path(out["package"]) != tree.resolve():
        raise SystemExit(f"the worker imported torchrl_nrt from {out['package']}, not from {tree}")
    return out


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.worker:
        print(json.dumps(time_public_step(args)))
        return
    if args.against is None:
        raise SystemExit("--against REVISION is required (e.g. --against a461d02~1)")
    worker_argv = [
        "--batch-sizes", *map(str, args.batch_sizes), "--steps", str(args.steps), "--repeats", str(args.repeats)
    ]
    worker_argv += ["--p-true", str(args.p_true), "--threads", str(args.threads), "--seed", str(args.seed)]
    samples: dict[tuple[str, str, int], list[float]] = {}
    digests: dict[tuple[str, str, int], set[str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        before = Path(tmp)
        extract(args.against, before)
        for _ in range(args.rounds):
            for label, tree in (("before", before), ("now", ROOT)):
                for row in timed_process(tree, worker_argv)["rows"]:
                    key = (label, row["machine"], row["batch"])
                    samples.setdefault(key, []).append(row["us_per_step"])
                    digests.setdefault((row["machine"], row["batch"], label), set()).add(row["digest"])
    short = subprocess.run(["git", "rev-parse", "--short", args.against], cwd=ROOT, capture_output=True, text=True)
    print(
        f"torch {torch.__version__}, threads {args.threads}, steps {args.steps}, repeats {args.repeats}, "
        f"rounds {args.rounds}"
    )
    print(f"before: {args.against} ({short.stdout.strip()})\n")
    print("| machine | batch | before (µs per step) | now (µs per step) | before / now | same trace |")
    print("|---|---:|---:|---:|---:|---|")
    rows = []
    for name in MACHINES:
        for batch in args.batch_sizes:
            old, new = min(samples[("before", name, batch)]), min(samples[("now", name, batch)])
            same = (
                digests[(name, batch, "before")] == digests[(name, batch, "now")]
                and len(digests[(name, batch, "now")]) == 1
            )
            rows.append(
                {
                    "machine": name,
                    "batch": batch,
                    "before_us": old,
                    "now_us": new,
                    "speedup": old / new,
                    "same_trace": same,
                }
            )
            print(f"| {name} | {batch} | {old:.1f} | {new:.1f} | {old / new:.2f}x | {same} |")
    if args.json is not None:
        args.json.write_text(json.dumps({"against": args.against, "rows": rows}, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
