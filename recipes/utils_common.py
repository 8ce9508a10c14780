"""What every recipe shares: the YAML config with overrides, the logger, results rows, checkpoints."""

from __future__ import annotations

import datetime
import json
import math
import os
import re
import shutil
import signal
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
import tqdm
import yaml
from omegaconf import DictConfig, ListConfig, OmegaConf
from plot_results import plot_runs
from tensordict import TensorDict
from torchrl.collectors import Collector, MultiSyncCollector, RayWeightUpdater
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.envs import CatTensors
from torchrl.record.loggers import get_logger
from torchrl.weight_update import SharedMemWeightSyncScheme

from torchrl_nrt import RewardMachine
from torchrl_nrt.replay import CounterfactualReplayBuffer
from torchrl_nrt.rm.reward_table import RewardTable

Config = DictConfig  # a recipe's configuration: attribute access (``cfg.env.name``), struct mode (no new keys)

SHARED = Path(__file__).resolve().parent / "config_shared.yaml"
STOP_SIGNALS = (signal.SIGTERM, signal.SIGUSR1)  # a scheduler's "stop soon": checkpoint at the batch's end, then stop


def load_config(path: Path, overrides: Sequence[str], variants: Sequence[str]) -> Config:
    """``config_shared.yaml``, the recipe's YAML at ``path`` on top, its ``tasks`` block for the env, then overrides.

    Merged with OmegaConf; values on the command line are read as YAML scalars (``null``, ``1e-3``,
    ``[64,64]``). A recipe's YAML may hold a ``tasks`` section of per-task settings (``tasks.<env
    name>.<section>.<key>: value``); those of ``env.name`` (as the overrides set it) are set over the
    file's values, and the command line's ``section.key=value`` overrides still win. The result is in
    struct mode: reading or setting a key that does not exist raises.

    Raises:
        SystemExit: naming the override (or the file and its ``tasks`` entry), for an unknown key, a
            malformed override, a value of another type than the key's (a whole number where a number is
            expected is fine; ``null`` is allowed everywhere), a variant not in ``variants``, fewer than 1
            evaluation episode, or ``eval.only`` without a checkpoint.
    """
    cfg = OmegaConf.merge(OmegaConf.load(SHARED), OmegaConf.load(path))
    OmegaConf.set_struct(cfg, True)
    parsed = []
    for item in overrides:
        if "=" not in item:
            raise SystemExit(f"override {item!r} is not key=value")
        dotted, raw = item.split("=", 1)
        parsed.append((dotted, yaml_scalar(raw), f"override {item!r}"))
    # the file, then the task's settings (for env.name as the command line sets it), then the command line
    name = cfg.env.name if "env" in cfg else None
    name = next((value for dotted, value, _ in reversed(parsed) if dotted == "env.name"), name)
    tasks = cfg.get("tasks") or {}
    if isinstance(name, str) and name in tasks:
        for dotted, value in _dotted(OmegaConf.to_container(tasks[name])):
            _set(cfg, dotted, value, f"{Path(path).name}: tasks.{name}.{dotted}")
    for dotted, value, label in parsed:
        _set(cfg, dotted, value, label)
    if cfg.variant not in variants:
        raise SystemExit(f"variant must be one of {tuple(variants)!r}, got {cfg.variant!r}")
    if not isinstance(cfg.eval.episodes, int) or cfg.eval.episodes < 1:
        raise SystemExit(f"eval.episodes must be a whole number of at least 1, got {cfg.eval.episodes!r}")
    if cfg.eval.get("only") and not cfg.checkpoint.resume:
        raise SystemExit("eval.only=true evaluates a saved policy: give its checkpoint as checkpoint.resume=PATH")
    return cfg


