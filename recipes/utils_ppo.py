"""Builders for the PPO recipes: config, translated reward, envs, models, evaluation, logging.

Kept small on purpose: `ppo_ant.py` reads top to bottom and calls these.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import AddStateIndependentNormalScale, NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import TensorSpec
from torchrl.envs import (
    ClipTransform,
    DoubleToFloat,
    ExplorationType,
    ObservationNorm,
    RewardSum,
    TransformedEnv,
    set_exploration_type,
)
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from utils_common import Config, policy_observation

from torchrl_nrt.envs import load_source, make_env, make_stacked_env, paired_source, task_machine
from torchrl_nrt.envs.cheetah_loop import loops
from torchrl_nrt.generation import load_generated
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.translation import match, translate
from torchrl_nrt.translation.artifact import SourceArtifact

OBS_CLIP = 10.0  # the standardised observation is clipped to +-OBS_CLIP (as SB3's VecNormalize and CleanRL do)
MIN_STD = 1e-6  # an observation entry whose standard deviation is below this keeps scale 1
OBS_NORMS = ("fixed", "running")  # model.obs_norm
SCALES = ("state", "independent")  # model.scale


def standard_scale(std: torch.Tensor) -> torch.Tensor:
    """The divisor that standardises an observation entry: its std, or 1 where the std is below ``MIN_STD``.

    An entry constant so far (e.g. a contact force that never fired) is not divided by a vanishing std,
    so that a later non-zero value stays of its own size.

    Examples:
        >>> standard_scale(torch.tensor([2.0, 0.0, 1e-9]))
        tensor([2., 1., 1.])
    """
    return torch.where(std < MIN_STD, torch.ones_like(std), std)


class RunningNorm(nn.Module):
    """Standardises the first ``width`` input features with running statistics (clipped to ``±clip``), passes the rest.

    The networks' first layer under ``model.obs_norm=running``: the env hands out the raw observation
    (followed, for the variants that see it, by the RM state one-hot, which is passed through), and
    the statistics are the module's buffers ``mean``, ``var`` and ``count``, so they travel with the
    policy's weights (the collector's weight update, checkpoints, the evaluation env's rollouts). They
    change only through :meth:`update`, which merges a batch's mean and variance into them (Chan et
    al.'s rule for combining two samples: the result equals the statistics of all samples seen, with
    the initial ones counted as ``count`` samples). Each entry is divided by :func:`standard_scale`
    of its std.

    Args:
        mean: initial mean of the ``width`` normalised features.
        std: initial standard deviation (same shape).
        count: how many samples the initial statistics stand for.
        clip: the standardised features are clipped to ``[-clip, clip]``.

    Examples:
        >>> norm = RunningNorm(torch.zeros(2), torch.ones(2), count=1)
        >>> norm.update(torch.tensor([[2.0, 4.0], [4.0, 8.0], [6.0, 12.0]]))
        >>> norm.mean, norm.count
        (tensor([3., 6.]), tensor(4.))
        >>> norm(torch.tensor([[3.0, 6.0, 1.0]]))  # the third feature (an RM one-hot entry) passes through
        tensor([[0., 0., 1.]])
    """

    def __init__(self, mean: torch.Tensor, std: torch.Tensor, count: float, clip: float = OBS_CLIP) -> None:
        super().__init__()
        self.register_buffer("mean", mean.detach().clone().float())
        self.register_buffer("var", std.detach().clone().float() ** 2)
        self.register_buffer("count", torch.tensor(float(count)))
        self.width = mean.shape[-1]
        self.clip = clip

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` with its first ``width`` features standardised and clipped."""
        z = ((x[..., : self.width] - self.mean) / standard_scale(self.var.sqrt())).clamp(-self.clip, self.clip)
        return torch.cat([z, x[..., self.width :]], -1) if x.shape[-1] > self.width else z

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merges the samples of ``x`` (any leading shape; its first ``width`` features) into the statistics."""
        x = x.reshape(-1, x.shape[-1])[:, : self.width].to(self.mean.dtype)
        n = x.shape[0]
        total = self.count + n
        delta = x.mean(0) - self.mean
        squares = self.var * self.count + x.var(0, unbiased=False) * n + delta**2 * self.count * n / total
        self.mean += delta * n / total
        self.var.copy_(squares / total)
        self.count.copy_(total)


class ReturnNorm(nn.Module):
    """Divides rewards by the running standard deviation of their discounted return (``loss.reward_norm``).

    Stable-Baselines3's ``VecNormalize(norm_reward=True)`` rule without its clipping: for each env
    copy (a row of the collected batch) the return ``g <- gamma * g + r`` runs over the batch's steps
    and on into the next batch (buffer ``returns``), set to 0 after every step that ends an episode;
    each batch's returns are merged into a one-feature :class:`RunningNorm` (from no samples), and
    the batch's rewards are divided by its std (:func:`standard_scale`). One positive factor on all
    rewards of a batch keeps the order of every policy's return, so the task is unchanged; a clip
    would not keep it (it would cap the goal's reward against the shaping). The buffers ride the
    checkpoint with the loss.

    Args:
        num_envs: env copies, the rows of a collected batch of shape ``[*rows, steps]``.
        gamma: the discount of the return.

    Examples:
        >>> norm = ReturnNorm(num_envs=1, gamma=0.5)
        >>> reward = torch.tensor([[[2.0], [2.0], [2.0]]])  # one copy, three steps
        >>> done = torch.tensor([[[False], [True], [False]]])
        >>> norm(reward, done).squeeze()  # returns 2, 3, 2 (0 after the second step's done): std sqrt(2/9)
        tensor([4.2426, 4.2426, 4.2426])
        >>> norm.returns, norm.stats.count
        (tensor([2.]), tensor(3.))
    """

    def __init__(self, num_envs: int, gamma: float) -> None:
        super().__init__()
        self.register_buffer("returns", torch.zeros(num_envs))
        self.stats = RunningNorm(torch.zeros(1), torch.ones(1), count=0)
        self.gamma = gamma

    @torch.no_grad()
    def forward(self, reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """``reward`` (shape ``[*rows, steps, 1]``) over the return std, after merging the batch's returns.

        Raises:
            ValueError: the batch's rows are not ``num_envs`` (naming both shapes).
        """
        steps = reward.shape[-2]
        rows = reward.reshape(-1, steps)
        if rows.shape[0] != self.returns.numel():
            raise ValueError(
                f"ReturnNorm holds returns for {self.returns.numel()} env copies, got a reward batch of shape "
                f"{tuple(reward.shape)} ({rows.shape[0]} rows of {steps} steps)"
            )
        ended = done.reshape(-1, steps)
        returns = torch.empty_like(rows)
        g = self.returns.to(rows.dtype)
        for t in range(steps):
            g = g * self.gamma + rows[:, t]
            returns[:, t] = g
            g = g.masked_fill(ended[:, t], 0.0)
        self.returns.copy_(g)
        self.stats.update(returns.reshape(-1, 1))
        return reward / self.std()

    def std(self) -> torch.Tensor:
        """The return std the rewards are divided by (:func:`standard_scale` of the statistics' std)."""
        return standard_scale(self.stats.var.sqrt())

    def scale(self) -> float:
        """The factor the last batch's rewards were multiplied by."""
        return float(1 / self.std())


def make_reward_norm(cfg: Config) -> ReturnNorm | None:
    """A :class:`ReturnNorm` for ``env.num_envs`` copies (1 without the key) under ``loss.reward_norm``, else None."""
    if not cfg.loss.reward_norm:
        return None
    return ReturnNorm(cfg.env.get("num_envs", 1), cfg.loss.gamma)


def training_reward(
    data: TensorDictBase, reward: torch.Tensor, cfg: Config, norm: ReturnNorm | None
) -> dict[str, float]:
    """Writes ``("next", "train_reward")``, the loss's reward: ``reward`` times ``loss.reward_scale``, then ``norm``.

    Returns the metrics to log: ``train/reward_norm_scale`` (the factor ``norm`` applied) with a
    ``norm``, else none.

    Examples:
        >>> from tensordict import TensorDict
        >>> from omegaconf import OmegaConf
        >>> data = TensorDict({("next", "done"): torch.zeros(1, 2, 1, dtype=torch.bool)}, [1, 2])
        >>> training_reward(data, torch.ones(1, 2, 1), OmegaConf.create({"loss": {"reward_scale": 0.5}}), None)
        {}
        >>> data["next", "train_reward"].squeeze()
        tensor([0.5000, 0.5000])
    """
    reward = reward * cfg.loss.reward_scale
    if norm is None:
        data["next", "train_reward"] = reward
        return {}
    data["next", "train_reward"] = norm(reward, data["next", "done"])
    return {"train/reward_norm_scale": norm.scale()}


def running_norm(actor: nn.Module) -> RunningNorm | None:
    """The actor's :class:`RunningNorm` (shared with its critic), or ``None`` under ``model.obs_norm=fixed``."""
    return next((m for m in actor.modules() if isinstance(m, RunningNorm)), None)


def uses_crm(variant: str) -> bool:
    """The ``*-crm`` variants (DQN, SAC) replay every sampled step from each RM state (counterfactual experiences)."""
    return variant.endswith("-crm")


def uses_rm_observation(variant: str) -> bool:
    """PPO-RM, PPO-NRT(RM+Reward) and the counterfactual (``*-crm``) variants see the RM state."""
    return variant in ("ppo-rm", "ppo-nrt-rm-reward") or uses_crm(variant)


def uses_translation(variant: str) -> bool:
    """The ``*-nrt-*`` variants of every recipe (PPO-NRT(Reward), PPO-NRT(RM+Reward), DQN/SAC-NRT and -NRT-CRM)
    train on the translated reward."""
    return "-nrt-" in variant


def target_machine(cfg: Config) -> tuple[RewardMachine, dict[str, Any] | None]:
    """The target's machine and labeler conditions: generated (``env.machine_dir``) or shipped (``None``)."""
    if cfg.env.machine_dir:
        return load_generated(cfg.env.machine_dir)
    return task_machine(cfg.env.name, **checkpoint_options(cfg)), None


def translated_table(cfg: Config) -> tuple[RewardTable, dict[str, Any]]:
    """The target's translated table from the source artifact (Eq. 7/9), and facts to log.

    ``nrt.source`` null takes the source the paper pairs with ``env.name`` (``torchrl_nrt.envs.paired_source``).
    """
    source = cfg.nrt.source or paired_source(cfg.env.name)
    artifact = SourceArtifact.load(source) if str(source).endswith(".json") else load_source(source)
    target = target_machine(cfg)[0]
    found = match(artifact.rm, target, approximate=cfg.nrt.approximate)
    nrt = cfg.nrt
    table = translate(
        artifact.potentials,
        found,
        target,
        gamma=nrt.gamma,
        scale=nrt.scale,
        shaping=nrt.shaping,
        fraction=nrt.fraction,
        failure=nrt.failure,
        terminal_potential=nrt.terminal_potential,
        agent_gamma=cfg.loss.gamma,
        source_gamma=artifact.gamma,
    )
    facts = {
        "match": found.to_json(),
        "gamma_R": table.gamma,
        "potentials": table.potentials.tolist(),
        "failure_penalty": table.failure_penalty,
        "terminal_potential": table.terminal_potential,
    }
    return table, facts


def maybe_translate(cfg: Config, used: bool) -> RewardTable | None:
    """The translated table when ``used`` (the variant trains on it), printing the match, γ_R and potentials."""
    if not used:
        return None
    table, facts = translated_table(cfg)
    print(f"match: {facts['match']['kind']} {facts['match']['state_map']}, γ_R = {facts['gamma_R']}")
    print(f"translated potentials: {[round(p, 4) for p in facts['potentials']]}, "
          f"failure penalty {facts['failure_penalty']}, terminal potential {facts['terminal_potential']!r}")
    return table


def checkpoint_options(cfg: Config) -> dict[str, Any]:
    """``{"checkpoints": (...)}`` when the config sets the sparse MuJoCo checkpoints (their count sets the machine),
    else ``{}``."""
    checkpoints = cfg.env.get("checkpoints")  # the chain and Sign configs have no such key
    return {} if checkpoints is None else {"checkpoints": tuple(checkpoints)}


def env_options(cfg: Config) -> dict[str, Any]:
    """The target env's options from the config."""
    options: dict[str, Any] = {"max_steps": cfg.env.max_steps}
    if not cfg.env.control_penalty:  # the default is the env's own (an env without the option takes no False)
        options["control_penalty"] = False
    if not cfg.env.get("contact_forces", True):  # SparseAnt's option (the configs of other envs have no such key)
        options["contact_forces"] = False
    options.update(checkpoint_options(cfg))
    if cfg.env.goal is not None:
        options["goal"] = cfg.env.goal
    return options


def make_target_env(
    cfg: Config,
    table: RewardTable | None,
    obs_stats: tuple[torch.Tensor, torch.Tensor] | None,
    seed: int,
    num_envs: int = 1,
) -> TransformedEnv:
    """The target env with the variant's transforms: the fused RM stack, normalised observation, RM observation.

    The observation is standardised with ``obs_stats`` and clipped to ``[-OBS_CLIP, OBS_CLIP]``;
    ``obs_stats=None`` leaves it raw (``model.obs_norm=running``: the networks standardise it).

    ``num_envs`` > 1 steps that many copies in one process (batch size ``[num_envs]``).
    """
    rm, conditions = target_machine(cfg)  # conditions: None for the shipped machine, else `nrt generate`'s
    one_hot = uses_rm_observation(cfg.variant)
    machine = {} if conditions is None else {"rm": rm, "conditions": conditions}
    # labels, RM state, "shaped_reward" = reward + δ (Eq. 3) and the one-hot state, in one transform
    options = env_options(cfg) | ({"num_envs": num_envs} if num_envs > 1 else {})
    crm = uses_crm(cfg.variant)  # a counterfactual buffer re-steps stored data: labels and the env's terminated
    env = make_stacked_env(
        cfg.env.name,
        table,
        one_hot=one_hot,
        write_labels=crm,
        write_env_terminated=crm,
        seed=seed,
        **machine,
        **options,
    )
    env.append_transform(DoubleToFloat(in_keys=["observation"]))
    if obs_stats is not None:
        norm = ObservationNorm(in_keys=["observation"], standard_normal=True)
        env.append_transform(norm)
        norm.loc, norm.scale = obs_stats[0].clone(), obs_stats[1].clone()
        env.append_transform(ClipTransform(in_keys=["observation"], low=-OBS_CLIP, high=OBS_CLIP))
    if one_hot:
        env.append_transform(policy_observation())
    env.append_transform(RewardSum(in_keys=["reward"], out_keys=["episode_reward"]))
    return env


def observation_norms(
    cfg: Config, seed: int, steps: int = 1000
) -> tuple[tuple[torch.Tensor, torch.Tensor] | None, RunningNorm | None]:
    """The env's fixed observation standardisation and the networks' running one, by ``model.obs_norm``.

    Both start from :func:`observation_stats` (``steps`` random-action steps on ``seed``): ``fixed``
    gives the statistics for :func:`make_target_env` and no module; ``running`` gives no env
    statistics (the env's observation stays raw) and a :class:`RunningNorm` for :func:`make_models`
    that counts the sample as ``steps`` observations, updated from every collected batch.

    Raises:
        SystemExit: ``model.obs_norm`` is neither ``fixed`` nor ``running``.
    """
    mode = cfg.model.get("obs_norm", "fixed")
    if mode not in OBS_NORMS:
        raise SystemExit(f"model.obs_norm must be one of {', '.join(OBS_NORMS)}, got {mode!r}")
    stats = observation_stats(cfg, seed, steps)
    return (None, RunningNorm(*stats, count=steps)) if mode == "running" else (stats, None)


def observation_stats(cfg: Config, seed: int, steps: int = 1000) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and scale of the observation under random actions, for a fixed normalisation shared by all envs.

    The scale is the sample's standard deviation through :func:`standard_scale` (an entry constant in
    the sample keeps scale 1).
    """
    env = make_env(cfg.env.name, seed=seed, rm_transforms=False, **env_options(cfg))
    env.append_transform(DoubleToFloat(in_keys=["observation"]))
    obs = env.rollout(steps, break_when_any_done=False)["next", "observation"]
    env.close()
    return obs.mean(0), standard_scale(obs.std(0))


def policy_key(cfg: Config) -> str:
    """The entry the networks read."""
    return "policy_observation" if uses_rm_observation(cfg.variant) else "observation"


def make_models(
    cfg: Config, env: TransformedEnv, norm: RunningNorm | None = None
) -> tuple[ProbabilisticActor, ValueOperator]:
    """Tanh-normal actor and value critic, MLPs with orthogonal init (as TorchRL's MuJoCo PPO recipe).

    The actor's scale before the tanh starts at ``model.default_scale``: with ``model.scale=state``
    the MLP outputs it (a biased softplus of its second half), with ``model.scale=independent`` it is
    one learned log-scale per action entry, whatever the state (TorchRL's
    ``AddStateIndependentNormalScale``, as Stable-Baselines3's and TorchRL's MuJoCo PPO policies).
    With ``norm`` (``model.obs_norm=running``) both networks begin with that one module, so the actor
    and the critic see the same standardised input.

    Raises:
        SystemExit: ``model.scale`` is neither ``state`` nor ``independent``.
    """
    key = policy_key(cfg)
    n_obs = env.observation_spec[key].shape[-1]
    action_spec = env.full_action_spec_unbatched["action"]  # unbatched: the same bounds for every env copy
    n_act = action_spec.shape[-1]
    hidden = list(cfg.model.hidden)
    scale = cfg.model.get("scale", "state")
    if scale not in SCALES:
        raise SystemExit(f"model.scale must be one of {', '.join(SCALES)}, got {scale!r}")
    if scale == "state":  # the MLP's outputs: the mean, then the scale
        outputs, head = 2 * n_act, NormalParamExtractor(scale_mapping=f"biased_softplus_{cfg.model.default_scale}")
    else:  # the MLP's outputs: the mean; the scale is the head's parameter
        outputs = n_act
        head = AddStateIndependentNormalScale(n_act, scale_mapping="exp", init_value=math.log(cfg.model.default_scale))
    actor_net = nn.Sequential(
        MLP(in_features=n_obs, out_features=outputs, num_cells=hidden, activation_class=nn.Tanh), head
    )
    critic_net = MLP(in_features=n_obs, out_features=1, num_cells=hidden, activation_class=nn.Tanh)
    for net, gain in ((actor_net, 1.0), (critic_net, 0.01)):
        for layer in net.modules():
            if isinstance(layer, nn.Linear):
                nn.init.orthogonal_(layer.weight, gain)
                layer.bias.data.zero_()
    if norm is not None:
        actor_net, critic_net = nn.Sequential(norm, *actor_net), nn.Sequential(norm, critic_net)
    actor = tanh_normal_actor(actor_net, key, action_spec, return_log_prob=True)
    critic = ValueOperator(critic_net, in_keys=[key])
    return actor, critic


def tanh_normal_actor(
    net: nn.Module, key: NestedKey, action_spec: TensorSpec, *, return_log_prob: bool
) -> ProbabilisticActor:
    """The actor drawing from ``TanhNormal(loc, scale, low, high)`` of ``action_spec``, ``(loc, scale) = net(key)``.

    ``return_log_prob`` writes the action's log-probability beside it (``action_log_prob``, what PPO's
    loss reads); SAC's loss draws its own actions and needs none.
    """
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=[key], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=return_log_prob,
    )


def make_ppo_loss(
    cfg: Config, actor: ProbabilisticActor, critic: ValueOperator, *, functional: bool = False
) -> tuple[ClipPPOLoss, GAE]:
    """``ClipPPOLoss`` and ``GAE`` of ``cfg.loss``, both reading the reward from ``("next", "train_reward")``.

    The recipes build the loss with ``functional=False``: it calls ``actor`` and ``critic`` with their
    own parameters (the same numbers as TorchRL's default ``functional=True``, which holds them in a
    ``TensorDictParams`` and swaps them into the modules on each call). Its state-dict keys are
    ``actor_network.*`` / ``critic_network.*``; :func:`utils_common.load_checkpoint` reads the
    functional loss's ``*_network_params.*`` keys too.

    The entropy term is computed only when ``loss.entropy_coeff`` is non-zero (a tanh-normal policy
    has no closed-form entropy: the loss would sample it on every mini-batch for nothing).

    Raises:
        SystemExit: ``loss.target_kl`` neither null nor a positive number; ``loss.ppo_epochs`` not a positive
            integer; ``loss.mini_batch_size`` not an integer from 1 to ``collector.frames_per_batch``.
    """
    epochs, size, frames = cfg.loss.ppo_epochs, cfg.loss.mini_batch_size, cfg.collector.frames_per_batch
    if epochs < 1:  # whole numbers both: utils_common.load_config keeps each key's kind
        raise SystemExit(f"loss.ppo_epochs must be a positive integer, got {epochs!r}")
    if not 1 <= size <= frames:
        raise SystemExit(
            f"loss.mini_batch_size must be an integer from 1 to collector.frames_per_batch ({frames}), got {size!r}"
        )
    target_kl = cfg.loss.target_kl
    if target_kl is not None and (
        isinstance(target_kl, bool) or not isinstance(target_kl, (int, float)) or target_kl <= 0
    ):
        raise SystemExit(f"loss.target_kl must be a positive number or null, got {target_kl!r}")
    advantage = GAE(gamma=cfg.loss.gamma, lmbda=cfg.loss.gae_lambda, value_network=critic, average_gae=False)
    loss_module = ClipPPOLoss(
        actor,
        critic,
        functional=functional,
        clip_epsilon=cfg.loss.clip_epsilon,
        entropy_bonus=cfg.loss.entropy_coeff != 0,
        entropy_coeff=cfg.loss.entropy_coeff,
        critic_coeff=cfg.loss.critic_coeff,
        loss_critic_type=cfg.loss.loss_critic_type,
        normalize_advantage=cfg.loss.normalize_advantage,
    )
    advantage.set_keys(reward="train_reward")
    loss_module.set_keys(reward="train_reward")
    return loss_module, advantage


def make_update(
    loss_module: ClipPPOLoss, optim: torch.optim.Optimizer, max_grad_norm: float, *, compile: bool = False
) -> Callable[[TensorDictBase], dict[str, torch.Tensor]]:
    """One gradient step on a mini-batch: the loss terms summed, backward, gradient-norm clipping, ``optim.step()``.

    With ``compile`` the loss module's forward goes through ``torch.compile`` (its backward is the
    compiled graph's backward); the sum, the clipping and the optimiser step stay eager, so changing
    the learning rate between steps costs no recompilation, and one compiled region (with one guard
    check) runs per step. The compiled region returns the loss's entries as a plain ``dict`` rather
    than a ``TensorDict`` (cheaper to rebuild on every call; why: docs/benchmarks.md). Compiled on the
    first mini-batch, again for a new mini-batch size. Returns the detached loss entries by key.
    """
    params = list(loss_module.parameters())

    def entries(batch: TensorDictBase) -> dict[str, torch.Tensor]:
        return dict(loss_module(batch).items())

    loss = torch.compile(entries) if compile else entries
    terms: list[str] = []  # the loss's "loss_*" keys, read from its first output

    def update(batch: TensorDictBase) -> dict[str, torch.Tensor]:
        optim.zero_grad(set_to_none=True)
        out = loss(batch)
        if not terms:
            terms.extend(key for key in out if key.startswith("loss_"))
        functools.reduce(torch.add, [out[key] for key in terms]).backward()
        torch.nn.utils.clip_grad_norm_(params, max_grad_norm)
        optim.step()
        return {key: value.detach() for key, value in out.items()}

    return update


def ppo_epochs(
    cfg: Config,
    data: TensorDictBase,
    advantage: GAE,
    loss_module: ClipPPOLoss,
    update: Callable[[TensorDictBase], dict[str, torch.Tensor]],
    optim: torch.optim.Optimizer,
    updates: int,
    total_updates: int,
) -> tuple[dict[str, torch.Tensor], int, int]:
    """``loss.ppo_epochs`` passes over one collected batch: GAE, then shuffled mini-batches of the flat batch.

    After each gradient step the learning rate decays linearly to 0 over ``total_updates`` (with
    ``optim.anneal_lr``). With ``loss.target_kl`` set, the passes stop after the first mini-batch whose
    ``kl_approx`` (the loss's estimate of KL(old || new) on that mini-batch, before its step) exceeds
    ``1.5 * target_kl``, as Stable-Baselines3's PPO stops; the step count then moves on by the
    mini-batches left out, so the learning rate keeps its schedule over frames. Returns the last
    mini-batch's loss terms, the updated step count and the number of passes begun.
    """
    size = cfg.loss.mini_batch_size
    mini_batches = cfg.collector.frames_per_batch // size
    planned = updates + cfg.loss.ppo_epochs * mini_batches
    limit = None if cfg.loss.target_kl is None else 1.5 * cfg.loss.target_kl
    lr, anneal_lr = cfg.optim.lr, cfg.optim.anneal_lr  # read once, not per step

    def anneal(step: int) -> None:  # the rate after gradient step number ``step`` of the run
        if anneal_lr:
            for group in optim.param_groups:
                group["lr"] = lr * max(0.0, 1 - step / max(total_updates, 1))

    passes = 0
    for _ in range(cfg.loss.ppo_epochs):
        passes += 1
        with torch.no_grad():
            advantage(data)
        flat = data.select(*loss_module.in_keys, "advantage", "value_target", strict=False).reshape(-1)
        shuffled = flat[torch.randperm(flat.numel())[: mini_batches * size]]  # one gather per pass, then views
        for batch in shuffled.split(size):
            losses = update(batch)
            updates += 1
            anneal(updates)
            if limit is not None and float(losses["kl_approx"]) > limit:
                break
        else:
            continue
        anneal(planned)  # the schedule's rate after the mini-batches left out
        break
    return losses, planned, passes


def accepting_indices(cfg: Config) -> list[int]:
    """State indices of the target machine's accepting states."""
    rm = target_machine(cfg)[0]
    return [rm.state_index(s) for s in rm.accepting_states]


def evaluate(
    env: TransformedEnv,
    actor: ProbabilisticActor,
    episodes: int,
    accepting: list[int],
    *,
    sampled: bool = False,
    max_steps: int = 10_000,
    initial: int = 0,
) -> dict[str, float]:
    """Evaluation episodes: success rate, true task return, mean final RM state, mean length.

    Success: the episode reaches an accepting RM state; with no ``accepting`` states (a machine
    that loops, e.g. CheetahLoop's), it completes at least one loop (steps back into the initial
    state ``initial``, :func:`torchrl_nrt.envs.cheetah_loop.loops`).

    A batched env (batch size ``[N]``) plays ``N`` episodes at once: one rollout of ``max_steps``
    steps, each copy's first episode scored (a copy still running at the end is scored as it
    stands); as many rollouts as ``episodes`` needs. A single env plays its episodes one by one.
    Deterministic (the policy's mode) by default: ``eval/success_rate``, ``eval/return``,
    ``eval/final_rm_state`` and ``eval/termination_rate``, the share of episodes the env ended
    (``terminated``) without success — for the MuJoCo robots, a fall (an unhealthy state); the other
    failures ran to the time limit — and ``eval/steps``, the mean number of steps of the episodes
    scored (to the goal, a fall or the limit). With ``sampled`` the actions are drawn from the policy instead
    (``eval/sampled_...``); a gap between the two shows a policy that reaches the goal only with
    its exploration noise.
    """
    successes: list[float] = []
    returns: list[float] = []
    finals: list[float] = []
    ended: list[float] = []
    lengths: list[float] = []
    accept = torch.tensor(accepting)
    mode = ExplorationType.RANDOM if sampled else ExplorationType.DETERMINISTIC
    with set_exploration_type(mode), torch.no_grad():
        while len(successes) < episodes:
            if env.batch_size:
                data = env.rollout(max_steps, actor, break_when_any_done=False).reshape(-1, max_steps)
            else:
                data = env.rollout(max_steps, actor, break_when_any_done=True).unsqueeze(0)
            nxt = data["next"]
            done = nxt["done"].reshape(data.shape)
            steps = torch.arange(data.shape[-1])
            # each copy's first episode: the steps up to its first done (all of them when it never ends)
            end = torch.where(done.any(-1), done.int().argmax(-1), data.shape[-1] - 1)
            first = steps <= end.unsqueeze(-1)
            final = nxt["rm_state"].reshape(data.shape).gather(-1, end.unsqueeze(-1)).squeeze(-1)
            if accepting:
                success = torch.isin(final, accept)
            else:
                u, u_next = data["rm_state"].reshape(data.shape), nxt["rm_state"].reshape(data.shape)
                success = (loops(u, u_next, initial) * first).sum(-1) > 0
            terminated = nxt["terminated"].reshape(data.shape).gather(-1, end.unsqueeze(-1)).squeeze(-1)
            successes += success.float().tolist()
            ended += (terminated & ~success).float().tolist()
            returns += (nxt["reward"].reshape(data.shape) * first).sum(-1).tolist()
            finals += final.float().tolist()
            lengths += (end + 1).float().tolist()
    prefix = "eval/sampled_" if sampled else "eval/"
    return {
        f"{prefix}success_rate": sum(successes[:episodes]) / episodes,
        f"{prefix}return": sum(returns[:episodes]) / episodes,
        f"{prefix}final_rm_state": sum(finals[:episodes]) / episodes,
        f"{prefix}termination_rate": sum(ended[:episodes]) / episodes,
        f"{prefix}steps": sum(lengths[:episodes]) / episodes,
    }


def evaluation(
    cfg: Config, env: TransformedEnv, actor: ProbabilisticActor, accepting: list[int], *, sampled: bool = True
) -> dict[str, float]:
    """``eval.episodes`` deterministic episodes, and ``eval.sampled_episodes`` sampled ones when > 0 and ``sampled``."""
    steps, initial = cfg.env.max_steps, target_machine(cfg)[0].initial_index
    metrics = evaluate(env, actor, cfg.eval.episodes, accepting, max_steps=steps, initial=initial)
    if sampled and cfg.eval.sampled_episodes:
        metrics.update(
            evaluate(env, actor, cfg.eval.sampled_episodes, accepting, sampled=True, max_steps=steps, initial=initial)
        )
    return metrics


def train_metrics(data: Any, num_states: int, accepting: list[int], shaped: bool) -> dict[str, float]:
    """Per-batch metrics: finished episodes' return and success (machines with accepting states), RM state visits,
    mean shaping term."""
    nxt = data["next"]
    done = nxt["done"].squeeze(-1)
    out: dict[str, float] = {}
    if done.any():
        out["train/episode_reward"] = float(nxt["episode_reward"][done].mean())
        if accepting:  # a looping machine's success spans the episode, not its last state: left to evaluation
            final = nxt["rm_state"][done]
            out["train/success_rate"] = float(torch.isin(final, torch.tensor(accepting)).float().mean())
    visits = torch.bincount(nxt["rm_state"].reshape(-1), minlength=num_states)
    for u, count in enumerate(visits.tolist()):
        out[f"rm/visits_u{u}"] = float(count)
    if shaped:
        out["rm/shaping_reward"] = float((nxt["shaped_reward"] - nxt["reward"]).mean())
    return out


def finite(value: float) -> float:
    """``value``, or 0.0 when it is NaN (a metric of an empty batch)."""
    return 0.0 if math.isnan(value) else value
