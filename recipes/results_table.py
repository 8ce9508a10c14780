"""The headline results table, generated from ``docs/results/results.json``.

One line per (task, variant) of the shipped defaults (the variants of
``plot_results.HEADLINE_VARIANTS``, rows without a ``/tag``): the seeds, the frames of the longest
run, the frames at which each seed first reached ≥ 0.8 deterministic success ("never" when it did
not), how many seeds held it (no later evaluation below 0.6 and a final ≥ 0.8; the levels of
``success_levels.py``) and the mean final success. ``--write`` puts the full table into
``docs/results/README.md`` and the main-job rows (sparse MuJoCo tasks) into ``README.md``, between
the ``<!-- results-table -->`` markers; a test checks that both match the JSON.

Run::

    python recipes/results_table.py            # print the table
    python recipes/results_table.py --write    # rewrite the two blocks
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

from plot_results import HEADLINE_VARIANTS, read_rows
from success_levels import SUCCESS, first_at, held, success_rates

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results" / "results.json"
START, END = "<!-- results-table:start -->", "<!-- results-table:end -->"
TASK_ORDER = ("SparseAnt", "SparseHalfCheetah", "SparseHopper", "NChain-9", "MiniworldSign", "MiniworldSignWithTrap")
MAIN_JOB_TASKS = ("SparseAnt", "SparseHalfCheetah", "SparseHopper")


def runs_of(rows: list[dict]) -> dict[tuple[str, str], dict[int, list[dict]]]:
    """``(task, variant) -> seed -> rows sorted by frames`` for the headline variants."""
    wanted = {v for variants in HEADLINE_VARIANTS.values() for v in variants}
    runs: dict[tuple[str, str], dict[int, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if r["variant"] in wanted:
            runs[(r["task"], r["variant"])][r["seed"]].append(r)
    for seeds in runs.values():
        for seed_rows in seeds.values():
            seed_rows.sort(key=lambda r: r["frames"])
    return runs


def first_success(rows: list[dict]) -> int | None:
    """Frames of the first evaluation at ≥ ``success_levels.SUCCESS`` (rows sorted by frames)."""
    first = first_at(success_rates(rows))
    return None if first is None else rows[first]["frames"]


def table(rows: list[dict], tasks: tuple[str, ...] = TASK_ORDER) -> str:
    """The markdown table of the headline variants of ``tasks`` (in that order)."""
    order = [v for variants in HEADLINE_VARIANTS.values() for v in variants]
    runs = runs_of(rows)
    lines = [
        f"| task | variant | seeds | frames | first ≥ {SUCCESS}, per seed | seeds holding ≥ {SUCCESS} "
        "| mean final success |",
        "|---|---|---:|---:|---|---:|---:|",
    ]
    for task in tasks:
        for variant in sorted((v for t, v in runs if t == task), key=order.index):
            seeds = runs[(task, variant)]
            firsts = [first_success(seeds[s]) for s in sorted(seeds)]
            cells = [
                task,
                variant,
                ", ".join(str(s) for s in sorted(seeds)),
                f"{max(r[-1]['frames'] for r in seeds.values()):,}",
                " / ".join("never" if f is None else f"{f:,}" for f in firsts),
                f"{sum(held(success_rates(r)) for r in seeds.values())} of {len(seeds)}",
                f"{sum(r[-1]['eval_success_rate'] for r in seeds.values()) / len(seeds):.2f}",
            ]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def replace_block(text: str, block: str, path: Path) -> str:
    """``text`` with the part between the markers replaced by ``block``.

    Raises:
        SystemExit: naming ``path`` when the markers are missing.
    """
    if START not in text or END not in text:
        raise SystemExit(f"{path}: no {START} ... {END} block to write the table into")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{START}\n{block}\n{END}{tail}"


def blocks(rows: list[dict]) -> dict[Path, str]:
    """The table each file holds: the full one in the results page, the main-job rows in the README."""
    return {ROOT / "docs" / "results" / "README.md": table(rows), ROOT / "README.md": table(rows, MAIN_JOB_TASKS)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", type=Path, default=RESULTS)
    parser.add_argument(
        "--write", action="store_true", help="rewrite the blocks in docs/results/README.md and README.md"
    )
    args = parser.parse_args()
    rows = read_rows([args.results])
    if not args.write:
        print(table(rows))
        return
    for path, block in blocks(rows).items():
        path.write_text(replace_block(path.read_text(encoding="utf-8"), block, path), encoding="utf-8")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