#: a number in exponent notation without a decimal point (YAML 1.2 reads it as a float, PyYAML's YAML 1.1 as a string)
_EXPONENT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def yaml_scalar(raw: str) -> Any:
    """A command-line value read as YAML, with ``1e-3``-style numbers read as floats (as YAML 1.2 reads them).

    Example:
        >>> yaml_scalar("1e-3"), yaml_scalar("[64,64]"), yaml_scalar("null"), yaml_scalar("e5")
        (0.001, [64, 64], None, 'e5')
    """
    value = yaml.safe_load(raw)
    return float(value) if isinstance(value, str) and _EXPONENT.fullmatch(value.strip()) else value


def _set(cfg: Config, dotted: str, value: Any, label: str) -> None:
    """Sets the existing key ``dotted`` of ``cfg`` to ``value``; a ``SystemExit`` starting with ``label`` otherwise."""
    *parents, leaf = dotted.split(".")
    node = cfg
    for depth, part in enumerate(parents):
        if not isinstance(node.get(part), DictConfig):
            where = ".".join(parents[:depth]) or "the top level"
            raise SystemExit(f"{label}: unknown section {part!r} (sections of {where}: {_sections(node)!r})")
        node = node[part]
    if leaf not in node:
        raise SystemExit(f"{label}: unknown key {leaf!r} (known: {sorted(node)!r})")
    if not _same_kind(node[leaf], value):
        raise SystemExit(f"{label}: {dotted} takes {_kind(node[leaf])}, got {_kind(value)} {value!r}")
    node[leaf] = value


def _dotted(tree: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """``{"model": {"hidden": [64]}}`` as ``[("model.hidden", [64])]``: the leaves of a nested mapping."""
    pairs = []
    for key, value in tree.items():
        if isinstance(value, dict):
            pairs.extend(_dotted(value, f"{prefix}{key}."))
        else:
            pairs.append((f"{prefix}{key}", value))
    return pairs


def _sections(node: DictConfig) -> list[str]:
    return sorted(k for k, v in node.items() if isinstance(v, DictConfig))


def _kind(value: Any) -> str:
    """The kind of a config value, as an override's error names it."""
    if isinstance(value, bool):
        return "true/false"
    if isinstance(value, int):
        return "a whole number"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, ListConfig)):
        return "a list"
    if isinstance(value, (dict, DictConfig)):
        return "a section"
    return "null" if value is None else type(value).__name__


def _same_kind(old: Any, new: Any) -> bool:
    """Whether ``new`` may replace ``old``: same kind, a whole number for a number, or null on either side."""
    if old is None or new is None:
        return True
    if isinstance(old, float) and isinstance(new, int) and not isinstance(new, bool):  # bool is an int, never a float
        return True
    return _kind(old) == _kind(new)


def setup_torch(cfg: Config) -> None:
    """Seeds torch with ``seed`` and sets its intra-op threads to ``threads`` (torch's own default when null)."""
    torch.manual_seed(cfg.seed)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)


def compile_enabled(cfg: Config) -> bool:
    """``compile``, unless no C++ compiler is on ``PATH`` (torch.compile builds C++ for the CPU): then ``False``,
    said once."""
    if not cfg.compile:
        return False
    if any(shutil.which(name) for name in (os.environ.get("CXX", "g++"), "c++", "clang++")):
        return True
    print(
        "compile=true: torch.compile needs a C++ compiler on PATH (none found, set CXX or install g++); "
        "training eagerly"
    )
    return False


