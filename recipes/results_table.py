"""The headline results table, generated from ``docs/results/results.json``.

One line per (task, variant) of the shipped defaults (the variants of
``plot_results.HEADLINE_VARIANTS``, rows without a ``/tag``): the seeds, the frames of the longest
run, the frames at which each seed first reached ≥ 0.8 deterministic success ("never" when it did
not), how many seeds held it (no later evaluation below 0.6 and a final ≥ 0.8; the levels of
``success_levels.py``) and the mean final success. ``--write`` puts the full table into
``docs/results/README.md`` and the main-job rows (sparse MuJoCo tasks) into ``README.md``, between
the ``<!-- results-table -->`` markers; a test checks that both match the JSON. The SAC study's
table (:func:`study_table`: every SAC setting run on sparse Hopper and Ant, tagged or not, one line
each) goes into ``docs/shaping_study.md`` between the ``<!-- sac-study -->`` markers.

Run::

    python recipes/results_table.py            # print the table
    python recipes/results_table.py --study    # print the SAC study's table
    python recipes/results_table.py --write    # rewrite the three blocks
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

from plot_results import HEADLINE_VARIANTS, read_rows
from success_levels import SUCCESS, at_level_from_first, first_at, held, success_rates

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results" / "results.json"
START, END = "<!-- results-table:start -->", "<!-- results-table:end -->"
STUDY_START, STUDY_END = "<!-- sac-study:start -->", "<!-- sac-study:end -->"
STUDY_TASKS = ("SparseHopper", "SparseAnt")
TASK_ORDER = ("SparseAnt", "SparseHalfCheetah", "SparseHopper", "NChain-9", "MiniworldSign", "MiniworldSignWithTrap")
MAIN_JOB_TASKS = ("SparseAnt", "SparseHalfCheetah", "SparseHopper")


#: the headline variants in legend order (the order the tables list them in)
HEADLINE_ORDER = [v for variants in HEADLINE_VARIANTS.values() for v in variants]


def runs_of(
    rows: list[dict], keep: Callable[[dict], bool] = lambda r: r["variant"] in HEADLINE_ORDER
) -> dict[tuple[str, str], dict[int, list[dict]]]:
    """``(task, variant) -> seed -> rows sorted by frames`` for the rows ``keep`` accepts (default: the
    headline variants)."""
    runs: dict[tuple[str, str], dict[int, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if keep(r):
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
    order = HEADLINE_ORDER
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


def per_seed(values: list[str]) -> str:
    """One cell of per-seed values, in seed order."""
    return " / ".join(values)


def study_table(
    rows: list[dict], tasks: tuple[str, ...] = STUDY_TASKS, prefix: str = "sac", budget: int = 300_000
) -> str:
    """One line per setting of the study: every variant starting with ``prefix`` on ``tasks``, tags included.

    The untagged variants (the shipped defaults) come first, in the headline order, then the tagged
    settings by name. Per seed: the frames of its last evaluation (a run stopped early shows fewer),
    its first evaluation at ≥ ``SUCCESS``, how many of the evaluations from that one on are at ≥ ``SUCCESS``
    ("k of n"; "-" when none is), its best and its final success; "holding" counts, of the seeds run to
    ``budget`` frames, those that held ≥ ``SUCCESS`` (a seed stopped earlier is not read).

    >>> rows = [{"task": "SparseHopper", "variant": v, "seed": s, "frames": f, "eval_success_rate": x}
    ...         for v, s, f, x in [("sac-nrt-reward/lr", 0, 25, 0.9), ("sac-nrt-reward/lr", 0, 50, 1.0),
    ...                            ("sac", 0, 25, 0.0), ("sac", 1, 25, 0.2), ("ppo", 0, 25, 1.0)]]
    >>> print(study_table(rows, tasks=("SparseHopper",), budget=50))  # doctest: +NORMALIZE_WHITESPACE
    | task | setting | seeds | frames | first ≥ 0.8 | ≥ 0.8 from there | best | final | held, of those run to 50 |
    |---|---|---:|---|---|---|---|---|---:|
    | SparseHopper | sac | 0, 1 | 25 / 25 | never / never | - / - | 0.0 / 0.2 | 0.0 / 0.2 | 0 of 0 |
    | SparseHopper | sac-nrt-reward/lr | 0 | 50 | 25 | 2 of 2 | 1.0 | 1.0 | 1 of 1 |
    """
    order = HEADLINE_ORDER
    runs = runs_of(rows, lambda r: r["task"] in tasks and r["variant"].split("/")[0].startswith(prefix))
    lines = [
        f"| task | setting | seeds | frames | first ≥ {SUCCESS} | ≥ {SUCCESS} from there | best | final "
        f"| held, of those run to {budget:,} |",
        "|---|---|---:|---|---|---|---|---|---:|",
    ]
    for task in tasks:
        variants = sorted(
            (v for t, v in runs if t == task), key=lambda v: (v not in order, order.index(v) if v in order else 0, v)
        )
        for variant in variants:
            seeds = dict(sorted(runs[(task, variant)].items()))
            firsts = [first_success(rs) for rs in seeds.values()]
            stays = [at_level_from_first(success_rates(rs)) for rs in seeds.values()]
            full = [rs for rs in seeds.values() if rs[-1]["frames"] >= budget]
            cells = [
                task,
                variant,
                ", ".join(str(s) for s in seeds),
                per_seed([f"{rs[-1]['frames']:,}" for rs in seeds.values()]),
                per_seed(["never" if f is None else f"{f:,}" for f in firsts]),
                per_seed(["-" if k is None else f"{k[0]} of {k[1]}" for k in stays]),
                per_seed([f"{max(success_rates(rs)):.1f}" for rs in seeds.values()]),
                per_seed([f"{rs[-1]['eval_success_rate']:.1f}" for rs in seeds.values()]),
                f"{sum(held(success_rates(rs)) for rs in full)} of {len(full)}",
            ]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def replace_block(text: str, block: str, path: Path, markers: tuple[str, str] = (START, END)) -> str:
    """``text`` with the part between the ``markers`` (start, end) replaced by ``block``.

    Raises:
        SystemExit: naming ``path`` when the markers are missing, or ``path`` and the lines of a marker that
            appears more than once (which block is meant is then unclear, and a stray one would stay).
    """
    start, end = markers
    if start not in text or end not in text:
        raise SystemExit(f"{path}: no {start} ... {end} block to write the table into")
    for marker in markers:
        lines = [n for n, line in enumerate(text.splitlines(), 1) if marker in line]
        if len(lines) > 1:
            raise SystemExit(f"{path}: {marker} appears more than once, on lines {', '.join(map(str, lines))}")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{start}\n{block}\n{end}{tail}"


def blocks(rows: list[dict], root: Path = ROOT) -> dict[Path, tuple[str, tuple[str, str]]]:
    """The table each file under ``root`` holds, with its markers: the full one in the results page, the
    main-job rows in the README, the SAC study's in the shaping study."""
    return {
        root / "docs" / "results" / "README.md": (table(rows), (START, END)),
        root / "README.md": (table(rows, MAIN_JOB_TASKS), (START, END)),
        root / "docs" / "shaping_study.md": (study_table(rows), (STUDY_START, STUDY_END)),
    }


def write_blocks(rows: list[dict], root: Path = ROOT) -> list[Path]:
    """Rewrite every table of :func:`blocks` in its file under ``root``; returns the files written.

    Raises:
        SystemExit: naming the file whose markers are missing (no file is written then).
    """
    texts = {
        path: replace_block(path.read_text(encoding="utf-8"), block, path, markers)
        for path, (block, markers) in blocks(rows, root).items()
    }
    for path, text in texts.items():
        path.write_text(text, encoding="utf-8")
    return list(texts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", type=Path, default=RESULTS)
    parser.add_argument("--study", action="store_true", help="print the SAC study's table")
    parser.add_argument(
        "--write",
        action="store_true",
        help="rewrite the blocks in docs/results/README.md, README.md and docs/shaping_study.md",
    )
    args = parser.parse_args()
    rows = read_rows([args.results])
    if not args.write:
        print(study_table(rows) if args.study else table(rows))
        return
    for path in write_blocks(rows):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
