"""Markdown table of every evaluation of runs, from the CSV logger's eval scalars (``logger.backend=csv``).

One row per metric, the evaluations across (in frame order, `` / ``-separated): deterministic
success (the first ≥ 0.8, ``success_levels.SUCCESS``, in bold), sampled-action success,
evaluation return, mean final RM state, the share of deterministic episodes the env ended
without success (``eval/termination_rate``: for the MuJoCo robots, a fall) and their mean length
(``eval/steps``, logged since the recipes' evaluations count it), and with the SAC recipe's
``eval.actor_ema`` the actor's own deterministic success beside its average's — the per-evaluation
tables of ``docs/results/README.md``. A metric the run did not log is left out; a row whose
evaluations are all equal reads ``0.0 at all 12``.
With several runs, a leading column names each: its seed (the run folder's ``-s<seed>`` suffix)
when the folders differ only in it, else the folder's name.
``docs/results/results.json`` keeps only success and return per evaluation; the other metrics are
in the run folders.

A run resumed from a checkpoint logs again the frames after it; the table takes the last value
logged at each frame count (the resumed run's; ``plot_scalars.read_scalar``).

Run::

    python recipes/evaluation_table.py outputs/v3/SparseHopper-sac-s0 --states 5
    python recipes/evaluation_table.py outputs/v3/SparseAnt-sac-nrt-crm-256-rows-s{0,1} --states 9 --to 150000
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from plot_scalars import read_scalar, scalar_file
from success_levels import SUCCESS, first_at

METRICS = (  # (row label, scalar, kind)
    ("deterministic success", "eval/success_rate", "rate"),
    ("sampled-action success", "eval/sampled_success_rate", "rate"),
    ("evaluation return", "eval/return", "return"),
    ("mean final RM state", "eval/final_rm_state", "rate"),
    ("deterministic episodes ended by a fall", "eval/termination_rate", "rate"),
    ("mean deterministic episode steps", "eval/steps", "steps"),
    ("deterministic success, the actor itself (eval.actor_ema)", "eval/actor_success_rate", "rate"),
)


def cell(value: float, kind: str) -> str:
    """One evaluation as the docs write it: rates to one decimal, returns with thousands separators, steps whole.

    >>> [cell(v, "return") for v in (-1411.3, -47.9, 999.84, -0.04)]
    ['−1,411', '−48', '1,000', '0.0']
    >>> cell(0.25, "rate"), cell(212.6, "steps")
    ('0.2', '213')
    """
    whole = kind == "steps" or (kind == "return" and abs(value) >= 10)
    text = f"{value:,.0f}" if whole else f"{value:.1f}"
    return "0.0" if text == "-0.0" else text.replace("-", "−")


def evaluations(values: dict[int, float], kind: str, *, bold_from: float | None = None) -> str:
    """The ``" / "``-joined cells of one metric; ``bold_from``: the first value ≥ it in bold.

    >>> evaluations({1: 0.0, 2: 0.9, 3: 1.0}, "rate", bold_from=0.8)
    '0.0 / **0.9** / 1.0'
    >>> evaluations({1: 0.0, 2: 0.0}, "rate")
    '0.0 at all 2'
    """
    cells = [cell(v, kind) for v in values.values()]
    if len(cells) > 1 and len(set(cells)) == 1:
        return f"{cells[0]} at all {len(cells)}"
    first = None if bold_from is None else first_at(list(values.values()), bold_from)
    return " / ".join(f"**{c}**" if i == first else c for i, c in enumerate(cells))


def run_seed(run_dir: Path) -> str:
    """The seed in the run folder's name (``...-s<seed>``, as the recipes name them).

    Raises:
        ValueError: naming the folder, when its name does not end in ``-s<seed>``.
    """
    match = re.search(r"-s(\d+)$", run_dir.name)
    if match is None:
        raise ValueError(f"run folder {run_dir.name!r} does not end in -s<seed> (the recipes' run folder names)")
    return match.group(1)


def run_labels(run_dirs: list[Path]) -> tuple[str, list[str]]:
    """The leading column's header and cells: the seeds when the folders differ only in them, else the names.

    >>> run_labels([Path("out/SparseAnt-sac-s0"), Path("out/SparseAnt-sac-s1")])
    ('seed', ['0', '1'])
    >>> run_labels([Path("out/SparseAnt-sac-s0"), Path("out/SparseAnt-sac-nrt-reward-s0")])
    ('run', ['SparseAnt-sac-s0', 'SparseAnt-sac-nrt-reward-s0'])

    Raises:
        ValueError: naming the folder, when a name does not end in ``-s<seed>``.
    """
    seeds = [run_seed(run) for run in run_dirs]
    stems = {run.name[: -len(seed) - 2] for run, seed in zip(run_dirs, seeds, strict=True)}
    return ("seed", seeds) if len(stems) == 1 and len(set(seeds)) == len(seeds) else ("run", [r.name for r in run_dirs])


def run_table(run_dir: Path, *, states: int | None, low: int, high: int) -> list[tuple[str, str]]:
    """``(label, evaluations)`` of each metric the run logged, for the evaluations in ``[low, high]`` frames.

    Raises:
        FileNotFoundError: naming the run, when it logged no ``eval/success_rate``.
        ValueError: naming the run and the range, when no evaluation falls in it.
    """
    rows = []
    for label, name, kind in METRICS:
        try:
            path = scalar_file(run_dir, name)
        except FileNotFoundError:
            if name == "eval/success_rate":
                raise
            continue
        values = {f: v for f, v in zip(*read_scalar(path), strict=True) if low <= f <= high}
        if not values:
            raise ValueError(f"run {str(run_dir)!r} has no evaluation between {low:,} and {high:,} frames")
        if name == "eval/final_rm_state" and states is not None:
            label = f"{label} (of {states})"
        rows.append((label, evaluations(values, kind, bold_from=SUCCESS if name == "eval/success_rate" else None)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders (<logger.dir>/<exp name>)")
    parser.add_argument("--states", type=int, default=None, help="the target machine's state count, for the label")
    parser.add_argument("--from", dest="low", type=int, default=0, help="first frames to include")
    parser.add_argument("--to", dest="high", type=int, default=10**12, help="last frames to include")
    args = parser.parse_args()
    try:
        tables = [run_table(run, states=args.states, low=args.low, high=args.high) for run in args.runs]
        header, names = run_labels(args.runs) if len(args.runs) > 1 else ("", [])
    except (FileNotFoundError, ValueError) as error:
        raise SystemExit(str(error)) from None
    if names:
        align = "---:" if header == "seed" else "---"
        print(f"| {header} | | evaluations |\n|{align}|---|---|")
        for name, rows in zip(names, tables, strict=True):
            for label, text in rows:
                print(f"| {name} | {label} | {text} |")
    else:
        print("| | evaluations |\n|---|---|")
        for label, text in tables[0]:
            print(f"| {label} | {text} |")


if __name__ == "__main__":
    main()