class Progress:
    """What a run tells the user: where its files go, and at each evaluation the frames, speed and time left.

    Args:
        total_frames: the run's frame budget.
        start_frames: frames already done (a resumed run).
        files: names and paths printed once at the start (results, curve, checkpoint).
    """

    def __init__(self, total_frames: int, start_frames: int, files: dict[str, Path]) -> None:
        self.total, self.start_frames, self.started = total_frames, start_frames, time.time()
        for name, path in files.items():
            print(f"{name}: {path}", flush=True)

    def fps(self, frames: int) -> float:
        """Frames per second since the start of training."""
        return (frames - self.start_frames) / max(time.time() - self.started, 1e-6)

    def elapsed(self) -> float:
        """Wall seconds since the start of training."""
        return time.time() - self.started

    def line(self, frames: int, metrics: dict[str, float]) -> str:
        """One line: frames done, frames/s, the time left at that speed, and the success rates in ``metrics``."""
        fps = self.fps(frames)
        left = datetime.timedelta(seconds=round(max(self.total - frames, 0) / max(fps, 1e-6)))
        parts = [f"{frames}/{self.total} frames", f"{fps:.0f} frames/s", f"time left {left}"]
        for key, name in (("eval/success_rate", "eval success"), ("train/success_rate", "train success")):
            if key in metrics:
                parts.append(f"{name} {metrics[key]:.2f}")
        return ", ".join(parts)


