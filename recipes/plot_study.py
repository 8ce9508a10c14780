"""The shaping study's figures, one per factor, from ``docs/results/results.json``.

Each factor of ``docs/shaping_study.md`` section 7 puts a few settings side by side (rows of
``results.json`` named by task and variant); its figure draws them with one panel per task: the
mean evaluation success over seeds and a band of one standard error, the number of seeds in the
legend. The headline figures (``plot_results.py --headline``) never show these settings.

Run::

    python recipes/plot_study.py                      # docs/study_<factor>.png for every factor
"""

from __future__ import annotations

import argparse
from pathlib import Path

from plot_results import draw_success, pyplot, read_rows, save_figure, seed_curves, style_success_panel

ROOT = Path(__file__).resolve().parent.parent

#: factor -> (title, [(task, variant, label)]): the settings the study compares
FACTORS: dict[str, tuple[str, list[tuple[str, str, str]]]] = {
    "advantage_normalisation": ("Advantage normalisation (PPO-NRT, one-env loop)", [
        ("SparseHalfCheetah", "ppo-nrt-reward/1-env", "normalised (default)"),
        ("SparseHalfCheetah", "ppo-nrt-reward/raw-advantages", "raw advantages"),
    ]),
    "fraction": ("Span of the potentials (nrt.fraction)", [
        ("SparseHalfCheetah", "ppo-nrt-reward/shorter-run", "0.5 (default)"),
        ("SparseHalfCheetah", "ppo-nrt-reward/fraction-0.1-300k", "0.1"),
    ]),
    "gamma_R": ("Shaping discount γ_R", [
        ("SparseHalfCheetah", "ppo-nrt-reward/shorter-run", "γ_R = 1 (default)"),
        ("SparseHalfCheetah", "ppo-nrt-reward/gamma-0.99-300k", "γ_R = 0.99"),
        ("SparseHalfCheetah", "ppo-nrt-reward/paper", "paper (γ_R = 0.9)"),
    ]),
    "terminal_potential": ("Terminal potential", [
        ("SparseHalfCheetah", "ppo-nrt-reward/shorter-run", "keep (default)"),
        ("SparseHalfCheetah", "ppo-nrt-reward/terminal-zero-300k", "zero on termination"),
    ]),
    "checkpoints": ("Checkpoint spacing", [
        ("SparseHalfCheetah", "ppo-nrt-reward/1-env", "1, 3, 5, 7 (default)"),
        ("SparseHalfCheetah", "ppo-nrt-reward/a3-checkpoints", "A.3: 2, 4, 6, 8"),
        ("SparseHopper", "ppo-nrt-reward/no-failure-penalty", "0.15, 0.5, 1, 1.75 (default), no failure penalty"),
        ("SparseHopper", "ppo-nrt-reward/checkpoints-0.5-1-1.5-2", "0.5, 1, 1.5, 2, no failure penalty"),
    ]),
    "denser_target": ("A denser target machine (NChain-F translated onto it)", [
        ("SparseAnt", "ppo-nrt-reward/4-checkpoints", "4 checkpoints: 1, 2, 3, 4 (the A.3 machine)"),
        ("SparseAnt", "ppo-nrt-reward/8-checkpoints", "8 checkpoints: 0.5, 1, ..., 4 (default from 24d2de5)"),
    ]),
    "ant_observation_clip": ("Sparse Ant: contact forces, clip range", [
        ("SparseAnt", "ppo-nrt-reward/contact-forces", "contact forces, clip 0.2 (default before)"),
        ("SparseAnt", "ppo-nrt-reward/clip-0.1", "contact forces, clip 0.1"),
        ("SparseAnt", "ppo-nrt-reward/no-contact-forces", "no contact forces, clip 0.2"),
        ("SparseAnt", "ppo-nrt-reward", "no contact forces, clip 0.1 (default)"),
    ]),
    "hopper_reworked_loop": ("Sparse Hopper PPO-NRT, reworked loop", [
        ("SparseHopper", "ppo-nrt-reward/failure-0.1", "failure penalty 0.1 (default before)"),
        ("SparseHopper", "ppo-nrt-reward/checkpoints-0.15-0.5-1-1.5-2", "five checkpoints"),
        ("SparseHopper", "ppo-nrt-reward/gamma-0.999", "γ = 0.999"),
        ("SparseHopper", "ppo-nrt-reward/failure-0.2", "failure penalty 0.2"),
        ("SparseHopper", "ppo-nrt-reward/failure-0.3", "failure penalty 0.3"),
        ("SparseHopper", "ppo-nrt-reward/failure-0.3-gamma-0.999", "failure penalty 0.3, γ = 0.999"),
        ("SparseHopper", "ppo-nrt-reward/lr-1.5e-4", "learning rate 1.5e-4"),
        ("SparseHopper", "ppo-nrt-reward/entropy-0.01", "entropy coefficient 0.01"),
        ("SparseHopper", "ppo-nrt-reward", "entropy 0.01, failure penalty 0.3 (default)"),
    ]),
    "rm_observation": ("RM state in the observation", [
        ("SparseHalfCheetah", "ppo-nrt-reward/shorter-run", "without (default)"),
        ("SparseHalfCheetah", "ppo-nrt-rm-reward/500k-run", "with"),
        ("NChain-9", "dqn-nrt-reward", "with (default)"),
        ("NChain-9", "dqn-nrt-reward/progress-no-rm-observation", "without"),
    ]),
    "failure_penalty": ("Failure penalty", [
        ("SparseHopper", "ppo-nrt-reward/300k", "0.1 (default then)"),
        ("SparseHopper", "ppo-nrt-reward/no-failure-penalty", "none"),
        ("SparseAnt", "ppo-nrt-reward/1-env-300k", "0.1 (default)"),
        ("SparseAnt", "ppo-nrt-reward/no-failure-penalty", "none"),
        ("SparseAnt", "ppo-nrt-reward/failure-0.5", "0.5"),
    ]),
    "shaping": ("Progress shaping against the paper's reading", [
        ("NChain-9", "dqn-nrt-reward", "progress (default)"),
        ("NChain-9", "dqn-nrt-reward/paper", "paper"),
        ("MiniworldSign", "ppo-nrt-reward", "progress (default)"),
        ("MiniworldSign", "ppo-nrt-reward/paper", "paper"),
    ]),
}  # fmt: skip


def plot_factor(rows: list[dict], name: str, out: Path) -> Path:
    """The figure of factor ``name``: one panel per task, one line per setting with rows.

    Raises:
        SystemExit: naming the factor and the settings, when none of them has rows.
    """
    title, settings = FACTORS[name]
    present = [(task, variant, label) for task, variant, label in settings if seed_curves(rows, task, variant)]
    if not present:
        raise SystemExit(f"factor {name!r}: no rows for any of {[(t, v) for t, v, _ in settings]!r}")
    tasks = list(dict.fromkeys(task for task, _, _ in present))
    plt = pyplot()
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.2 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        for _, variant, label in (s for s in present if s[0] == task):
            draw_success(ax, seed_curves(rows, task, variant), label)
        style_success_panel(ax, task, legend_size=8)
    fig.suptitle(title)
    return save_figure(fig, out, dpi=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", type=Path, default=ROOT / "docs" / "results" / "results.json")
    parser.add_argument("--out", type=Path, default=ROOT / "docs")
    args = parser.parse_args()
    rows = read_rows([args.results])
    for name in FACTORS:
        print(plot_factor(rows, name, args.out / f"study_{name}.png"))


if __name__ == "__main__":
    main()
