"""Smoke tests of the off-policy recipes: dqn_nchain.py and sac_ant.py, both variants, tiny budgets."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

RECIPES = Path(__file__).resolve().parent.parent / "recipes"
KEYS = {"task", "variant", "seed", "frames", "eval_success_rate", "eval_return"}
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "RL_WARNINGS": "False"}  # the recipes run beside other work

DQN_TINY = [
    "collector.total_frames=512",
    "collector.frames_per_batch=32",
    "collector.init_random_frames=128",
    "exploration.annealing_frames=256",
    "eval.interval=256",
    "buffer.batch_size=32",
    "loss.num_updates=1",
    "model.hidden=[16]",
    "checkpoint.every=256",
    "logger.backend=csv",
]

SAC_TINY = [
    "collector.total_frames=200",
    "collector.frames_per_batch=100",
    "collector.init_random_frames=100",
    "eval.interval=100",
    "eval.episodes=1",
    "env.max_steps=50",
    "buffer.batch_size=32",
    "loss.utd_ratio=0.1",
    "model.hidden=[32]",
    "logger.backend=csv",
]


def run(recipe: str, *args: str) -> subprocess.CompletedProcess:
    result = subprocess.run(
        [sys.executable, str(RECIPES / recipe), *args], capture_output=True, text=True, timeout=300, env=ENV
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def rows_of(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "results.jsonl").read_text().splitlines()]


def check_run(run_dir: Path, frames: list[int], variant: str, task: str) -> None:
    rows = rows_of(run_dir)
    assert [r["frames"] for r in rows] == frames
    assert all(set(r) == KEYS and r["variant"] == variant and r["task"] == task and r["seed"] == 0 for r in rows)
    assert all(0.0 <= r["eval_success_rate"] <= 1.0 for r in rows)
    assert (run_dir / "checkpoint.pt").exists() and (run_dir / "learning_curve.png").exists()
    scalars = run_dir / run_dir.name / "scalars"
    for name in ("eval/success_rate", "eval/return", "rm/coverage", "rm/visits_u0", "train/updates"):
        assert (scalars / f"{name}.csv").exists(), name
    if variant.endswith("nrt-reward"):
        assert (scalars / "rm" / "shaping_reward.csv").exists()


@pytest.mark.parametrize("variant", ["dqn", "dqn-nrt-reward"])
def test_dqn_nchain_smoke(tmp_path, variant):
    result = run("dqn_nchain.py", f"variant={variant}", f"logger.dir={tmp_path}", *DQN_TINY)
    check_run(tmp_path / f"NChain-9-{variant}-s0", [256, 512], variant, "NChain-9")
    assert ("match: isomorphic" in result.stdout) == (variant == "dqn-nrt-reward")


def test_dqn_nchain_resumes(tmp_path):
    """A resumed run continues from the checkpoint's frames and appends to the results."""
    run("dqn_nchain.py", "variant=dqn", f"logger.dir={tmp_path}", *DQN_TINY)
    run_dir = tmp_path / "NChain-9-dqn-s0"
    resumed = run(
        "dqn_nchain.py",
        "variant=dqn",
        f"logger.dir={tmp_path}",
        *DQN_TINY,
        "collector.total_frames=768",
        f"checkpoint.resume={run_dir / 'checkpoint.pt'}",
    )
    assert "resumed from" in resumed.stdout and "at 512 frames (buffer restored)" in resumed.stdout
    assert [r["frames"] for r in rows_of(run_dir)] == [256, 512, 768]


def test_dqn_nchain_evaluates_a_checkpoint(tmp_path):
    """``eval.only`` restores the saved Q network and scores it as the run's final evaluation did, without training."""
    run("dqn_nchain.py", "variant=dqn-nrt-reward", f"logger.dir={tmp_path}", *DQN_TINY)
    run_dir = tmp_path / "NChain-9-dqn-nrt-reward-s0"
    final = rows_of(run_dir)[-1]
    result = run(
        "dqn_nchain.py",
        "variant=dqn-nrt-reward",
        f"logger.dir={tmp_path}",
        *DQN_TINY,
        "eval.only=true",
        f"checkpoint.resume={run_dir / 'checkpoint.pt'}",
    )
    report = json.loads((run_dir / "evaluation.json").read_text())
    assert json.loads(result.stdout.splitlines()[-1]) == report
    assert report["frames"] == 512 and report["checkpoint"] == str(run_dir / "checkpoint.pt")
    # greedy policy on the deterministic chain: the restored network repeats the final evaluation
    assert (report["eval/success_rate"], report["eval/return"]) == (final["eval_success_rate"], final["eval_return"])
    assert [r["frames"] for r in rows_of(run_dir)] == [256, 512]  # no training, no new rows


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("eval.only=true", "eval.only=true evaluates a saved policy: give its checkpoint as checkpoint.resume=PATH"),
        ("eval.episodes=0", "eval.episodes must be a whole number of at least 1, got 0"),
    ],
)
def test_bad_eval_settings_are_named(tmp_path, override, message):
    result = subprocess.run(
        [sys.executable, str(RECIPES / "dqn_nchain.py"), override, f"logger.dir={tmp_path}"],
        capture_output=True, text=True, timeout=120, env=ENV,
    )
    assert result.returncode != 0 and message in result.stderr


def test_dqn_nchain_rejects_a_ppo_variant(tmp_path):
    result = subprocess.run(
        [sys.executable, str(RECIPES / "dqn_nchain.py"), "variant=ppo", f"logger.dir={tmp_path}"],
        capture_output=True, text=True, timeout=120, env=ENV,
    )
    assert result.returncode != 0 and "variant must be one of" in result.stderr


def test_sac_crm_on_the_loop_machine(tmp_path):
    """CheetahLoop (no terminal state, no paired source) runs through the SAC recipe with counterfactual replay."""
    run("sac_ant.py", "env.name=CheetahLoop", "variant=sac-crm", f"logger.dir={tmp_path}", *SAC_TINY)
    check_run(tmp_path / "CheetahLoop-sac-crm-s0", [100, 200], "sac-crm", "CheetahLoop")


@pytest.mark.parametrize("variant", ["sac", "sac-nrt-reward"])
def test_sac_ant_smoke(tmp_path, variant):
    result = run("sac_ant.py", f"variant={variant}", f"logger.dir={tmp_path}", *SAC_TINY)
    check_run(tmp_path / f"SparseAnt-{variant}-s0", [100, 200], variant, "SparseAnt")
    assert ("match: homomorphic" in result.stdout) == (variant == "sac-nrt-reward")
