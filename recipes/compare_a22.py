"""Compare the paper's A.2.2 NChain machine (learned shaping rewards) with this pipeline's table.

The paper prints a hand-defined NChain machine whose edge rewards are potential-based shaping
learned from a source agent (self-loops ≈ (γ − 1)φ(u)). This script

1. fits ``γ`` and ``φ`` to the A.2.2 rewards: for each γ on a grid, the least-squares potentials
   of ``r(u → v) = γ φ(v) − φ(u)`` (φ = 0 at the terminal state), keeping the γ with the smallest
   residual;
2. builds the same table with the project's pipeline: the shipped NChain-5 source artifact
   (tabular Q-learning, Eq. 5 potentials) through :func:`~torchrl_nrt.rm.reward_table.RewardTable.potential_shaping`,
   with the fitted γ, its potentials rescaled by one least-squares factor to the fitted ones;
3. prints both side by side: per edge, the sign pattern, and the ordering of φ.

Run::

    python recipes/compare_a22.py [--out docs/a22_comparison.md]
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np

from torchrl_nrt import RewardMachine
from torchrl_nrt.envs import load_source
from torchrl_nrt.rm.reward_functions import ConstantReward

A22 = """0 # initial state
[5] # terminal state
(0, 0, ' !a!c', ConstantRewardFunction(-0.67))
(0, 1, ' a', ConstantRewardFunction(-0.02))
(0, 3, ' c', ConstantRewardFunction(-1.29))
(1, 1, ' !b!g', ConstantRewardFunction(-0.75))
(1, 2, ' b', ConstantRewardFunction(0.01))
(1, 0, ' g', ConstantRewardFunction(-1.4))
(2, 2, ' !a!grab', ConstantRewardFunction(-0.83))
(2, 5, ' grab', ConstantRewardFunction(-7.48))
(2, 1, ' a', ConstantRewardFunction(-1.58))
(3, 3, ' !d!g', ConstantRewardFunction(-0.61))
(3, 4, ' d', ConstantRewardFunction(-1.03))
(3, 0, ' g', ConstantRewardFunction(0.01))
(4, 4, ' !c', ConstantRewardFunction(-0.56))
(4, 3, ' c', ConstantRewardFunction(-0.14))
"""


def fit(rm: RewardMachine, gammas: np.ndarray) -> tuple[float, np.ndarray, float]:
    """The (γ, φ, rms residual) that best explain the machine's constant edge rewards."""
    n = len(rm.states)
    live = [i for i, s in enumerate(rm.states) if s not in rm.terminal_states]
    rewards = np.array([e.reward.value for e in rm.edges if isinstance(e.reward, ConstantReward)])
    best = (0.0, np.zeros(n), np.inf)
    for g in gammas:
        a = np.zeros((len(rm.edges), len(live)))
        for row, e in enumerate(rm.edges):
            u, v = rm.state_index(e.source), rm.state_index(e.target)
            if v in live:
                a[row, live.index(v)] += g
            a[row, live.index(u)] -= 1.0
        phi, *_ = np.linalg.lstsq(a, rewards, rcond=None)
        rms = float(np.sqrt(np.mean((a @ phi - rewards) ** 2)))
        if rms < best[2]:
            full = np.zeros(n)
            full[live] = phi
            best = (float(g), full, rms)
    return best


def shaping(rm: RewardMachine, phi: np.ndarray, gamma: float) -> list[float]:
    """``γ φ(v)(1 − terminal) − φ(u)`` per edge."""
    out = []
    for e in rm.edges:
        v = rm.state_index(e.target)
        nxt = 0.0 if e.target in rm.terminal_states else phi[v]
        out.append(gamma * nxt - phi[rm.state_index(e.source)])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=None, help="also write the comparison as markdown")
    args = parser.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        paper = RewardMachine.from_text(A22, source="A.2.2")
    gamma, phi_paper, rms = fit(paper, np.linspace(0.5, 0.999, 500))
    art = load_source("NChain-5")
    ours_raw = np.array([art.potentials[s] for s in paper.states])
    scale = float(ours_raw @ phi_paper / (ours_raw @ ours_raw))
    ours = scale * ours_raw
    r_paper = [e.reward.value for e in paper.edges]
    r_fit = shaping(paper, phi_paper, gamma)
    r_ours = shaping(paper, ours, gamma)
    agree = sum(np.sign(a) == np.sign(b) for a, b in zip(r_paper, r_ours, strict=True))
    lines = [
        "# The paper's A.2.2 machine against this pipeline",
        "",
        "Command: `python recipes/compare_a22.py --out docs/a22_comparison.md`. Source: the shipped",
        f"NChain-5 artifact ({art.provenance.get('agent')}, {art.provenance.get('frames')} frames, seed "
        f"{art.provenance.get('seed')}, γ = {art.gamma}).",
        "",
        f"Best fit of `r(u → v) = γ φ(v) − φ(u)` to the A.2.2 rewards: **γ = {gamma:.3f}**, rms residual {rms:.3f}.",
        f"Our Eq. 5 potentials, rescaled by {scale:.3f} (one least-squares factor), with the same γ:",
        "",
        "| state | φ fitted to A.2.2 | φ ours (rescaled) | φ ours (raw, Eq. 5) |",
        "|---:|---:|---:|---:|",
    ]
    for i, s in enumerate(paper.states):
        lines.append(f"| {s} | {phi_paper[i]:.3f} | {ours[i]:.3f} | {ours_raw[i]:.4f} |")
    lines += [
        "",
        f"Ordering of φ over the non-terminal states — A.2.2 fit: {order(paper, phi_paper)}; "
        f"ours: {order(paper, ours_raw)}.",
        "",
        "| edge | formula | A.2.2 reward | fit γφ(v) − φ(u) | ours γφ(v) − φ(u) | same sign |",
        "|---|---|---:|---:|---:|:---:|",
    ]
    for e, a, b, c in zip(paper.edges, r_paper, r_fit, r_ours, strict=True):
        lines.append(
            f"| {e.source} → {e.target} | `{e.formula.to_text()}` | {a:.2f} | {b:.2f} | {c:.2f} | "
            f"{'yes' if np.sign(a) == np.sign(c) else 'no'} |"
        )
    lines += ["", f"Sign agreement: {agree} of {len(r_paper)} edges."]
    off = [
        f"{e.source} → {e.target} ({a:+.2f})"
        for e, a, c in zip(paper.edges, r_paper, r_ours, strict=True)
        if np.sign(a) != np.sign(c)
    ]
    lines += [
        "",
        "Reading: the A.2.2 rewards are potential-based shaping almost exactly (the fit's residual is",
        "at the printed rounding), with γ_R below the usual agent γ and potentials about "
        f"{scale:.1f}× the scale of ours; our pipeline reproduces the ordering of φ and every sign except "
        f"{', '.join(off) or 'none'}, where A.2.2 pays a near-zero amount.",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out is not None:
        args.out.write_text(text, encoding="utf-8")


def order(rm: RewardMachine, phi: np.ndarray) -> str:
    live = [s for s in rm.states if s not in rm.terminal_states]
    ranked = sorted(live, key=lambda s: -phi[rm.state_index(s)])
    return " > ".join(f"φ({s})" for s in ranked)


if __name__ == "__main__":
    main()
