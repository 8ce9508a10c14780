"""Throughput of the compiled reward-machine step against a per-environment Python stepper.

Measured, per machine (A.2.2 NChain and A.3 HalfCheetah from ``tests/data``) and per batch size:

* **compiled**: ``CompiledRewardMachine.step(u, labels)`` on CPU, one call per time step for the
  whole batch (``u`` int64 ``[batch]``, ``labels`` bool ``[batch, P]``);
* **reference**: :class:`torchrl_nrt.rm.reference.ReferenceStepper` called once per environment per
  time step from a Python loop, the way classic reward-machine libraries step. It receives the true
  propositions as Python ``frozenset`` objects, built outside the timed region (one shared object
  per distinct label vector, so their hashes are cached: the reference's best case);
* **compiled next_state**: ``CompiledRewardMachine.next_state(u, labels)``, what
  ``RewardMachine.next_state`` calls (the next state alone: in table mode one lookup);
* **compiled + torch.compile**: the same step wrapped in ``torch.compile`` (inductor fuses the bit
  packing and the gathers into one CPU kernel; compiled once per batch shape, before timing);
* **reference, tensor stream**: the same stepper fed from the label tensor itself, as it would be
  inside a TorchRL env: each step converts ``labels[t]`` to Python (``tolist``) and builds each
  env's set of true propositions in the timed loop.

Both consume the same random label stream ``[steps, batch, P]`` (each proposition true with
probability ``--p-true``, so transitions actually happen). Before timing, the two next-state and
transition traces over the whole stream are compared ("traces equal: True"). Each figure is the
best of ``--repeats`` timed runs after a warm-up; the ratio is compiled/reference transitions/s.
No assertion is made on the timings.

Run (from the repository root)::

    .venv/bin/python benchmarks/bench_next_state.py
    .venv/bin/python benchmarks/bench_next_state.py --threads 1 --batch-sizes 1 64 4096 --steps 500 \\
        --repeats 5 --json bench_next_state.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import torch

from torchrl_nrt import RewardMachine
from torchrl_nrt.rm.compiled import CompiledRewardMachine
from torchrl_nrt.rm.reference import ReferenceStepper

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"
MACHINES = {"A.2.2 NChain": DATA / "nchain_a22.rm", "A.3 HalfCheetah": DATA / "halfcheetah_a3.rm"}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 64, 4096])
    parser.add_argument("--steps", type=int, default=500, help="time steps per timed run")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per measurement (best is kept)")
    parser.add_argument("--p-true", type=float, default=0.3, help="probability that each proposition holds")
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers to this file")
    return parser.parse_args(argv)


def load_machine(path: Path) -> RewardMachine:
    """Loads a machine, silencing its overlapping-edge warnings."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return RewardMachine.from_file(path)


def label_stream(steps: int, batch: int, num_props: int, p_true: float, seed: int) -> torch.Tensor:
    """Random bool labels ``[steps, batch, P]``, each entry true with probability ``p_true``."""
    gen = torch.Generator().manual_seed(seed)
    return torch.rand(steps, batch, num_props, generator=gen) < p_true


def to_frozensets(labels: torch.Tensor, props: tuple[str, ...]) -> list[list[frozenset[str]]]:
    """``labels[t, i]`` as the frozenset of true proposition names (one shared object per label vector)."""
    canonical = [frozenset(p for i, p in enumerate(props) if code >> i & 1) for code in range(2 ** len(props))]
    codes = (labels.long() * (2 ** torch.arange(len(props)))).sum(-1)
    return [[canonical[c] for c in row] for row in codes.tolist()]


class FusedStep:
    """Wraps :meth:`CompiledRewardMachine.fused_step` with the ``.step`` name ``run_compiled`` calls."""

    def __init__(self, compiled: CompiledRewardMachine) -> None:
        self.step = compiled.fused_step()


