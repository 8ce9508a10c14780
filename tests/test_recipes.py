from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

RECIPES = Path(__file__).resolve().parent.parent / "recipes"


def test_demo_walks_the_machine_to_the_goal():
    result = subprocess.run(
        [sys.executable, str(RECIPES / "demo_rm.py"), "--steps", "700"], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    visited = [int(line.split()[2]) for line in lines if line[:5].strip().isdigit()]
    assert visited[1:] == [1, 2, 3, 4, 5]  # every checkpoint, in order, then the goal
    assert "final RM state: 5, terminated: True" in result.stdout


TINY = [
    "collector.total_frames=1024",
    "collector.frames_per_batch=512",
    "eval.first=512",
    "eval.interval=512",
    "eval.episodes=1",
    "env.max_steps=50",
    "loss.ppo_epochs=1",
    "logger.backend=csv",
    "compile=false",
]
TINY_ANT = [*TINY, "env.num_envs=2", "collector.num_workers=1"]  # two env copies in one process: the batched path


@pytest.mark.parametrize("variant", ["ppo", "ppo-nrt-rm-reward"])
def test_ppo_ant_smoke(tmp_path, variant):
    # the shipped collector: two worker processes (here with 2 copies each)
    result = subprocess.run(
        [
            sys.executable,
            str(RECIPES / "ppo_ant.py"),
            f"variant={variant}",
            f"logger.dir={tmp_path}",
            *TINY,
            "env.num_envs=4",
            "eval.sampled_episodes=1",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    run = tmp_path / f"SparseAnt-{variant}-s0"
    rows = [json.loads(line) for line in (run / "results.jsonl").read_text().splitlines()]
    assert [r["frames"] for r in rows] == [512, 1024]
    assert set(rows[0]) == {"task", "variant", "seed", "frames", "eval_success_rate", "eval_return"}
    assert (run / "checkpoint.pt").exists() and (run / "learning_curve.png").exists()
    scalars = run / f"SparseAnt-{variant}-s0" / "scalars"
    assert (scalars / "eval" / "success_rate.csv").exists() and (scalars / "rm" / "coverage.csv").exists()
    for name in ("final_rm_state", "sampled_success_rate", "sampled_return", "sampled_final_rm_state"):
        assert (scalars / "eval" / f"{name}.csv").exists(), name


def test_ppo_ant_resumes_the_learning_rate_schedule(tmp_path):
    """A run resumed at 1024 of 2048 frames anneals the learning rate as the uninterrupted run would."""
    args = [sys.executable, str(RECIPES / "ppo_ant.py"), "variant=ppo", *TINY_ANT, "optim.lr=0.001"]
    first = subprocess.run([*args, f"logger.dir={tmp_path / 'a'}"], capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-3000:]
    checkpoint = tmp_path / "a" / "SparseAnt-ppo-s0" / "checkpoint.pt"
    resumed = subprocess.run(
        [*args, "collector.total_frames=2048", f"checkpoint.resume={checkpoint}", f"logger.dir={tmp_path / 'b'}"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "at 1024 frames" in resumed.stdout
    lr = (tmp_path / "b" / "SparseAnt-ppo-s0" / "SparseAnt-ppo-s0" / "scalars" / "train" / "lr.csv").read_text()
    frames, values = zip(*(line.split(",") for line in lr.splitlines()), strict=True)
    # 8 updates per batch (512 frames / 64 per minibatch, 1 epoch), 32 over the 2048 frames
    assert [int(f) for f in frames] == [1536, 2048]
    assert [round(float(v), 8) for v in values] == [0.001 * (1 - 24 / 32), 0.0]


def test_ppo_ant_evaluates_a_checkpoint(tmp_path):
    """``eval.only`` scores a saved policy, deterministic and sampled, and trains nothing."""
    args = [sys.executable, str(RECIPES / "ppo_ant.py"), "variant=ppo-rm", *TINY_ANT, f"logger.dir={tmp_path}"]
    first = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-3000:]
    run = tmp_path / "SparseAnt-ppo-rm-s0"
    before = (run / "results.jsonl").read_text()
    checkpoint = run / "checkpoint.pt"
    result = subprocess.run(
        [*args, "eval.only=true", "eval.episodes=2", "eval.sampled_episodes=2", f"checkpoint.resume={checkpoint}"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads((run / "evaluation.json").read_text())
    assert json.loads(result.stdout.splitlines()[-1]) == report
    assert report["frames"] == 1024 and report["checkpoint"] == str(checkpoint)
    for name in ("success_rate", "return", "final_rm_state"):
        assert f"eval/{name}" in report and f"eval/sampled_{name}" in report
    assert 0.0 <= report["eval/success_rate"] <= 1.0 and 0.0 <= report["eval/sampled_success_rate"] <= 1.0
    assert (run / "results.jsonl").read_text() == before


def test_train_source_writes_an_artifact(tmp_path):
    out = tmp_path / "nchain5.json"
    result = subprocess.run(
        [
            sys.executable,
            str(RECIPES / "train_source.py"),
            "--env",
            "NChain-5",
            "--frames",
            "20000",
            "--num-envs",
            "64",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    from torchrl_nrt.translation.artifact import SourceArtifact

    art = SourceArtifact.load(out)
    assert art.provenance["frames"] == 20000 and art.provenance["env"] == "NChain-5"


def test_compare_a22_runs(tmp_path):
    out = tmp_path / "a22.md"
    result = subprocess.run(
        [sys.executable, str(RECIPES / "compare_a22.py"), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "φ(2) > φ(1) > φ(0) > φ(3) > φ(4)" in out.read_text()


def test_ppo_ant_with_a_generated_machine(tmp_path):
    """A folder as `nrt generate` writes it (renamed propositions) replaces the shipped machine."""
    folder = tmp_path / "generated"
    folder.mkdir()
    names = {"c": "cp1", "e": "cp2", "f": "cp3", "g": "cp4", "a": "goal"}
    text = "0\n[5]\n" + "".join(
        f"({k}, {k}, '!{n}', RewardControl())\n({k}, {k + 1}, '{n}', RewardControl())\n"
        for k, n in enumerate(["cp1", "cp2", "cp3", "cp4"])
    ) + "(4, 4, '!goal', RewardControl())\n(4, 5, 'goal', ConstantRewardFunction(1000))\n"
    (folder / "machine.rm").write_text(text)
    xs = {"cp1": 1.0, "cp2": 2.0, "cp3": 3.0, "cp4": 4.0, "goal": 5.0}
    (folder / "labeler.json").write_text(
        json.dumps({p: {"key": "x_position", "op": ">", "value": x} for p, x in xs.items()})
    )
    assert set(names.values()) == set(xs)
    result = subprocess.run(
        [sys.executable, str(RECIPES / "ppo_ant.py"), f"env.machine_dir={folder}", f"logger.dir={tmp_path}", *TINY_ANT],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "match: homomorphic" in result.stdout


@pytest.fixture(scope="module")
def display():
    from .miniworld_display import virtual_display

    with virtual_display() as name:
        yield name


SIGN_MATCHES = {  # the paired source's machine is the target's: an isomorphism, every state mapped to itself
    "MiniworldSign": "match: isomorphic {'0': 0, '1': 1, '2': 2, '3': 3}",
    "MiniworldSignWithTrap": "match: isomorphic {'0': 0, '1': 1, '2': 2, '3': 3, '4': 4}",
}


@pytest.mark.parametrize(
    ("variant", "env"),
    [
        ("ppo-nrt-rm-reward", "MiniworldSign"),
        ("ppo-nrt-reward", "MiniworldSignWithTrap"),
        ("naive-shaping", "MiniworldSignWithTrap"),
    ],
)
def test_ppo_sign_smoke(tmp_path, display, variant, env):
    """Each pair with its paired source by default (``nrt.source: null``): TextSign, SignWithTrap for the trap."""
    pytest.importorskip("miniworld")
    args = [f"variant={variant}", f"env.name={env}", f"logger.dir={tmp_path}", *TINY]
    result = subprocess.run(
        [sys.executable, str(RECIPES / "ppo_sign.py"), *args, "loss.mini_batch_size=128", "eval.sampled_episodes=1"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert (SIGN_MATCHES[env] in result.stdout) == variant.startswith("ppo-nrt")  # naive shaping translates nothing
    run = tmp_path / f"{env}-{variant}-s0"
    rows = [json.loads(line) for line in (run / "results.jsonl").read_text().splitlines()]
    assert [r["frames"] for r in rows] == [512, 1024] and rows[0]["variant"] == variant
    assert (run / "checkpoint.pt").exists() and (run / "learning_curve.png").exists()
    assert (run / run.name / "scalars" / "eval" / "sampled_success_rate.csv").exists()


def test_ppo_ant_paper_shaping_and_tag_smoke(tmp_path):
    """The study's knobs: paper shaping, a result tag, the value-target scale, raw advantages."""
    args = ["nrt.shaping=paper", "logger.tag=paper", "loss.reward_scale=0.01", "loss.normalize_advantage=false"]
    args += [f"logger.dir={tmp_path}", *TINY_ANT]
    result = subprocess.run(
        [sys.executable, str(RECIPES / "ppo_ant.py"), *args], capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "γ_R = 0.9" in result.stdout  # paper: the source's discount
    rows = (tmp_path / "SparseAnt-ppo-nrt-reward-paper-s0" / "results.jsonl").read_text().splitlines()
    assert json.loads(rows[0])["variant"] == "ppo-nrt-reward/paper"


def test_translated_table_takes_the_study_knobs(monkeypatch):
    """``nrt.fraction``, ``nrt.failure`` and ``nrt.terminal_potential`` reach the table the recipes train on."""
    monkeypatch.syspath_prepend(str(RECIPES))
    from utils_common import load_config
    from utils_ppo import translated_table
    from variants import PPO_VARIANTS as VARIANTS

    knobs = ["nrt.fraction=0.2", "nrt.failure=0", "nrt.terminal_potential=zero"]
    cfg = load_config(RECIPES / "config_ppo_ant.yaml", ["env.name=SparseHalfCheetah", *knobs], VARIANTS)
    table, facts = translated_table(cfg)
    assert facts["potentials"][0] == 0.0 and facts["potentials"][4] == pytest.approx(200.0)
    assert table.failure_penalty == 0.0 and facts["terminal_potential"] == "zero" and table.gamma == 1.0
    default, facts = translated_table(
        load_config(RECIPES / "config_ppo_ant.yaml", ["env.name=SparseHalfCheetah"], VARIANTS)
    )
    assert facts["terminal_potential"] == "keep" and default.failure_penalty == 100.0


def test_summarize_results_reports_first_success_and_later_drops(tmp_path):
    def row(frames, success, seed=0, variant="dqn"):
        return {"task": "NChain-9", "variant": variant, "seed": seed, "frames": frames,
                "eval_success_rate": success, "eval_return": success * 0.9}

    rows = [row(1000, 0.0), row(2000, 0.6), row(3000, 0.9), row(4000, 0.2), row(5000, 1.0),
            row(1000, 0.0, seed=1), row(2000, 0.0, seed=1), row(1000, 1.0, variant="other")]
    path = tmp_path / "results.json"
    path.write_text(json.dumps(rows), encoding="utf-8")
    out = subprocess.run(
        [
            sys.executable, str(RECIPES / "summarize_results.py"), "--results", str(path), "--task", "NChain-9",
            "--variant", "dqn",
        ],
        capture_output=True, text=True, timeout=60,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[2] == "| dqn | 0 | 5,000 | 2,000 | 3,000 | 0.2 | 0.67 | 1.0 | 0.9 | 1.0 (5,000) |"
    assert lines[3] == "| dqn | 1 | 2,000 | never | never | — | — | 0.0 | 0 | 0.0 |"
    assert len(lines) == 4  # the other variant is left out
    missing = subprocess.run(
        [sys.executable, str(RECIPES / "summarize_results.py"), "--results", str(path), "--task", "Nope"],
        capture_output=True, text=True, timeout=60,
    )
    assert missing.returncode != 0 and "no rows for task 'Nope'" in missing.stderr


def test_plot_scalars_summarises_csv_logs(tmp_path, monkeypatch):
    """The last-quarter mean and the smoothing are computed from the CSV logger's files; a missing scalar is named."""
    for name, values in {"run-a": [0.0] * 6 + [1.0, 0.5], "run-b": [0.2] * 4}.items():
        scalars = tmp_path / name / name / "scalars" / "train"
        scalars.mkdir(parents=True)
        (scalars / "success_rate.csv").write_text("".join(f"{1024 * (i + 1)},{v}\n" for i, v in enumerate(values)))
    out = tmp_path / "plot.png"
    args = [
        sys.executable,
        str(RECIPES / "plot_scalars.py"),
        str(tmp_path / "run-a"),
        str(tmp_path / "run-b"),
        "-o",
        str(out),
    ]
    result = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "run-a: train/success_rate last-quarter mean 0.750" in result.stdout  # mean of the last 2 of 8 points
    assert "run-b: train/success_rate last-quarter mean 0.200" in result.stdout
    assert out.stat().st_size > 0
    missing = subprocess.run([*args[:3], "--scalar", "eval/nope"], capture_output=True, text=True, timeout=120)
    assert missing.returncode != 0 and "has no scalar 'eval/nope'" in missing.stderr

    monkeypatch.syspath_prepend(str(RECIPES))  # undone after the test
    from plot_scalars import last_quarter_mean, smooth

    assert smooth([0.0, 1.0, 2.0, 3.0], 2) == [0.0, 0.5, 1.5, 2.5]
    assert last_quarter_mean([1.0, 2.0, 3.0]) == 3.0


def test_ppo_ant_stops_with_a_checkpoint_on_sigterm(tmp_path):
    """SIGTERM to the recipe (two collector worker processes, as shipped): it checkpoints the batch it is on,
    shuts its workers down and exits 0, saying how to resume."""
    import signal
    import time

    import torch

    total = 512 * 400
    args = ["variant=ppo", f"logger.dir={tmp_path}", *TINY, f"collector.total_frames={total}", "env.num_envs=4"]
    run = tmp_path / "SparseAnt-ppo-s0"
    with open(tmp_path / "out.txt", "w") as out:
        command = [sys.executable, str(RECIPES / "ppo_ant.py"), *args]
        proc = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 300
        while not ((run / "results.jsonl").exists() and (run / "results.jsonl").read_text()):  # the first evaluation
            assert proc.poll() is None and time.monotonic() < deadline, (tmp_path / "out.txt").read_text()[-3000:]
            time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=300) == 0, (tmp_path / "out.txt").read_text()[-3000:]
    frames = torch.load(run / "checkpoint.pt", weights_only=False)["frames"]
    assert 512 <= frames < total and frames % 512 == 0
    checkpoint = run / "checkpoint.pt"
    stdout = (tmp_path / "out.txt").read_text()
    assert f"SIGTERM: stopped at {frames} of {total} frames; checkpoint: {checkpoint}; " in stdout
    assert f"to go on, rerun with checkpoint.resume={checkpoint}" in stdout
    assert all(json.loads(line)["frames"] <= frames for line in (run / "results.jsonl").read_text().splitlines())


def test_evaluation_table_lists_every_evaluation_of_a_run(tmp_path):
    """One row per logged eval metric, the last value per frame count (a resumed run's), the first >= 0.8 in bold;
    a missing run or an empty frame range is named."""

    def write(run: str, scalars: dict[str, list[tuple[int, float]]]) -> Path:
        for name, rows in scalars.items():
            path = tmp_path / run / run / "scalars" / f"{name}.csv"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text("".join(f"{f},{v}\n" for f, v in rows), encoding="utf-8")
        return tmp_path / run

    # frames 50 logged twice: the stopped run's value, then the resumed run's (the one to keep)
    a = write("SparseAnt-sac-s0", {
        "eval/success_rate": [(25, 0.0), (50, 0.3), (50, 0.9), (75, 1.0)],
        "eval/return": [(25, -1411.3), (50, 0.0), (50, 999.84), (75, -0.04)],
        "eval/final_rm_state": [(25, 1.0), (50, 8.0), (75, 8.96)],
        "eval/steps": [(25, 40.0), (50, 212.6), (75, 1000.0)],
        "train/success_rate": [(1, 0.5)],
    })  # fmt: skip
    b = write("SparseAnt-sac-s1", {"eval/success_rate": [(25, 0.0), (50, 0.0), (75, 0.0)]})

    def table(*args: str) -> subprocess.CompletedProcess:
        command = [sys.executable, str(RECIPES / "evaluation_table.py"), *args]
        return subprocess.run(command, capture_output=True, text=True, timeout=60)

    one = table(str(a), "--states", "9")
    assert one.returncode == 0, one.stderr
    assert one.stdout.splitlines() == [
        "| | evaluations |",
        "|---|---|",
        "| deterministic success | 0.0 / **0.9** / 1.0 |",
        "| evaluation return | −1,411 / 1,000 / 0.0 |",
        "| mean final RM state (of 9) | 1.0 / 8.0 / 9.0 |",
        "| mean deterministic episode steps | 40 / 213 / 1,000 |",
    ]
    both = table(str(a), str(b), "--to", "50")
    assert both.returncode == 0, both.stderr
    lines = both.stdout.splitlines()
    assert lines[:3] == ["| seed | | evaluations |", "|---:|---|---|", "| 0 | deterministic success | 0.0 / **0.9** |"]
    assert lines[-1] == "| 1 | deterministic success | 0.0 at all 2 |"

    empty = table(str(a), "--from", "100")
    assert empty.returncode != 0 and f"run {str(a)!r} has no evaluation between 100 and" in empty.stderr
    missing = table(str(tmp_path / "nope-s0"))
    assert missing.returncode != 0 and "has no scalar 'eval/success_rate'" in missing.stderr
    unnamed = table(str(a), str(write("other", {"eval/success_rate": [(25, 0.0)]})))
    assert unnamed.returncode != 0 and "run folder 'other' does not end in -s<seed>" in unnamed.stderr
