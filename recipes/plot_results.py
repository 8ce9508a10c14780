"""Learning curves from results files: evaluation success rate and return against frames.

Reads JSON-lines files written by the recipes (``results.jsonl``, one row per evaluation with keys
``task``, ``variant``, ``seed``, ``frames``, ``eval_success_rate``, ``eval_return``) or a JSON list
such as ``docs/results/results.json``; draws one panel pair per task, one line per variant (mean
over seeds, shaded min–max; a distinct colour and line style per variant of a panel).

With ``--headline FOLDER`` it draws instead one headline figure per task,
``FOLDER/headline_<task>.png``: only the shipped defaults of the paper's variants
(:data:`HEADLINE_VARIANTS`, rows without a ``/tag``), one panel per algorithm family (PPO, SAC,
DQN), the mean success over seeds with a band of one standard error, the number of seeds in the
legend and one fixed colour per variant (:data:`COLOURS`) in every figure.

Run::

    python recipes/plot_results.py outputs/*/results.jsonl -o docs/results/curves.png
    python recipes/plot_results.py docs/results/results.json --headline docs/results
    python recipes/plot_results.py --all       # every committed figure from docs/results/results.json:
                                               # curves.png, the headline figures, the study's (plot_study.py)
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from variants import FAMILIES

if TYPE_CHECKING:
    from matplotlib.figure import Figure


#: the paper's variants, by algorithm family, in legend order (shipped defaults: rows without a tag)
HEADLINE_VARIANTS: dict[str, tuple[str, ...]] = FAMILIES

#: one colour per variant, the same in every figure: baselines grey/blue, translated rewards orange/red
COLOURS: dict[str, str] = {
    "ppo": "#7f7f7f", "sac": "#7f7f7f", "dqn": "#7f7f7f",
    "ppo-rm": "#1f77b4", "sac-crm": "#1f77b4", "dqn-crm": "#1f77b4",
    "ppo-nrt-reward": "#d62728", "sac-nrt-reward": "#d62728", "dqn-nrt-reward": "#d62728",
    "ppo-nrt-rm-reward": "#ff7f0e", "sac-nrt-crm": "#ff7f0e", "dqn-nrt-crm": "#ff7f0e",
}  # fmt: skip


#: line styles of :func:`plot_runs`, one per run of twenty colours, so a panel's variants stay distinct past twenty
LINE_STYLES: tuple[str, ...] = ("-", "--", ":", "-.")


def line_style(index: int) -> dict[str, str]:
    """Colour and line style of the ``index``-th variant of a :func:`plot_runs` panel, distinct for 80 variants.

    The colours are matplotlib's ``tab20``: its ten dark shades first (the default cycle's), then
    its ten light ones, each twenty with the next of :data:`LINE_STYLES`.

    Example:
        >>> line_style(0), line_style(10)
        ({'color': '#1f77b4', 'linestyle': '-'}, {'color': '#aec7e8', 'linestyle': '-'})
        >>> line_style(20)
        {'color': '#1f77b4', 'linestyle': '--'}
    """
    from matplotlib import colormaps, colors

    shade = (index % 10) * 2 + index // 10 % 2  # tab20 pairs a dark shade (even) with its light one (odd)
    style = LINE_STYLES[index // 20 % len(LINE_STYLES)]
    return {"color": colors.to_hex(colormaps["tab20"](shade)), "linestyle": style}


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
    for (ax_s, ax_r), task in zip(axes, tasks, strict=False):
        by_variant: dict[str, dict[int, dict[int, dict]]] = defaultdict(lambda: defaultdict(dict))
        for r in rows:
            if r["task"] == task:
                by_variant[r["variant"]][r["seed"]][r["frames"]] = r
        for index, (variant, seeds) in enumerate(sorted(by_variant.items())):
            style = line_style(index)
            for ax, key in ((ax_s, "eval_success_rate"), (ax_r, "eval_return")):
                frames = sorted({f for runs in seeds.values() for f in runs})
                values = [[runs[f][key] for runs in seeds.values() if f in runs] for f in frames]
                mean = [sum(v) / len(v) for v in values]
                ax.plot(frames, mean, label=f"{variant} ({len(seeds)} seed{'s' * (len(seeds) > 1)})", **style)
                low, high = [min(v) for v in values], [max(v) for v in values]
                ax.fill_between(frames, low, high, color=style["color"], alpha=0.2)
        ax_s.set(title=f"{task}: evaluation success rate", xlabel="frames", ylim=(-0.05, 1.05))
        ax_r.set(title=f"{task}: evaluation return", xlabel="frames")
        ax_r.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))  # beside the curves, not over them
    if title:
        fig.suptitle(title)
    return save_figure(fig, out, dpi=110)


def seed_curves(rows: list[dict], task: str, variant: str) -> dict[int, dict[int, float]]:
    """``seed -> frames -> success rate`` of one task and variant."""
    curves: dict[int, dict[int, float]] = defaultdict(dict)
    for r in rows:
        if r["task"] == task and r["variant"] == variant:
            curves[r["seed"]][r["frames"]] = r["eval_success_rate"]
    return dict(curves)


def mean_and_error(curves: dict[int, dict[int, float]]) -> tuple[list[int], list[float], list[float]]:
    """Frames, the mean success over the seeds evaluated there, and its standard error (0 for one seed)."""
    frames = sorted({f for runs in curves.values() for f in runs})
    means, errors = [], []
    for f in frames:
        values = [runs[f] for runs in curves.values() if f in runs]
        mean = sum(values) / len(values)
        var = sum((v - mean) ** 2 for v in values) / (len(values) - 1) if len(values) > 1 else 0.0
        means.append(mean)
        errors.append((var / len(values)) ** 0.5)
    return frames, means, errors


def draw_success(ax: Any, curves: dict[int, dict[int, float]], label: str, colour: str | None = None) -> None:
    """One success curve on ``ax``: the mean over seeds, a band of ± one standard error, the seeds in the label."""
    frames, mean, error = mean_and_error(curves)
    (line,) = ax.plot(frames, mean, color=colour, lw=2, label=f"{label} ({len(curves)} seed{'s' * (len(curves) > 1)})")
    low = [m - e for m, e in zip(mean, error, strict=True)]
    high = [m + e for m, e in zip(mean, error, strict=True)]
    ax.fill_between(frames, low, high, color=line.get_color(), alpha=0.2, lw=0)


def style_success_panel(ax: Any, title: str, legend_size: int) -> None:
    """Title, axes (success 0–1, frames in thousands), grid and legend of a success panel."""
    ax.set(title=title, xlabel="frames", ylabel="evaluation success rate", ylim=(-0.03, 1.03))
    ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1000:.0f}k")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=legend_size, loc="upper left")


def plot_headline(rows: list[dict], task: str, out: Path) -> Path | None:
    """The headline figure of ``task``: one panel per algorithm family with runs; ``None`` if there are none."""
    families = [
        (family, [v for v in variants if seed_curves(rows, task, v)]) for family, variants in HEADLINE_VARIANTS.items()
    ]
    families = [(family, variants) for family, variants in families if variants]
    if not families:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, len(families), figsize=(5.2 * len(families), 3.6), squeeze=False)
    for ax, (family, variants) in zip(axes[0], families, strict=True):
        for variant in variants:
            draw_success(ax, seed_curves(rows, task, variant), variant, COLOURS[variant])
        style_success_panel(ax, f"{task}: {family}", legend_size=9)
    caption = "mean over the seeds evaluated at each point; band: ± one standard error"
    fig.text(0.5, 0.005, caption, ha="center", fontsize=8)
    return save_figure(fig, out, dpi=100)


def plot_headlines(rows: list[dict], folder: Path) -> list[Path]:
    """:func:`plot_headline` for every task in ``rows``, as ``folder/headline_<task>.png``."""
    written = [
        plot_headline(rows, task, Path(folder) / f"headline_{task}.png") for task in sorted({r["task"] for r in rows})
    ]
    return [p for p in written if p is not None]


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
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("-o", "--out", type=Path, default=Path("curves.png"))
    parser.add_argument("--headline", type=Path, default=None, help="draw the headline figures into this folder")
    parser.add_argument(
        "--all", action="store_true", help="redraw every committed figure from docs/results/results.json"
    )
    args = parser.parse_args()
    if args.all:
        import plot_study

        docs = Path(__file__).resolve().parent.parent / "docs"
        rows = read_rows([docs / "results" / "results.json"])
        print(plot_runs([docs / "results" / "results.json"], docs / "results" / "curves.png"))
        print(*plot_headlines(rows, docs / "results"), sep="\n")
        print(
            *(plot_study.plot_factor(rows, name, docs / f"study_{name}.png") for name in plot_study.FACTORS), sep="\n"
        )
        return
    if not args.files:
        parser.error("give results files, or --all")
    if args.headline is not None:
        for path in plot_headlines(read_rows(args.files), args.headline):
            print(path)
        return
    print(plot_runs(args.files, args.out))


if __name__ == "__main__":
    main()
