"""Models and loss of the SAC recipe: a tanh-normal actor, two Q networks on (observation, action).

``sac_ant.py`` builds its envs with ``utils_ppo.make_target_env`` (normalised observation, the
translated reward, the return; the RM state one-hot beside the observation for the ``*-crm``
variants) and its replay buffer with ``utils_common.replay_buffer``. The loss is
:class:`TanhNormalSACLoss`: TorchRL's ``SACLoss`` mathematics on the networks' tensors (why it is
not ``SACLoss`` itself: ``docs/benchmarks.md``, "SAC: the loss module's own cost").
"""

from __future__ import annotations

import copy
import math

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from tensordict.nn import NormalParamExtractor
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torchrl.envs import TransformedEnv
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal
from torchrl.objectives.utils import distance_loss
from utils_ppo import Config, evaluation, policy_key, tanh_normal_actor


def make_sac_models(cfg: Config, env: TransformedEnv) -> tuple[ProbabilisticActor, nn.Module, nn.ModuleList]:
    """A tanh-normal actor, its network, and two Q networks ``Q(a, s)``, each initialised on its own.

    The actor's network maps the policy key to ``(loc, scale)`` (the actor draws from
    ``TanhNormal(loc, scale, low, high)`` of the action spec); each Q network is an MLP on the action
    and the policy key (concatenated in that order), with a ``LayerNorm`` after each hidden linear
    layer (before its ReLU) when ``model.q_layer_norm`` is true.
    """
    key = policy_key(cfg)  # the observation, or with the RM state one-hot (the *-crm variants)
    n_obs = env.observation_spec[key].shape[-1]
    action_spec = env.full_action_spec_unbatched["action"]
    n_act = action_spec.shape[-1]
    hidden = list(cfg.model.hidden)
    actor_net = nn.Sequential(
        MLP(in_features=n_obs, out_features=2 * n_act, num_cells=hidden, activation_class=nn.ReLU),
        NormalParamExtractor(scale_mapping=f"biased_softplus_{cfg.model.default_scale}", scale_lb=cfg.model.scale_lb),
    )
    actor = tanh_normal_actor(actor_net, key, action_spec, return_log_prob=False)
    norm = {"norm_class": nn.LayerNorm, "norm_kwargs": [{"normalized_shape": n} for n in hidden]}
    q_nets = nn.ModuleList(
        MLP(
            in_features=n_obs + n_act, out_features=1, num_cells=hidden, activation_class=nn.ReLU,
            **(norm if cfg.model.q_layer_norm else {}),
        )
        for _ in range(2)
    )  # fmt: skip
    return actor, actor_net, q_nets


def make_actor_average(cfg: Config, actor_net: nn.Module) -> AveragedModel | None:
    """An exponential moving average of ``actor_net``'s parameters, or ``None`` when ``eval.actor_ema`` is 0.

    Each :meth:`~torch.optim.swa_utils.AveragedModel.update_parameters` call moves every averaged
    parameter the fraction ``eval.actor_ema`` towards the network's, ``p_avg <- p_avg + rate (p - p_avg)``
    (the first call copies the network's parameters). The recipe calls it after each gradient
    step and evaluates the actor on the average (:func:`tanh_normal_actor` on its ``module``).

    Examples:
        >>> from omegaconf import OmegaConf
        >>> net = nn.Linear(1, 1, bias=False)
        >>> average = make_actor_average(OmegaConf.create({"eval": {"actor_ema": 0.25}}), net)
        >>> with torch.no_grad():
        ...     _ = net.weight.fill_(1.0)
        ...     average.update_parameters(net)  # the first call copies: 1.0
        ...     _ = net.weight.fill_(3.0)
        ...     average.update_parameters(net)  # 1.0 + 0.25 x (3.0 - 1.0)
        >>> average.module.weight.item()
        1.5
        >>> make_actor_average(OmegaConf.create({"eval": {"actor_ema": 0.0}}), net) is None
        True
    """
    rate = float(cfg.eval.actor_ema)
    if not 0.0 <= rate <= 1.0:
        raise ValueError(f"eval.actor_ema={rate}: the averaging rate is a fraction in [0, 1] (0: no average)")
    if rate == 0.0:
        return None
    return AveragedModel(actor_net, multi_avg_fn=get_ema_multi_avg_fn(1.0 - rate))