class RunRecord:
    """What a training run writes: results rows, logged metrics, checkpoints, the curve and its last lines.

    Created once the models exist (after :func:`resume`). It holds the run's schedule: each batch of the
    recipe's loop adds :meth:`timing` to its metrics, evaluates when :meth:`evaluation_due` says so
    (then :meth:`evaluated`), and ends with :meth:`batch_done` (the checkpoint when due, the logger,
    the progress bar); after the loop, :meth:`finish` takes the final evaluation, or :meth:`stopped`
    writes the checkpoint to resume from.

    From its creation to :meth:`finish` or :meth:`stopped`, ``SIGTERM`` and ``SIGUSR1`` (what a
    scheduler sends before it ends a job, e.g. SLURM's ``--signal``) set :attr:`stop_signal`
    instead of ending the process: the recipe's loop leaves at the end of the batch it is on and
    calls :meth:`stopped`, which writes the checkpoint to resume from. A second such signal ends
    the process at once (the handlers found before are restored first). Run from another thread
    than the main one, the recipe leaves the signals as they are.

    Args:
        cfg: the recipe's configuration.
        run_dir, exp_name: from :func:`make_run_dir`.
        frames: frames already done (a resumed run keeps its results rows up to them and appends).
        state: the modules saved in a checkpoint (loss, optimiser, exploration).
        buffer: the replay buffer, saved with the checkpoints (``None``: not saved).
        first_eval: frames of the first evaluation (``None``: the first multiple of ``eval.interval``);
            the later ones come every ``eval.interval`` frames, counted from frame 0.
    """

    def __init__(
        self,
        cfg: Config,
        run_dir: Path,
        exp_name: str,
        frames: int,
        state: dict[str, Any],
        buffer: ReplayBuffer | None = None,
        first_eval: int | None = None,
    ) -> None:
        self.cfg, self.run_dir, self.exp_name, self.state, self.buffer = cfg, run_dir, exp_name, state, buffer
        self.logger = make_logger(cfg, run_dir, exp_name)
        self.results = results_file(run_dir, resumed_at=frames if cfg.checkpoint.resume else None)
        self.curve = run_dir / "learning_curve.png"
        files = {"results": self.results, "curve": self.curve, "checkpoint": run_dir / "checkpoint.pt"}
        self.progress = Progress(cfg.collector.total_frames, frames, files)
        early = first_eval is not None and frames < first_eval
        self.next_eval = first_eval if early else next_multiple(frames, cfg.eval.interval)
        self.next_checkpoint = next_multiple(frames, cfg.checkpoint.every)
        self.bar = tqdm.tqdm(total=cfg.collector.total_frames, initial=frames, desc=exp_name, mininterval=5.0)
        self.stop_signal: int | None = None  # the stop signal received, if one was
        in_main = threading.current_thread() is threading.main_thread()  # Python handles signals only there
        self._handlers = {sig: signal.signal(sig, self._request_stop) for sig in STOP_SIGNALS} if in_main else {}

    def _request_stop(self, signum: int, frame: Any) -> None:
        """The stop signals' handler: the first one is kept in :attr:`stop_signal`, a second ends the process."""
        if self.stop_signal is not None:
            self._restore_handlers()
            signal.raise_signal(signum)
            return
        self.stop_signal = signum
        tqdm.tqdm.write(f"{signal.Signals(signum).name}: stopping with a checkpoint at the end of this batch")

    def _restore_handlers(self) -> None:
        """Puts back the stop signals' handlers found at creation."""
        for sig, handler in self._handlers.items():
            signal.signal(sig, handler)

    def timing(self, frames: int) -> dict[str, float]:
        """``time/fps`` and ``time/elapsed`` at ``frames``, for the batch's metrics."""
        return {"time/fps": self.progress.fps(frames), "time/elapsed": self.progress.elapsed()}

    def evaluation_due(self, frames: int) -> bool:
        """Whether the loop evaluates after ``frames`` (then the next one is scheduled).

        Never at ``collector.total_frames`` or after: the final evaluation follows the loop (:meth:`finish`).
        """
        if not self.next_eval <= frames < self.cfg.collector.total_frames:
            return False
        self.next_eval = next_multiple(frames, self.cfg.eval.interval)
        return True

    def batch_done(self, frames: int, batch_frames: int, metrics: dict[str, float], **shown: Any) -> bool:
        """A batch's end: the checkpoint when one is due, ``metrics`` to the logger, the progress bar.

        Args:
            frames: frames done, this batch's ``batch_frames`` included.
            batch_frames: the batch's frames (the bar's step).
            metrics: the batch's metrics (those of an evaluation included).
            **shown: values the bar shows after the batch's training return (``train/episode_reward``,
                when an episode ended) and ``success`` (the last evaluation's ``eval/success_rate``).

        Returns:
            ``True`` when a stop signal came (:attr:`stop_signal`): the loop leaves and calls :meth:`stopped`.
        """
        if frames >= self.next_checkpoint:
            self.checkpoint(frames)
            self.next_checkpoint = next_multiple(frames, self.cfg.checkpoint.every)
        self.log(metrics, frames)
        returns = {"ret": metrics["train/episode_reward"]} if "train/episode_reward" in metrics else {}
        self.bar.set_postfix(**returns, success=metrics.get("eval/success_rate", "-"), **shown, refresh=False)
        self.bar.update(batch_frames)
        return self.stop_signal is not None

    def evaluated(self, frames: int, metrics: dict[str, float], *, echo: bool = True) -> None:
        """Appends the results row of an evaluation in ``metrics`` (and prints the progress line)."""
        append_result(self.results, result_row(self.cfg, frames, metrics))
        if echo:
            tqdm.tqdm.write(self.progress.line(frames, metrics))

    def log(self, metrics: dict[str, float], frames: int) -> None:
        """Every metric to the logger (none configured: nothing)."""
        log_metrics(self.logger, metrics, frames)

    def checkpoint(self, frames: int) -> Path:
        """Saves ``state`` (and the buffer) to ``run_dir/checkpoint.pt``."""
        return save_checkpoint(self.run_dir, self.state, frames, self.buffer)

    def finish(self, frames: int, final: dict[str, float]) -> dict[str, float]:
        """The final evaluation's row, log entries and checkpoint, the curve, and what to read where."""
        self.bar.close()
        append_result(self.results, result_row(self.cfg, frames, final))
        self.log(final, frames)
        self.checkpoint(frames)
        plot_runs([self.results], self.curve, title=self.exp_name)
        self._restore_handlers()
        print(self.progress.line(frames, final))
        print(
            f"final: success {final['eval/success_rate']:.2f}, return {final['eval/return']:.4g} after {frames} frames"
        )
        print(f"results: {self.results}; curve: {self.curve}")
        return final

    def stopped(self, frames: int) -> dict[str, float]:
        """After a stop signal: the checkpoint at ``frames``, the curve so far and how to resume; no final evaluation.

        Returns:
            An empty dict: the run has no final metrics.
        """
        self.bar.close()
        path = self.checkpoint(frames)
        if self.results.exists():
            plot_runs([self.results], self.curve, title=self.exp_name)
        self._restore_handlers()
        name = signal.Signals(self.stop_signal).name if self.stop_signal is not None else "stop"
        print(
            f"{name}: stopped at {frames} of {self.cfg.collector.total_frames} frames; checkpoint: {path}; "
            f"to go on, rerun with checkpoint.resume={path}"
        )
        return {}


