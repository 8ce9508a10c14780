"""Learning curves from results files: evaluation success rate and return against frames.

Reads JSON-lines files written by the recipes (``results.jsonl``, one row per evaluation with keys
``task``, ``variant``, ``seed``, ``frames``, ``eval_success_rate``, ``eval_return``) or a JSON list
such as ``docs/results/results.json``; draws one panel pair per task, one line per variant (mean
over seeds, shaded min–max).

Run::

    python recipes/plot_results.py outputs/*/results.jsonl -o docs/results/curves.png
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def read_rows(paths: Iterable[Path]) -> list[dict]:
    """All rows of the given files (JSON lines or one JSON list)."""
    rows: list[dict] = []
    for path in paths:
        text = Path(path).read_text(encoding="utf-8").strip()
        if not text:
            continue
        if text.startswith("["):
            rows.extend(json.loads(text))
        else:
            rows.extend(json.loads(line) for line in text.splitlines() if line.strip())
    return rows


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the Agg backend (files only, no display needed), imported on first use."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_runs(paths: Iterable[Path], out: Path, *, title: str | None = None) -> Path:
    """Draws the curves of ``paths`` into ``out`` (PNG)."""
    plt = pyplot()
    rows = read_rows(paths)
    tasks = sorted({r["task"] for r in rows})
    fig, axes = plt.subplots(max(len(tasks), 1), 2, figsize=(15, 3.6 * max(len(tasks), 1)), squeeze=False)
    for (ax_s, ax_r), task in zip(axes, tasks):
        by_variant: dict[str, dict[int, dict[int, dict]]] = defaultdict(lambda: defaultdict(dict))
        for r in rows:
            if r["task"] == task:
                by_variant[r["variant"]][r["seed"]][r["frames"]] = r
        for variant, seeds in sorted(by_variant.items()):
            for ax, key in ((ax_s, "eval_success_rate"), (ax_r, "eval_return")):
                frames = sorted({f for runs in seeds.values() for f in runs})
                values = [[runs[f][key] for runs in seeds.values() if f in runs] for f in frames]
                mean = [sum(v) / len(v) for v in values]
                ax.plot(frames, mean, label=f"{variant} ({len(seeds)} seed{'s' * (len(seeds) > 1)})")
                ax.fill_between(frames, [min(v) for v in values], [max(v) for v in values], alpha=0.2)
        ax_s.set(title=f"{task}: evaluation success rate", xlabel="frames", ylim=(-0.05, 1.05))
        ax_r.set(title=f"{task}: evaluation return", xlabel="frames")
        ax_r.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))  # beside the curves, not over them
    if title:
        fig.suptitle(title)
    return save_figure(fig, out, dpi=110)


def save_figure(fig: Figure, out: Path, dpi: int) -> Path:
    """Lays out ``fig``, writes it to ``out`` (PNG; parent folders made) and closes it."""
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    pyplot().close(fig)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="+", type=Path)
    parser.add_argument("-o", "--out", type=Path, default=Path("curves.png"))
    args = parser.parse_args()
    print(plot_runs(args.files, args.out))


if __name__ == "__main__":
    main()