def run_compiled(compiled: CompiledRewardMachine | FusedStep, u0: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Steps the whole batch through the stream; returns the final state indices."""
    u = u0
    for t in range(labels.shape[0]):
        u = compiled.step(u, labels[t])[0]
    return u


class NextStateStep:
    """Wraps :meth:`CompiledRewardMachine.next_state` as a ``.step`` whose first output ``run_compiled`` reads."""

    def __init__(self, compiled: CompiledRewardMachine) -> None:
        self.compiled = compiled

    def step(self, u: torch.Tensor, labels: torch.Tensor) -> tuple[torch.Tensor, None]:
        return self.compiled.next_state(u, labels), None


class GatherStep:
    """The table step before the flat table (as it was): the label check, labels packed by
    ``(labels * powers).sum(-1)``, then two gathers."""

    def __init__(self, compiled: CompiledRewardMachine) -> None:
        self.compiled = compiled

    def step(self, u: torch.Tensor, labels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        c = self.compiled
        c.check_labels(u, labels)
        transition = c.next_table[u, (labels * c.powers).sum(-1)]
        return c.transition_target[transition], transition


def run_reference(stepper: ReferenceStepper, u0: list[int], props: list[list[frozenset[str]]]) -> list[int]:
    """Steps each environment in a Python loop; returns the final state indices."""
    u = list(u0)
    step = stepper.step
    for row in props:
        for i, true_props in enumerate(row):
            u[i] = step(u[i], true_props)[0]
    return u


def run_reference_from_tensor(
    stepper: ReferenceStepper, u0: list[int], labels: torch.Tensor, names: tuple[str, ...]
) -> list[int]:
    """Steps each environment from the label tensor, converting each row to a set of true propositions."""
    u = list(u0)
    step = stepper.step
    for t in range(labels.shape[0]):
        for i, row in enumerate(labels[t].tolist()):
            u[i] = step(u[i], frozenset(p for p, on in zip(names, row, strict=True) if on))[0]
    return u


def traces_equal(
    compiled: CompiledRewardMachine, stepper: ReferenceStepper, labels: torch.Tensor, props: list[list[frozenset[str]]]
) -> bool:
    """Whether both give the same next state and transition id at every step of the stream."""
    u = torch.zeros(labels.shape[1], dtype=torch.int64)
    ref_u = [0] * labels.shape[1]
    for t in range(labels.shape[0]):
        u, transition = compiled.step(u, labels[t])
        ref = [stepper.step(ref_u[i], props[t][i]) for i in range(len(ref_u))]
        ref_u = [r[0] for r in ref]
        if u.tolist() != ref_u or transition.tolist() != [r[1] for r in ref]:
            return False
    return True


def best_seconds(fn: Callable[[], object], repeats: int) -> float:
    """Best wall time of ``repeats`` calls of ``fn``, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def measure(name: str, rm: RewardMachine, batch: int, args: argparse.Namespace) -> dict[str, object]:
    """Times both steppers on one machine and batch size; returns one result row."""
    labels = label_stream(args.steps, batch, len(rm.propositions), args.p_true, args.seed)
    props = to_frozensets(labels, rm.propositions)
    compiled = rm.compile("cpu")
    stepper = ReferenceStepper(rm)
    equal = traces_equal(compiled, stepper, labels, props)
    u0 = torch.full((batch,), rm.initial_index, dtype=torch.int64)
    ref_u0 = [rm.initial_index] * batch
    with torch.inference_mode():
        t_compiled = best_seconds(lambda: run_compiled(compiled, u0, labels), args.repeats)
        gather = GatherStep(compiled)
        t_gather = (
            best_seconds(lambda: run_compiled(gather, u0, labels), args.repeats)
            if compiled.mode == "table"
            else float("nan")
        )
        same = compiled.mode != "table" or bool(
            (run_compiled(gather, u0, labels) == run_compiled(compiled, u0, labels)).all()
        )
        nxt = NextStateStep(compiled)
        t_next = best_seconds(lambda: run_compiled(nxt, u0, labels), args.repeats)
        same = same and bool((run_compiled(nxt, u0, labels) == run_compiled(compiled, u0, labels)).all())
    fused = FusedStep(compiled)
    t_fused = best_seconds(lambda: run_compiled(fused, u0, labels), args.repeats)
    t_reference = best_seconds(lambda: run_reference(stepper, ref_u0, props), args.repeats)
    t_stream = best_seconds(lambda: run_reference_from_tensor(stepper, ref_u0, labels, rm.propositions), args.repeats)
    n = args.steps * batch
    return {
        "machine": name,
        "mode": compiled.mode,
        "batch": batch,
        "transitions": n,
        "compiled_per_s": n / t_compiled,
        "reference_per_s": n / t_reference,
        "ratio": t_reference / t_compiled,
        "fused_per_s": n / t_fused,
        "ratio_fused_stream": t_stream / t_fused,
        "ratio_fused": t_reference / t_fused,
        "reference_stream_per_s": n / t_stream,
        "ratio_stream": t_stream / t_compiled,
        "gather_per_s": n / t_gather,
        "speedup_vs_gather": t_gather / t_compiled,
        "next_state_per_s": n / t_next,
        "next_state_vs_gather": t_gather / t_next,
        "traces_equal": equal and same,
    }


def markdown_table(rows: list[dict[str, object]]) -> str:
    """The results as a markdown table."""
    lines = [
        "| machine | batch | compiled (transitions/s) | previous gather step | compiled / previous | next_state "
        "| next_state / previous | + torch.compile | reference, pre-built sets | ratio (compiled / + torch.compile) "
        "| reference, tensor stream | ratio (compiled / + torch.compile) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['machine']} | {r['batch']} | {r['compiled_per_s']:.3g} | {r['gather_per_s']:.3g} "
            f"| {r['speedup_vs_gather']:.2f}x | {r['next_state_per_s']:.3g} | {r['next_state_vs_gather']:.2f}x "
            f"| {r['fused_per_s']:.3g} | {r['reference_per_s']:.3g} "
            f"| {r['ratio']:.3g}x / {r['ratio_fused']:.3g}x | {r['reference_stream_per_s']:.3g} "
            f"| {r['ratio_stream']:.3g}x / {r['ratio_fused_stream']:.3g}x |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {platform.python_implementation()} {platform.python_version()}, "
        f"torch threads: {torch.get_num_threads()}, steps: {args.steps}, repeats: {args.repeats} (best kept), "
        f"p_true: {args.p_true}, seed: {args.seed}"
    )
    rows = []
    for name, path in MACHINES.items():
        rm = load_machine(path)
        for batch in args.batch_sizes:
            row = measure(name, rm, batch, args)
            rows.append(row)
            print(
                f"{name:16s} batch {batch:5d}: compiled {row['compiled_per_s']:.3g}/s, "
                f"reference {row['reference_per_s']:.3g}/s, ratio {row['ratio']:.3g}x, "
                f"tensor-stream reference ratio {row['ratio_stream']:.3g}x, "
                f"traces equal: {row['traces_equal']}"
            )
    print(f"\ntraces equal: {all(r['traces_equal'] for r in rows)}\n")
    print(markdown_table(rows))
    if args.json is not None:
        config = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        config["torch_threads"] = torch.get_num_threads()
        args.json.write_text(json.dumps({"config": config, "results": rows}, indent=2) + "\n", encoding="utf-8")
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