def resume(cfg: Config, state: dict[str, Any], buffer: ReplayBuffer | None = None) -> int:
    """Restores ``state`` (and ``buffer``) from ``checkpoint.resume`` if set; the frames done (0 for a fresh run).

    Raises:
        SystemExit: the checkpoint already holds ``collector.total_frames`` frames or more and
            ``eval.only`` is off (training on would run past the budget).
    """
    if not cfg.checkpoint.resume:
        return 0
    frames, restored = load_checkpoint(cfg.checkpoint.resume, state, buffer)
    if frames >= cfg.collector.total_frames and not cfg.eval.only:
        raise SystemExit(
            f"checkpoint.resume={cfg.checkpoint.resume} is at {frames} frames, collector.total_frames="
            f"{cfg.collector.total_frames}: nothing left to train "
            "(raise collector.total_frames, or evaluate it with eval.only=true)"
        )
    held = f" (buffer {'restored' if restored else 'empty'})" if buffer is not None else ""
    print(f"resumed from {cfg.checkpoint.resume} at {frames} frames{held}")
    return frames


def next_multiple(frames: int, every: int) -> int | float:
    """The first multiple of ``every`` after ``frames``: when a recipe next evaluates or checkpoints.

    The schedule counts from frame 0, so a run resumed from a checkpoint taken between two
    evaluations (a stop on ``SIGTERM``) evaluates and checkpoints on the same frames as an
    uninterrupted one. ``every=0`` gives ``math.inf``: never (``checkpoint.every=0``).

    Examples:
        >>> next_multiple(0, 25000), next_multiple(178000, 25000), next_multiple(200000, 25000)
        (25000, 200000, 225000)
        >>> next_multiple(178000, 0)
        inf
    """
    return (frames // every + 1) * every if every else math.inf


def append_result(path: Path, row: dict[str, Any]) -> None:
    """Appends one evaluation row (JSON lines) to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", encoding="utf-8") as f:
        f.write(json.dumps(row) + "\n")


def make_logger(cfg: Config, run_dir: Path, exp_name: str) -> Any:
    """A TorchRL logger (``logger.backend``: wandb offline, csv, tensorboard; ``""``: none) with the config logged."""
    if not cfg.logger.backend:
        return None
    kwargs = {}
    if cfg.logger.backend == "wandb":  # offline: no account, no network
        kwargs["wandb_kwargs"] = {"mode": "offline", "project": cfg.logger.project}
    logger = get_logger(cfg.logger.backend, logger_name=str(run_dir), experiment_name=exp_name, **kwargs)
    logger.log_hparams(OmegaConf.to_container(cfg, resolve=True))
    return logger


def log_metrics(logger: Any, metrics: dict[str, float], frames: int) -> None:
    """Every metric to ``logger`` (``None``: no logger) at step ``frames``."""
    if logger is not None:
        for key, value in metrics.items():
            logger.log_scalar(key, value, step=frames)


def make_run_dir(cfg: Config) -> tuple[str, Path]:
    """The experiment name (``logger.exp_name``, or ``<env>-<variant>[-<tag>]-s<seed>``) and its folder, created."""
    tag = f"-{cfg.logger.tag}" if cfg.logger.tag else ""
    exp_name = cfg.logger.exp_name or f"{cfg.env.name}-{cfg.variant}{tag}-s{cfg.seed}"
    run_dir = Path(cfg.logger.dir) / exp_name
    run_dir.mkdir(parents=True, exist_ok=True)
    return exp_name, run_dir


def result_row(cfg: Config, frames: int, metrics: dict[str, float]) -> dict[str, Any]:
    """One evaluation row of ``results.jsonl`` (the keys of ``ppo_ant.py``'s rows)."""
    return {
        "task": cfg.env.name,
        "variant": f"{cfg.variant}/{cfg.logger.tag}" if cfg.logger.tag else cfg.variant,
        "seed": cfg.seed,
        "frames": frames,
        "eval_success_rate": metrics["eval/success_rate"],
        "eval_return": metrics["eval/return"],
    }


def evaluate_checkpoint(
    cfg: Config, run_dir: Path, frames: int, evaluate: Callable[[], dict[str, float]]
) -> dict[str, Any]:
    """``eval.only``: ``evaluate()`` on the policy restored from ``checkpoint.resume``, without training.

    The metrics, with the checkpoint's path and frames, are printed as one JSON line and written to
    ``run_dir/evaluation.json``; ``results.jsonl`` is left as it is.
    """
    report = {"checkpoint": str(cfg.checkpoint.resume), "frames": frames, **evaluate()}
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "evaluation.json").write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    print(json.dumps(report))
    return report


def save_checkpoint(
    run_dir: Path,
    modules: dict[str, Any],
    frames: int,
    buffer: ReplayBuffer | None = None,
) -> Path:
    """Saves the state dicts of ``modules`` (loss, optimiser, exploration), the frames and, optionally, the buffer."""
    path = run_dir / "checkpoint.pt"
    state: dict[str, Any] = {name: module.state_dict() for name, module in modules.items()}
    state["frames"] = frames
    if buffer is not None:
        state["buffer"] = buffer.state_dict()
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    tmp.replace(path)  # never a half-written checkpoint
    return path


def functional_keys_renamed(module: Any, saved: dict[str, Any]) -> dict[str, Any]:
    """``saved`` with a functional TorchRL loss's ``<net>_params.<name>`` keys renamed ``<net>.<name>`` where
    ``module`` has those.

    A loss built with ``functional=False`` holds ``<net>.<name>``; keys ``module`` already has, and a
    ``saved`` whose keys all match, are returned as they are.

    Example:
        >>> loss = torch.nn.Module()
        >>> loss.actor_network = torch.nn.Linear(1, 1)
        >>> sorted(functional_keys_renamed(loss, {"actor_network_params.weight": 0, "actor_network_params.bias": 1}))
        ['actor_network.bias', 'actor_network.weight']
    """
    if not isinstance(module, torch.nn.Module):
        return saved
    expected = module.state_dict().keys()
    if all(key in expected for key in saved):
        return saved
    renamed = {}
    for key, value in saved.items():
        head, _, rest = key.partition(".")
        plain = f"{head.removesuffix('_params')}.{rest}"
        renamed[plain if key not in expected and head.endswith("_params") and plain in expected else key] = value
    return renamed


def load_checkpoint(path: str | Path, modules: dict[str, Any], buffer: ReplayBuffer | None = None) -> tuple[int, bool]:
    """Restores ``modules`` (and ``buffer`` if the checkpoint holds one); returns the frames and whether it did."""
    state = torch.load(path, weights_only=False)
    missing = [name for name in modules if name not in state]
    if missing:
        held = sorted(key for key in state if key not in ("frames", "buffer"))
        raise KeyError(
            f"checkpoint {path} holds no {', '.join(map(repr, missing))} state (it holds "
            f"{', '.join(map(repr, held))}): it was written by a run with other options (e.g. eval.actor_ema)"
        )
    for name, module in modules.items():
        module.load_state_dict(functional_keys_renamed(module, state[name]))
    restored = buffer is not None and "buffer" in state
    if restored:
        buffer.load_state_dict(state["buffer"])
    return state["frames"], restored


class WorkerCollector(MultiSyncCollector):
    """TorchRL's ``MultiSyncCollector`` whose ``shutdown`` also stops its policy weight-sync scheme.

    TorchRL 0.14.1 stops the scheme only from its ``__del__``, which puts a message on a
    multiprocessing queue during garbage collection and can hang the process there; this
    collector hands the scheme in through the public ``weight_sync_schemes`` argument and stops
    it with the workers (docs/torchrl_api.md).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.policy_scheme = SharedMemWeightSyncScheme()
        super().__init__(*args, weight_sync_schemes={"policy": self.policy_scheme}, **kwargs)

    def shutdown(self, *args: Any, **kwargs: Any) -> None:
        """Stops the workers, then the weight-sync scheme."""
        try:
            super().shutdown(*args, **kwargs)
        finally:
            self.policy_scheme.shutdown()


def make_collector(
    cfg: Config, make_env: Any, env: Any, policy: Any, *, compile_policy: bool = False, **kwargs: Any
) -> Any:
    """The collector of ``collector.backend``.

    ``local``: a ``Collector`` on ``env``, or a ``MultiSyncCollector`` of ``collector.num_workers``
    envs from ``make_env``, seeded ``seed``, ``seed + 1``, ... by TorchRL's ``set_seed`` (one seed
    per env copy, so no two workers replay the same resets); ``compile_policy`` runs the policy
    through ``torch.compile`` there; both trust the policy (``trust_policy``), the one-process
    collector writes no trajectory ids. ``ray``: TorchRL's ``RayCollector`` with ``num_workers`` remote
    collectors, each building its env (transforms included) from ``make_env``; batches are
    ``[num_workers, frames_per_batch / num_workers]``.
    """
    if cfg.collector.backend == "ray":
        return make_ray_collector(cfg, make_env, policy, **kwargs)
    if cfg.collector.backend != "local":
        raise SystemExit(f"collector.backend must be 'local' or 'ray', got {cfg.collector.backend!r}")
    if compile_policy:
        kwargs["compile_policy"] = True
    kwargs["trust_policy"] = True  # the recipes' policies match the env's specs: no per-step output checks
    if cfg.collector.num_workers > 1:
        collector = WorkerCollector([make_env] * cfg.collector.num_workers, policy, **kwargs)
        collector.set_seed(cfg.seed)
        return collector
    # no ("collector", "traj_ids"): nothing reads them (MultiSyncCollector has no such switch)
    return Collector(env, policy, auto_register_policy_transforms=False, track_traj_ids=False, **kwargs)


def copies_per_worker(cfg: Config) -> int:
    """``env.num_envs`` split over ``collector.num_workers`` processes: the copies each worker steps.

    Raises:
        SystemExit: naming both keys, when the copies do not split evenly.
    """
    workers = max(cfg.collector.num_workers, 1)
    if cfg.env.num_envs % workers:
        raise SystemExit(
            f"env.num_envs={cfg.env.num_envs} copies do not split over collector.num_workers={workers} workers"
        )
    return cfg.env.num_envs // workers


def make_ray_collector(cfg: Config, make_env: Any, policy: Any, **kwargs: Any) -> Any:
    """A synchronous ``RayCollector`` on a local Ray cluster (or ``collector.ray_address``)."""
    try:
        from torchrl.collectors.distributed import RayCollector
    except ImportError as err:  # pragma: no cover - depends on the install
        raise SystemExit("collector.backend=ray needs Ray: pip install 'torchrl-nrt[ray]'") from err
    workers = max(cfg.collector.num_workers, 1)
    recipes = str(Path(__file__).resolve().parent)  # the workers unpickle the env factory from these modules
    init: dict[str, Any] = {"runtime_env": {"env_vars": {"PYTHONPATH": recipes}}}
    if cfg.collector.ray_address:
        init["address"] = cfg.collector.ray_address
    else:
        init.update(num_cpus=workers, include_dashboard=False)
    # Weights go through Ray's object store (TorchRL's RayWeightUpdater), not RayCollector's default
    # torch.distributed group (why: docs/benchmarks.md, "Collection on Ray").
    updater = _LateRayWeightUpdater(TensorDict.from_module(policy), remote_collectors=[])
    collector = RayCollector(
        [make_env] * workers,
        policy,
        collector_class=Collector,
        collector_kwargs={"auto_register_policy_transforms": False},
        num_collectors=workers,
        remote_configs={"num_cpus": 1},
        ray_init_config=init,
        sync=True,
        weight_updater=updater,
        **kwargs,
    )
    updater.remote_collectors = collector.remote_collectors
    return collector


class _LateRayWeightUpdater(RayWeightUpdater):
    """TorchRL's ``RayWeightUpdater``, told its remote collectors once the ``RayCollector`` made them."""

    def _skip_update(self, worker_id: int) -> bool:
        return False  # every update reaches every worker

    def _sync_weights_with_worker(self, worker_id: int, server_weights: Any) -> None:
        # queued on the worker's actor before its next batch: Ray runs one caller's calls in order
        self.remote_collectors[worker_id].update_policy_weights_.remote(policy_weights=server_weights)


