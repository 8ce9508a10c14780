"""The SAC and DQN recipes' set-up and loop run in this process on tiny budgets (subprocess tests:
test_recipes_dqn_sac)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

RECIPES = Path(__file__).resolve().parent.parent / "recipes"


@pytest.fixture
def recipes(monkeypatch):
    monkeypatch.syspath_prepend(str(RECIPES))


#: a tiny SAC run on sparse Hopper (later keys on the command line override these)
SAC_STOP = [
    "collector.total_frames=400", "collector.frames_per_batch=100", "collector.init_random_frames=100",
    "eval.interval=100", "eval.episodes=1", "env.max_steps=40", "buffer.batch_size=16", "loss.utd_ratio=0.05",
    "model.hidden=[16]", "logger.backend=csv", "env.name=SparseHopper", "checkpoint.buffer=true", "compile=false",
]  # fmt: skip


def scalar(run: Path, name: str) -> list[tuple[int, float]]:
    text = (run / run.name / "scalars" / f"{name}.csv").read_text().splitlines()
    return [(int(step), float(value)) for step, value in (line.split(",") for line in text)]


@pytest.mark.parametrize("q_layer_norm", ["false", "true"])
def test_sac_ant_main_in_process(recipes, tmp_path, q_layer_norm):
    import sac_ant

    args = [
        "collector.total_frames=300", "collector.frames_per_batch=100", "collector.init_random_frames=100",
        "eval.interval=200", "eval.episodes=2", "env.max_steps=40", "buffer.batch_size=16", "loss.utd_ratio=0.05",
        "model.hidden=[16]", "logger.backend=csv", f"logger.dir={tmp_path}", "env.name=SparseHopper",
        f"model.q_layer_norm={q_layer_norm}",
    ]  # fmt: skip
    final = sac_ant.main(args)
    run = tmp_path / "SparseHopper-sac-nrt-reward-s0"
    rows = [json.loads(line) for line in (run / "results.jsonl").read_text().splitlines()]
    assert [r["frames"] for r in rows] == [200, 300]
    assert rows[-1]["eval_return"] == pytest.approx(final["eval/return"])
    # updates start once the buffer holds the 100 random frames: 5 gradient steps (0.05 x 100) per batch
    assert scalar(run, "train/updates") == [(100, 5.0), (200, 10.0), (300, 15.0)]
    assert torch.load(run / "checkpoint.pt", weights_only=False)["frames"] == 300


def test_sac_reward_scale_0_trains_the_sparse_and_the_translated_reward_alike(recipes, tmp_path):
    """With ``loss.reward_scale=0`` no reward reaches the Q targets: ``sac`` (the task's reward) and
    ``sac-nrt-reward`` (the translated one) then log the same Q losses, batch for batch; at 1 they differ."""
    import sac_ant

    args = [*SAC_STOP, "collector.total_frames=300", "eval.interval=300", f"logger.dir={tmp_path}"]
    losses = {}
    for variant in ("sac", "sac-nrt-reward"):
        for scale in (0, 1):
            sac_ant.main([*args, f"variant={variant}", f"loss.reward_scale={scale}", f"logger.tag=scale-{scale}"])
            run = tmp_path / f"SparseHopper-{variant}-scale-{scale}-s0"
            losses[variant, scale] = scalar(run, "train/loss_qvalue")
    assert len(losses["sac", 0]) == 3
    assert losses["sac", 0] == losses["sac-nrt-reward", 0]
    assert losses["sac", 1] != losses["sac-nrt-reward", 1]


def test_sac_entropy_backup_reaches_the_q_targets_only(recipes, tmp_path):
    """``loss.entropy_backup=false`` changes the Q losses from the first update on; the first update's actor and
    temperature losses (taken on the same parameters and draws) stay SAC's."""
    import sac_ant

    args = [*SAC_STOP, "collector.total_frames=200", "eval.interval=200", "loss.utd_ratio=0.01"]
    args.append(f"logger.dir={tmp_path}")
    logged = {}
    for backup in ("true", "false"):
        sac_ant.main([*args, f"loss.entropy_backup={backup}", f"logger.tag=backup-{backup}"])
        run = tmp_path / f"SparseHopper-sac-nrt-reward-backup-{backup}-s0"
        logged[backup] = {name: scalar(run, f"train/{name}") for name in ("loss_qvalue", "loss_actor", "loss_alpha")}
    assert len(logged["true"]["loss_qvalue"]) == 2  # one gradient step a batch (0.01 x 100)
    assert logged["true"]["loss_qvalue"][0] != logged["false"]["loss_qvalue"][0]
    for name in ("loss_actor", "loss_alpha"):
        assert logged["true"][name][0] == pytest.approx(logged["false"][name][0]), name


def test_dqn_nchain_main_in_process(recipes, tmp_path):
    import dqn_nchain

    args = [
        "collector.total_frames=256", "collector.frames_per_batch=32", "collector.init_random_frames=64",
        "exploration.annealing_frames=128", "eval.interval=128", "buffer.batch_size=16", "loss.num_updates=2",
        "model.hidden=[16]", "logger.backend=csv", f"logger.dir={tmp_path}",
    ]  # fmt: skip
    final = dqn_nchain.main(args)
    run = tmp_path / "NChain-9-dqn-nrt-reward-s0"
    rows = [json.loads(line) for line in (run / "results.jsonl").read_text().splitlines()]
    assert [r["frames"] for r in rows] == [128, 256]
    assert rows[-1]["eval_success_rate"] == final["eval/success_rate"]
    updates = dict(scalar(run, "train/updates"))
    assert updates[32] == 0 and updates[64] == 2 and updates[256] == 2 * 7  # warm from the 2nd batch of 32
    # ε anneals from 1 over the 128 frames after warm-up: 1 - 0.95 x 32 / 128 after the first warm batch
    eps = dict(scalar(run, "train/epsilon"))
    assert (
        eps[32] == 1.0
        and eps[64] == pytest.approx(1 - 0.95 * 32 / 128, abs=1e-5)
        and eps[256] == pytest.approx(0.05, abs=1e-5)
    )


@pytest.mark.parametrize("variant", ["dqn-crm", "dqn-nrt-crm"])
def test_dqn_nchain_with_counterfactual_experiences(recipes, tmp_path, variant):
    import dqn_nchain
    from utils_common import load_config
    from utils_dqn import make_replay_buffer
    from variants import DQN_VARIANTS

    from torchrl_nrt.replay import CounterfactualReplayBuffer

    args = [
        f"variant={variant}", "collector.total_frames=128", "collector.frames_per_batch=32",
        "collector.init_random_frames=64", "eval.interval=64", "buffer.batch_size=60", "loss.num_updates=1",
        "model.hidden=[16]", "logger.backend=csv", f"logger.dir={tmp_path}",
    ]  # fmt: skip
    final = dqn_nchain.main(args)
    assert 0.0 <= final["eval/success_rate"] <= 1.0
    buffer = make_replay_buffer(load_config(dqn_nchain.CONFIG, args, DQN_VARIANTS), None)
    # NChain-9: 5 inner states
    assert isinstance(buffer, CounterfactualReplayBuffer) and buffer.num_counterfactuals == 5
    assert buffer.batch_size == 60  # stored steps, as the plain buffer draws; x 5 states = 300 rows per gradient step
    with pytest.raises(SystemExit, match="needs model.rm_observation=true"):
        make_replay_buffer(load_config(dqn_nchain.CONFIG, [*args, "model.rm_observation=false"], DQN_VARIANTS), None)


def test_sac_with_counterfactual_experiences_sees_the_rm_state(recipes, tmp_path):
    import sac_ant

    args = [
        "variant=sac-nrt-crm", "collector.total_frames=200", "collector.frames_per_batch=100",
        "collector.init_random_frames=100", "eval.interval=200", "eval.episodes=1", "env.max_steps=40",
        "buffer.batch_size=20", "loss.utd_ratio=0.02", "model.hidden=[16]", "logger.backend=csv",
        f"logger.dir={tmp_path}", "env.name=SparseHopper",
    ]  # fmt: skip
    final = sac_ant.main(args)
    assert 0.0 <= final["eval/success_rate"] <= 1.0
    checkpoint = torch.load(tmp_path / "SparseHopper-sac-nrt-crm-s0" / "checkpoint.pt", weights_only=False)
    first = next(v for k, v in checkpoint["loss"].items() if k.endswith("weight") and "actor" in k)
    assert first.shape[-1] == 11 + 6  # Hopper's 11 observations and the machine's 6 states, one-hot


def signal_at_log(monkeypatch, utils_common, at_frames: int, times: int) -> None:
    """``RunRecord.log`` raises SIGTERM ``times`` times in the process when it logs ``at_frames``."""
    import signal

    log = utils_common.RunRecord.log

    def logging_then_signal(self, metrics, frames):
        log(self, metrics, frames)
        if frames == at_frames:
            for _ in range(times):
                signal.raise_signal(signal.SIGTERM)

    monkeypatch.setattr(utils_common.RunRecord, "log", logging_then_signal)


def test_sac_ant_stops_with_a_checkpoint_on_sigterm(recipes, tmp_path, monkeypatch, capsys):
    """SIGTERM during a batch: the loop ends after it, the checkpoint holds its frames, the handlers are put back,
    and a resume plays the rest, evaluating on the frames an uninterrupted run evaluates on."""
    import signal

    import sac_ant
    import utils_common

    before = signal.getsignal(signal.SIGTERM)
    signal_at_log(monkeypatch, utils_common, at_frames=300, times=1)
    every_200 = [*SAC_STOP, "collector.total_frames=600", "eval.interval=200", f"logger.dir={tmp_path}"]
    assert sac_ant.main(every_200) == {}  # no final evaluation
    run = tmp_path / "SparseHopper-sac-nrt-reward-s0"
    assert signal.getsignal(signal.SIGTERM) is before
    ckpt = run / "checkpoint.pt"
    assert torch.load(ckpt, weights_only=False)["frames"] == 300
    said = capsys.readouterr().out
    assert f"SIGTERM: stopped at 300 of 600 frames; checkpoint: {ckpt}; to go on, rerun with " in said
    assert f"checkpoint.resume={ckpt}" in said
    rows = [json.loads(line)["frames"] for line in (run / "results.jsonl").read_text().splitlines()]
    assert rows == [200]

    monkeypatch.undo()
    monkeypatch.syspath_prepend(str(RECIPES))
    final = sac_ant.main([*every_200, f"checkpoint.resume={ckpt}"])
    rows = [json.loads(line)["frames"] for line in (run / "results.jsonl").read_text().splitlines()]
    assert rows == [200, 400, 600] and "eval/success_rate" in final  # on the schedule from frame 0, not from 300
    assert torch.load(ckpt, weights_only=False)["frames"] == 600


def test_a_second_sigterm_goes_to_the_handler_found_before(recipes, tmp_path, monkeypatch):
    """The first SIGTERM asks for the checkpoint; a second restores the earlier handler and delivers to it."""
    import signal

    import sac_ant
    import utils_common

    received = []
    before = signal.signal(signal.SIGTERM, lambda signum, frame: received.append(signum))
    try:
        signal_at_log(monkeypatch, utils_common, at_frames=100, times=2)
        assert sac_ant.main([*SAC_STOP, f"logger.dir={tmp_path}"]) == {}
        assert received == [signal.SIGTERM]
        ckpt = tmp_path / "SparseHopper-sac-nrt-reward-s0" / "checkpoint.pt"
        assert torch.load(ckpt, weights_only=False)["frames"] == 100
    finally:
        signal.signal(signal.SIGTERM, before)


def test_sac_ant_runs_in_a_thread_without_taking_the_signals(recipes, tmp_path):
    """Off the main thread (where Python cannot set signal handlers) the recipe trains and leaves SIGTERM alone."""
    import signal
    import threading

    import sac_ant

    before, results = signal.getsignal(signal.SIGTERM), []
    thread = threading.Thread(target=lambda: results.append(sac_ant.main([*SAC_STOP, f"logger.dir={tmp_path}"])))
    thread.start()
    thread.join(timeout=300)
    assert len(results) == 1 and "eval/success_rate" in results[0]
    assert signal.getsignal(signal.SIGTERM) is before


def test_sac_actor_ema_is_the_actor_evaluated_and_checkpointed(recipes, tmp_path):
    """``eval.actor_ema``: at 1.0 the average is the actor after every gradient step, so the evaluations equal
    the actor's own (0.0) exactly; at 0.01 the average lags the actor and evaluates otherwise, while the actor's
    own evaluations beside it (``eval/actor_*``) are the unaveraged run's. The checkpoint
    holds the average, a resume goes on averaging from it, and a checkpoint without one is refused by name."""
    import sac_ant

    args = [*SAC_STOP, "collector.total_frames=300", "eval.interval=100", f"logger.dir={tmp_path}"]
    returns, states = {}, {}
    for rate in ("0.0", "1.0", "0.01"):
        sac_ant.main([*args, f"eval.actor_ema={rate}", f"logger.tag=ema-{rate}"])
        run = tmp_path / f"SparseHopper-sac-nrt-reward-ema-{rate}-s0"
        returns[rate] = [json.loads(line)["eval_return"] for line in (run / "results.jsonl").read_text().splitlines()]
        states[rate] = torch.load(run / "checkpoint.pt", weights_only=False)
    assert len(returns["0.0"]) == 3
    assert returns["1.0"] == returns["0.0"]
    assert returns["0.01"] != returns["0.0"]
    assert "actor_ema" not in states["0.0"]
    # the actor itself is evaluated beside the average on a twin env: the unaveraged run's evaluations exactly
    for rate in ("1.0", "0.01"):
        run = tmp_path / f"SparseHopper-sac-nrt-reward-ema-{rate}-s0"
        assert [value for _, value in scalar(run, "eval/actor_return")] == returns["0.0"]
        assert [frames for frames, _ in scalar(run, "eval/actor_success_rate")] == [100, 200, 300]
    assert not (tmp_path / "SparseHopper-sac-nrt-reward-ema-0.0-s0" / "SparseHopper-sac-nrt-reward-ema-0.0-s0"
                / "scalars" / "eval" / "actor_return.csv").exists()  # fmt: skip
    for rate, same in (("1.0", True), ("0.01", False)):
        average, loss = states[rate]["actor_ema"], states[rate]["loss"]
        assert average["n_averaged"].item() == 15  # 5 gradient steps a batch (0.05 x 100) from the first batch on
        actor = {k.removeprefix("actor_net."): v for k, v in loss.items() if k.startswith("actor_net.")}
        assert len(actor) == 4  # one hidden layer and the output layer, weights and biases
        for name, value in actor.items():
            assert torch.equal(average[f"module.{name}"], value) is same, name

    ckpt = tmp_path / "SparseHopper-sac-nrt-reward-ema-0.01-s0" / "checkpoint.pt"
    more = [*args, "collector.total_frames=400", "eval.actor_ema=0.01", "logger.tag=ema-0.01"]
    sac_ant.main([*more, f"checkpoint.resume={ckpt}"])
    assert torch.load(ckpt, weights_only=False)["actor_ema"]["n_averaged"].item() == 20
    without = tmp_path / "SparseHopper-sac-nrt-reward-ema-0.0-s0" / "checkpoint.pt"
    with pytest.raises(KeyError, match=r"holds no 'actor_ema' state \(it holds 'loss', 'optim'\)"):
        sac_ant.main([*more, f"checkpoint.resume={without}"])
