"""Training frames/s of the recipes against Stable-Baselines3 at identical hyperparameters, side by side.

Arms, each in its own process, one after another in the same run:

* **PPO**: ``recipes/ppo_ant.py`` on ``SparseAnt`` (and ``SparseHalfCheetah``) against SB3's ``PPO``
  on ``Ant-v5`` (``HalfCheetah-v5``): the same frames per update, epochs, mini-batch size, number of
  env copies, 64-64 tanh MLPs, one torch thread. The recipe runs its whole product (sparse reward,
  reward-machine stack, translated reward, observation normalisation); SB3 the plain task.
* **SAC**: ``recipes/sac_ant.py`` against SB3's ``SAC``: batch 256, one gradient step per frame,
  256-256 networks, one env, one thread.

Steady-state frames/s: frames between the end of the ``--skip``-th update and the last one, over the
wall time between them (no evaluation runs inside the window; compilation happens before it). The
recipe's times come from its CSV log (``time/elapsed``), SB3's from a callback. SB3 is an optional
extra (``pip install -e ".[bench]"``), never a dependency of the package. No assertion is made on
the timings.

Run (from the repository root)::

    python benchmarks/bench_training.py                          # PPO on both tasks, SAC on Ant
    python benchmarks/bench_training.py --arms ppo --tasks SparseAnt --ppo-frames 40960 --json out.json
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GYM_IDS = {"SparseAnt": "Ant-v5", "SparseHalfCheetah": "HalfCheetah-v5", "SparseHopper": "Hopper-v5"}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--arms", nargs="+", default=["ppo", "sac"], choices=["ppo", "sac"])
    parser.add_argument("--tasks", nargs="+", default=["SparseAnt", "SparseHalfCheetah"], help="PPO tasks")
    parser.add_argument("--sac-tasks", nargs="+", default=["SparseAnt"])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[8, 1], help="PPO env copies (one row each)")
    parser.add_argument(
        "--workers",
        type=int,
        nargs="+",
        default=[2, 1],
        help="PPO recipe collector processes, the env copies split over them (a row each; the recipe's default is 2)",
    )
    parser.add_argument("--ppo-frames", type=int, default=40960, help="PPO frames per arm (2,048 per update)")
    parser.add_argument("--sac-frames", type=int, default=4000, help="SAC frames per arm, after 1,000 random ones")
    parser.add_argument("--skip", type=int, default=2, help="PPO updates left out at the start")
    parser.add_argument(
        "--sac-skip", type=int, default=1, help="SAC thousands of frames left out after the random ones"
    )
    parser.add_argument("--no-compile", action="store_true", help="the recipe without torch.compile")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows to this file")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)  # one SB3 arm, run by this script
    parser.add_argument("--worker-args", default="{}", help=argparse.SUPPRESS)
    return parser.parse_args(argv)


def steady_fps(points: list[tuple[float, float]], skip: int) -> float:
    """Frames/s between point ``skip`` and the last of ``(frames, seconds)`` points."""
    if len(points) < skip + 2:
        raise SystemExit(f"{len(points)} timing points: too few to leave out {skip} and time the rest; run more frames")
    (f0, t0), (f1, t1) = points[skip], points[-1]
    return (f1 - f0) / (t1 - t0)


def read_elapsed(log_dir: Path) -> list[tuple[float, float]]:
    """The recipe's ``(frames, time/elapsed)`` points from its CSV logger."""
    files = list(log_dir.rglob("time/elapsed.csv"))
    if len(files) != 1:
        raise SystemExit(f"expected one time/elapsed.csv under {log_dir}, found {len(files)}")
    with files[0].open() as f:
        return [(float(frames), float(seconds)) for frames, seconds in csv.reader(f)]


def run(command: list[str]) -> str:
    result = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{result.stdout[-2000:]}\n{result.stderr[-4000:]}")
    return result.stdout


def recipe_ppo(task: str, num_envs: int, frames: int, skip: int, compile: bool, workers: int = 1) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        run([
            sys.executable, "recipes/ppo_ant.py",
            f"env.name={task}", f"env.num_envs={num_envs}", f"collector.num_workers={workers}",
            f"collector.total_frames={frames}", f"eval.first={10 * frames}", f"eval.interval={10 * frames}",
            "eval.episodes=1", "checkpoint.every=0", "logger.backend=csv", f"logger.dir={tmp}",
            f"compile={str(compile).lower()}",
        ])  # fmt: skip
        return steady_fps(read_elapsed(Path(tmp)), skip)