def policy_observation() -> CatTensors:
    """A network input that sees the RM state: the observation and the RM state one-hot, concatenated."""
    return CatTensors(["observation", "rm_state_onehot"], "policy_observation", del_keys=False)


def replay_buffer(cfg: Config, rm: RewardMachine, table: RewardTable | None, *, crm: bool) -> TensorDictReplayBuffer:
    """The off-policy recipes' replay buffer of ``buffer.size``; with ``crm`` a :class:`CounterfactualReplayBuffer`.

    A counterfactual buffer draws ``buffer.batch_size`` stored steps, as the plain one does, and
    replays each from the machine's ``K`` non-terminal states (rebuilding ``policy_observation``): a
    gradient step sees ``K × buffer.batch_size`` rows (why stored steps and not rows out:
    docs/results/README.md, counterfactual experiences on NChain-9).
    """
    storage = LazyTensorStorage(cfg.buffer.size)
    if not crm:
        return TensorDictReplayBuffer(storage=storage, batch_size=cfg.buffer.batch_size)
    return CounterfactualReplayBuffer(
        rm, table, storage=storage, batch_size=cfg.buffer.batch_size, observation_transform=policy_observation()
    )


def results_file(run_dir: Path, resumed_at: int | None) -> Path:
    """``run_dir/results.jsonl``, emptied for a fresh run or cut back to a resumed run's checkpoint.

    A fresh run (``resumed_at=None``) starts an empty file. A run resumed from a checkpoint of
    ``resumed_at`` frames keeps the rows up to those frames and drops the later ones: they belong to
    the interrupted continuation, which the resumed run plays again.

    Example:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> _ = (folder / "results.jsonl").write_text(
        ...     "".join(json.dumps({"frames": f}) + "\\n" for f in (100, 200, 300)))
        >>> path = results_file(folder, resumed_at=200)
        results.jsonl: 1 row after the checkpoint's 200 frames dropped (the resumed run plays them again)
        >>> [json.loads(line)["frames"] for line in path.read_text().splitlines()]
        [100, 200]
    """
    path = run_dir / "results.jsonl"
    if not path.exists():
        return path
    if resumed_at is None:
        path.unlink()
        return path
    rows = [line for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    kept = [line for line in rows if json.loads(line)["frames"] <= resumed_at]
    dropped = len(rows) - len(kept)
    if dropped:
        path.write_text("".join(line + "\n" for line in kept), encoding="utf-8")
        noun = "row" if dropped == 1 else "rows"
        print(
            f"{path.name}: {dropped} {noun} after the checkpoint's {resumed_at} frames dropped "
            "(the resumed run plays them again)"
        )
    return path
