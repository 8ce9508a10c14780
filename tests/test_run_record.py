"""The recipes' run schedule (``RunRecord``): evaluations, checkpoints and the stop signal, batch by batch."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest
import torch

RECIPES = Path(__file__).resolve().parent.parent / "recipes"


@pytest.fixture
def utils_common(monkeypatch):
    monkeypatch.syspath_prepend(str(RECIPES))
    import utils_common

    return utils_common


def record(utils_common, tmp_path: Path, frames: int, *overrides: str, first_eval: int | None = None):
    cfg = utils_common.load_config(
        RECIPES / "config_ppo_ant.yaml",
        ["collector.total_frames=10240", "eval.interval=4096", "checkpoint.every=3000", "logger.backend=csv",
         f"logger.dir={tmp_path}", *overrides],
        ["ppo-nrt-reward"],
    )  # fmt: skip
    exp_name, run_dir = utils_common.make_run_dir(cfg)
    return utils_common.RunRecord(cfg, run_dir, exp_name, frames, {"net": torch.nn.Linear(2, 2)}, first_eval=first_eval)


def play(run, frames: int, batch: int, total: int) -> tuple[list[int], list[int]]:
    """Batches of ``batch`` frames up to ``total``: the frames evaluated after, and the checkpoints' frames."""
    evaluated, saved = [], []
    while frames < total:
        frames += batch
        metrics = {"train/episode_reward": 0.0, **run.timing(frames)}
        if run.evaluation_due(frames):
            evaluated.append(frames)
        before = run.next_checkpoint
        assert run.batch_done(frames, batch, metrics) is False
        if run.next_checkpoint != before:
            saved.append(torch.load(run.run_dir / "checkpoint.pt", weights_only=False)["frames"])
    run.bar.close()
    run._restore_handlers()
    return evaluated, saved


def test_evaluations_come_at_the_first_then_every_interval_and_never_at_the_budget(utils_common, tmp_path):
    run = record(utils_common, tmp_path, 0, first_eval=1024)
    evaluated, saved = play(run, 0, 1024, 10240)
    assert evaluated == [1024, 4096, 8192]  # 10240 is the budget: the final evaluation follows the loop
    assert saved == [3072, 6144, 9216]  # the first batch end at or past each multiple of checkpoint.every


def test_a_resumed_run_keeps_the_schedule_counted_from_frame_0(utils_common, tmp_path):
    run = record(utils_common, tmp_path, 2048, first_eval=1024)  # past the first evaluation
    evaluated, saved = play(run, 2048, 1024, 10240)
    assert evaluated == [4096, 8192] and saved == [3072, 6144, 9216]
    run = record(utils_common, tmp_path, 1000)  # no first_eval: the first batch end at or past a multiple of 4096
    assert play(run, 1000, 1000, 10000)[0] == [5000, 9000]


def test_checkpoint_every_0_saves_only_at_the_end(utils_common, tmp_path):
    run = record(utils_common, tmp_path, 0, "checkpoint.every=0")
    assert play(run, 0, 2048, 10240) == ([4096, 8192], [])
    assert not (run.run_dir / "checkpoint.pt").exists()


def test_batch_done_after_a_stop_signal_says_leave_and_stopped_writes_the_checkpoint(utils_common, tmp_path, capsys):
    before = signal.getsignal(signal.SIGTERM)
    run = record(utils_common, tmp_path, 0)
    assert run.batch_done(1024, 1024, {}) is False
    signal.raise_signal(signal.SIGTERM)  # RunRecord's handler: kept, the process goes on
    assert run.stop_signal == signal.SIGTERM
    assert run.batch_done(2048, 1024, {}) is True
    assert run.stopped(2048) == {}
    assert signal.getsignal(signal.SIGTERM) is before
    assert torch.load(run.run_dir / "checkpoint.pt", weights_only=False)["frames"] == 2048
    assert "SIGTERM: stopped at 2048 of 10240 frames" in capsys.readouterr().out