def recipe_sac(task: str, frames: int, skip: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        run([
            sys.executable, "recipes/sac_ant.py", f"env.name={task}", f"collector.total_frames={frames + 1000}",
            "collector.init_random_frames=1000",
            f"eval.interval={10 * frames}", "eval.episodes=1", "checkpoint.every=0", "logger.backend=csv",
            f"logger.dir={tmp}",
        ])  # fmt: skip
        points = [p for p in read_elapsed(Path(tmp)) if p[0] > 1000]
        return steady_fps(points, skip)


def sb3_worker(kind: str, args: dict) -> None:
    """One SB3 arm in this process; prints its ``(frames, seconds)`` points as JSON."""
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    points: list[tuple[float, float]] = []

    class Clock(BaseCallback):
        def _on_rollout_end(self) -> None:
            points.append((self.num_timesteps, time.perf_counter()))

        def _on_step(self) -> bool:
            if kind == "sac" and self.num_timesteps % 1000 == 0:
                points.append((self.num_timesteps, time.perf_counter()))
            return True

    if kind == "ppo":
        env = make_vec_env(args["env"], n_envs=args["num_envs"], seed=0)
        model = PPO(
            "MlpPolicy", env, n_steps=2048 // args["num_envs"], batch_size=64, n_epochs=10, learning_rate=3e-4,
            policy_kwargs={"net_arch": [64, 64], "activation_fn": torch.nn.Tanh}, device="cpu", seed=0,
        )  # fmt: skip
    else:
        env = make_vec_env(args["env"], n_envs=1, seed=0)
        model = SAC(
            "MlpPolicy", env, batch_size=256, train_freq=1, gradient_steps=1, learning_starts=1000,
            policy_kwargs={"net_arch": [256, 256]}, device="cpu", seed=0,
        )  # fmt: skip
    model.learn(args["frames"], callback=Clock())
    print(json.dumps(points if kind == "ppo" else [p for p in points if p[0] > 1000]))


def sb3(kind: str, **args) -> list[tuple[float, float]]:
    out = run([sys.executable, __file__, "--worker", kind, "--worker-args", json.dumps(args)])
    return json.loads(out.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.worker:
        sb3_worker(args.worker, json.loads(args.worker_args))
        return
    print(f"{platform.machine()}, {platform.python_version()}, one torch thread, each arm in its own process")
    rows = []
    if "ppo" in args.arms:
        for task in args.tasks:
            for n in args.num_envs:
                theirs = steady_fps(sb3("ppo", env=GYM_IDS[task], num_envs=n, frames=args.ppo_frames), args.skip)
                for w in (w for w in args.workers if n % w == 0):
                    ours = recipe_ppo(task, n, args.ppo_frames, args.skip, not args.no_compile, w)
                    rows.append(
                        {"algo": "PPO", "task": task, "num_envs": n, "workers": w, "recipe": ours, "sb3": theirs}
                    )
                    print(
                        f"PPO {task} x{n} in {w} process(es): recipe {ours:.0f} frames/s, SB3 {theirs:.0f} frames/s, "
                        f"ratio {ours / theirs:.2f}",
                        flush=True,
                    )
    if "sac" in args.arms:
        for task in args.sac_tasks:
            ours = recipe_sac(task, args.sac_frames, args.sac_skip)
            theirs = steady_fps(sb3("sac", env=GYM_IDS[task], frames=args.sac_frames + 1000), args.sac_skip)
            rows.append({"algo": "SAC", "task": task, "num_envs": 1, "workers": 1, "recipe": ours, "sb3": theirs})
            print(
                f"SAC {task} x1: recipe {ours:.0f} frames/s, SB3 {theirs:.0f} frames/s, ratio {ours / theirs:.2f}",
                flush=True,
            )
    print("\n| algo | task | env copies | recipe processes | recipe (frames/s) | SB3 (frames/s) | recipe / SB3 |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['algo']} | {r['task']} | {r['num_envs']} | {r['workers']} | {r['recipe']:.0f} | {r['sb3']:.0f} "
            f"| {r['recipe'] / r['sb3']:.2f} |"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
