"""Merge run results into ``docs/results/results.json`` and redraw the learning curves.

Each recipe run writes ``<logger.dir>/<exp_name>/results.jsonl`` (one row per evaluation). This
script gathers the given files, replaces the rows of the same (task, variant, seed) already in the
JSON list, and writes the list sorted, then draws ``docs/results/curves.png`` (every row) and the
headline figures ``docs/results/headline_<task>.png`` (the shipped defaults only), and rewrites the
results tables (``recipes/results_table.py``).

Run::

    python recipes/collect_results.py outputs/*/results.jsonl
    python recipes/collect_results.py --as ppo-nrt-reward outputs/study/<run>/results.jsonl  # relabel the rows
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from plot_results import plot_headlines, plot_runs, read_rows
from results_table import write_blocks

DOCS = Path(__file__).resolve().parent.parent / "docs" / "results"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=DOCS / "results.json")
    parser.add_argument("--as", dest="variant", default=None, help="the variant name to give these files' rows")
    args = parser.parse_args()
    new = read_rows(args.files)
    if args.variant is not None:
        new = [{**r, "variant": args.variant} for r in new]
    runs = {(r["task"], r["variant"], r["seed"]) for r in new}
    old = read_rows([args.out]) if args.out.exists() else []
    rows = [r for r in old if (r["task"], r["variant"], r["seed"]) not in runs] + new
    rows.sort(key=lambda r: (r["task"], r["variant"], r["seed"], r["frames"]))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    curves = plot_runs([args.out], args.out.parent / "curves.png")
    headlines = plot_headlines(rows, args.out.parent)
    if args.out.resolve() == DOCS.resolve() / "results.json":  # the committed results: their tables too
        write_blocks(rows)
    print(f"{len(rows)} rows in {args.out}; curves: {curves}")  # every file is written before anything is printed
    print("headline figures:", *headlines)


if __name__ == "__main__":
    main()
