"""A logged scalar of several runs against frames, from the CSV logger's files (``logger.backend=csv``).

The recipes' CSV logger writes one ``<run dir>/<exp name>/scalars/<name>.csv`` per metric, rows
``frames,value``. This draws one scalar (``train/success_rate`` by default: the share of the
training episodes of each batch that reached the accepting state, actions sampled from the policy)
for each run given, smoothed over a window of logged points, into one PNG, and prints per run the
mean over the last quarter of its points.

Run::

    python recipes/plot_scalars.py outputs/MiniworldSign-*-s0 --scalar train/success_rate -o sign.png
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from plot_results import pyplot, save_figure


def scalar_file(run_dir: Path, name: str) -> Path:
    """The CSV file of scalar ``name`` (e.g. ``"train/success_rate"``) of the run in ``run_dir``.

    Raises:
        FileNotFoundError: naming the run and the scalar, when the run did not log it.
    """
    path = run_dir / run_dir.name / "scalars" / f"{name}.csv"
    if not path.is_file():
        raise FileNotFoundError(
            f"run {str(run_dir)!r} has no scalar {name!r} (looked for {str(path)!r}; logger.backend=csv writes it)"
        )
    return path


def read_scalar(path: Path) -> tuple[list[int], list[float]]:
    """The ``frames`` and ``values`` of one scalar file, in frame order, the last value logged at each frame count.

    A run resumed from a checkpoint logs again the frames after it (the continuation that was
    stopped before its next checkpoint logged them first): the resumed run's values are kept.

    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "success_rate.csv"
    >>> _ = path.write_text("25,0.1\\n50,0.2\\n40,0.3\\n50,0.4\\n")
    >>> read_scalar(path)
    ([25, 40, 50], [0.1, 0.3, 0.4])
    """
    last: dict[int, float] = {}
    with path.open(encoding="utf-8") as f:
        for row in csv.reader(f):
            last[int(float(row[0]))] = float(row[1])
    frames = sorted(last)
    return frames, [last[f] for f in frames]


def smooth(values: list[float], window: int) -> list[float]:
    """Trailing mean over ``window`` points (fewer at the start).

    >>> smooth([0.0, 1.0, 2.0, 3.0], 2)
    [0.0, 0.5, 1.5, 2.5]
    """
    return [sum(values[max(0, i - window + 1) : i + 1]) / (i + 1 - max(0, i - window + 1)) for i in range(len(values))]


def last_quarter_mean(values: list[float]) -> float:
    """Mean of the last quarter of ``values`` (at least one point).

    >>> last_quarter_mean([0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    1.0
    """
    tail = values[-max(1, len(values) // 4) :]
    return sum(tail) / len(tail)


def plot_scalar(run_dirs: list[Path], name: str, out: Path, window: int = 10) -> dict[str, float]:
    """Draws scalar ``name`` of every run into ``out``; returns each run's last-quarter mean by run name."""
    fig, ax = pyplot().subplots(figsize=(7, 4))
    summary = {}
    for run_dir in run_dirs:
        frames, values = read_scalar(scalar_file(run_dir, name))
        ax.plot(frames, smooth(values, window), label=run_dir.name)
        summary[run_dir.name] = last_quarter_mean(values)
    ax.set_xlabel("frames")
    ax.set_ylabel(f"{name} (mean of {window} logged points)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    save_figure(fig, out, dpi=120)
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders (<logger.dir>/<exp name>)")
    parser.add_argument("--scalar", default="train/success_rate")
    parser.add_argument("--window", type=int, default=10, help="logged points per smoothing window")
    parser.add_argument("-o", "--out", type=Path, default=Path("scalars.png"))
    args = parser.parse_args()
    summary = plot_scalar(args.runs, args.scalar, args.out, args.window)
    for run, value in summary.items():
        print(f"{run}: {args.scalar} last-quarter mean {value:.3f}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