def actor_evaluation(
    cfg: Config, env: TransformedEnv | None, actor: ProbabilisticActor, accepting: list[int]
) -> dict[str, float]:
    """The actor's own deterministic evaluation beside its average's: ``eval/actor_*``; ``{}`` without an env.

    With ``eval.actor_ema`` the recipe evaluates the average (``eval/success_rate``, ...) and here the
    actor itself, ``eval.episodes`` deterministic episodes on ``env``, a twin of the evaluation env
    (the same seed): ``eval/actor_success_rate``, ``eval/actor_return``, ``eval/actor_final_rm_state``,
    ``eval/actor_termination_rate`` and ``eval/actor_steps``. The average changes nothing in training,
    and the twin env plays what the evaluation env of a run without the average plays, so without
    sampled evaluation episodes these are that run's deterministic evaluations exactly; sampled
    episodes move the evaluation env's resets on, and the twin's later initial states are then drawn
    the same way but are not the same.
    """
    if env is None:
        return {}
    own = evaluation(cfg, env, actor, accepting, sampled=False)
    return {name.replace("eval/", "eval/actor_", 1): value for name, value in own.items()}


class TanhNormalSACLoss(nn.Module):
    """SAC with two Q networks, their delayed copies and a learnt temperature, on the networks' tensors.

    The losses of TorchRL's ``SACLoss(actor, qvalue, num_qvalue_nets=2, delay_qvalue=True)`` (SAC v2,
    TD(0) targets) for a :class:`~torchrl.modules.ProbabilisticActor` whose distribution is
    ``TanhNormal(loc, scale, low, high)``: the batch is read by key, the networks are called on its
    tensors, and the actions are drawn from TorchRL's ``TanhNormal`` in ``SACLoss``'s order (the next
    actions for the target first, then the actor's), so on the same parameters and generator state
    the two give the same losses and gradients (``tests/test_sac_loss.py``). Per batch row:

    * ``loss_qvalue``: ``sum_k d(Q_k(s, a), y)``, ``y = r + gamma (1 - terminated) (min_k Q'_k(s', a') -
      alpha log pi(a'|s'))``, ``a' ~ pi(.|s')``, ``Q'`` the delayed copies, ``d`` TorchRL's
      ``distance_loss`` of ``loss_function``;
    * ``loss_actor``: ``alpha log pi(a~|s) - min_k Q_k(s, a~)``, ``a~ ~ pi(.|s)`` reparametrised, the Q
      networks' parameters not trained by it;
    * ``loss_alpha``: ``-log(alpha) (log pi(a~|s) + target_entropy)``, ``target_entropy = -dim(a)``;

    each averaged over the batch; ``alpha`` and ``entropy`` (``-mean log pi(a~|s)``) beside them. With
    ``entropy_backup=False`` the targets leave out ``- alpha log pi(a'|s')`` (``y = r + gamma (1 -
    terminated) min_k Q'_k(s', a')``): the entropy then shapes the actor's loss only, not the values
    (the "no entropy reward" SAC of Yu et al., 2022, arXiv:2201.12434; ``SACLoss`` has no such option).
    The same random numbers are drawn either way.

    Args:
        actor_net: the module from the policy key to ``(loc, scale)`` (the actor's, shared with it).
        q_nets: the Q networks, each called as ``q(action, observation)``; their delayed copies are made here.
        obs_key: the policy key.
        low: the action's lower bound (the actor's ``TanhNormal``'s ``low``).
        high: the action's upper bound.
        gamma: the discount.
        alpha_init: the initial temperature.
        loss_function: ``distance_loss``'s name (``"l2"``, ``"smooth_l1"``, ``"l1"``).
        reward_key: the reward the targets use, under ``"next"``.
        entropy_backup: whether the Q targets include the entropy term (SAC's, the default).

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import NormalParamExtractor
        >>> actor_net = nn.Sequential(nn.Linear(3, 4), NormalParamExtractor())
        >>> q_nets = nn.ModuleList(nn.Bilinear(2, 3, 1) for _ in range(2))
        >>> loss = TanhNormalSACLoss(actor_net, q_nets, obs_key="observation", low=-torch.ones(2), high=torch.ones(2),
        ...                          gamma=0.99)
        >>> batch = TensorDict({"observation": torch.randn(5, 3), "action": torch.rand(5, 2) * 2 - 1,
        ...     "next": {"observation": torch.randn(5, 3), "reward": torch.randn(5, 1),
        ...              "terminated": torch.zeros(5, 1, dtype=torch.bool)}}, [5])
        >>> out = loss(batch)
        >>> sorted(out.keys()), out["alpha"].item()
        (['alpha', 'entropy', 'loss_actor', 'loss_alpha', 'loss_qvalue'], 1.0)
        >>> len(loss.trainable_parameters()) == len(list(loss.parameters())) - 4  # not the 2 x 2 delayed Q tensors
        True
        >>> loss.soft_update(tau=0.005)
    """

    def __init__(
        self,
        actor_net: nn.Module,
        q_nets: nn.ModuleList,
        *,
        obs_key: NestedKey,
        low: torch.Tensor,
        high: torch.Tensor,
        gamma: float,
        alpha_init: float = 1.0,
        loss_function: str = "l2",
        reward_key: NestedKey = "reward",
        entropy_backup: bool = True,
    ) -> None:
        super().__init__()
        self.actor_net = actor_net
        self.q_nets = q_nets
        self.target_q_nets = copy.deepcopy(q_nets).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(alpha_init)))
        self.register_buffer("low", low.clone())
        self.register_buffer("high", high.clone())
        self.target_entropy = -float(low.numel())
        self.obs_key, self.reward_key = obs_key, reward_key
        self.gamma, self.loss_function = gamma, loss_function
        self.entropy_backup = entropy_backup

    def _sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, scale = self.actor_net(obs)
        return TanhNormal(loc, scale, low=self.low, high=self.high).rsample_and_log_prob()

    def _q_values(self, nets: nn.ModuleList, action: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        return torch.stack([net(action, obs).squeeze(-1) for net in nets])  # [num_nets, *batch]

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """The losses on a batch with the policy key, ``action`` and ``next`` (policy key, reward, terminated)."""
        obs, action = tensordict.get(self.obs_key), tensordict.get("action")
        next_obs = tensordict.get(("next", self.obs_key))
        reward = tensordict.get(("next", self.reward_key)).squeeze(-1)
        not_terminated = 1.0 - tensordict.get(("next", "terminated")).squeeze(-1).float()
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            next_action, next_log_prob = self._sample(next_obs)
            next_q = self._q_values(self.target_q_nets, next_action, next_obs)
            next_value = (next_q - alpha * next_log_prob if self.entropy_backup else next_q).min(0)[0]
            target = reward + self.gamma * not_terminated * next_value
        q = self._q_values(self.q_nets, action, obs)
        loss_qvalue = distance_loss(q, target.expand_as(q), loss_function=self.loss_function).sum(0).mean()
        new_action, log_prob = self._sample(obs)
        self.q_nets.requires_grad_(False)  # the actor's loss trains the actor only
        try:
            min_q = self._q_values(self.q_nets, new_action, obs).min(0)[0]
        finally:
            self.q_nets.requires_grad_(True)
        loss_actor = (alpha * log_prob - min_q).mean()
        loss_alpha = (-self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
        return TensorDict(
            {
                "loss_actor": loss_actor,
                "loss_qvalue": loss_qvalue,
                "loss_alpha": loss_alpha,
                "alpha": alpha,
                "entropy": -log_prob.detach().mean(),
            },
            batch_size=[],
        )

    def trainable_parameters(self) -> list[nn.Parameter]:
        """The parameters the optimiser trains: the actor's, the Q networks', the temperature (not the delayed
        copies)."""
        return [*self.actor_net.parameters(), *self.q_nets.parameters(), self.log_alpha]

    @torch.no_grad()
    def soft_update(self, tau: float) -> None:
        """Moves each delayed Q parameter a fraction ``tau`` towards its network's (Polyak averaging)."""
        for target, param in zip(self.target_q_nets.parameters(), self.q_nets.parameters(), strict=True):
            target.lerp_(param, tau)
