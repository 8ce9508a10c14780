"""Markdown table of runs in ``docs/results/results.json``: frames to first reach a success level, and after.

One line per (task, variant, seed): the last frame count, the first evaluation at ≥ 0.5 and ≥ 0.8
success, the lowest success after the first ≥ 0.8, the share of later evaluations ≥ 0.5, the
final success and return, and the best success with the first evaluation that reached it — the
figures the tables of ``docs/results/README.md`` quote.

Run::

    python recipes/summarize_results.py --task NChain-9
    python recipes/summarize_results.py --task SparseHalfCheetah --variant ppo-nrt-reward ppo
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

from plot_results import read_rows
from success_levels import SUCCESS, first_at, success_rates

DEFAULT = Path(__file__).resolve().parent.parent / "docs" / "results" / "results.json"
HEADER = (
    f"| variant | seed | frames | first ≥ 0.5 | first ≥ {SUCCESS} | lowest after first ≥ {SUCCESS} "
    "| later evaluations ≥ 0.5 "
    "| final success | final return | best (first at) |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
)


def best(rows: list[dict]) -> str:
    """The best success and the frames of the first evaluation that reached it (only the level when 0)."""
    rates = success_rates(rows)
    top = max(rates)
    return f"{top:.1f} ({rows[first_at(rates, top)]['frames']:,})" if top > 0 else f"{top:.1f}"


def line(variant: str, seed: int, rows: list[dict]) -> str:
    """The table line of one run (rows sorted by frames)."""
    rates = success_rates(rows)
    half, high = first_at(rates, 0.5), first_at(rates, SUCCESS)
    later = rates[half + 1 :] if half is not None else []
    share = f"{sum(rate >= 0.5 for rate in later) / len(later):.2f}" if later else "—"
    lowest = f"{min(rates[high:]):.1f}" if high is not None else "—"
    cells = [
        variant,
        str(seed),
        f"{rows[-1]['frames']:,}",
        f"{rows[half]['frames']:,}" if half is not None else "never",
        f"{rows[high]['frames']:,}" if high is not None else "never",
        lowest,
        share,
        f"{rows[-1]['eval_success_rate']:.1f}",
        f"{rows[-1]['eval_return']:.3g}",
        best(rows),
    ]
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", type=Path, default=DEFAULT)
    parser.add_argument("--task", required=True)
    parser.add_argument("--variant", nargs="*", default=None, help="only these variants (default: all of the task)")
    args = parser.parse_args()
    runs: dict[tuple[str, int], list[dict]] = defaultdict(list)
    for r in read_rows([args.results]):
        if r["task"] == args.task and (args.variant is None or r["variant"] in args.variant):
            runs[(r["variant"], r["seed"])].append(r)
    if not runs:
        raise SystemExit(f"no rows for task {args.task!r} (variants {args.variant!r}) in {args.results}")
    print(HEADER)
    for (variant, seed), rows in sorted(runs.items()):
        print(line(variant, seed, sorted(rows, key=lambda r: r["frames"])))


if __name__ == "__main__":
    main()
