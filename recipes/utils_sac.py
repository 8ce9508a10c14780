"""Models for the SAC recipe: a tanh-normal actor and Q networks on (observation, action).

``sac_ant.py`` builds its envs with ``utils_ppo.make_target_env`` (normalised observation, the
translated reward, the return; the RM state one-hot beside the observation for the ``*-crm``
variants) and its replay buffer with ``utils_common.replay_buffer``.
"""

from __future__ import annotations

from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.envs import TransformedEnv
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from utils_ppo import Config, policy_key

SAC_VARIANTS = ("sac", "sac-nrt-reward", "sac-crm", "sac-nrt-crm")


def make_sac_models(cfg: Config, env: TransformedEnv) -> tuple[ProbabilisticActor, ValueOperator]:
    """A tanh-normal actor (an MLP to loc and scale) and one Q network ``Q(s, a)``; ``SACLoss`` makes the second."""
    key = policy_key(cfg)  # the observation, or with the RM state one-hot (the *-crm variants)
    n_obs = env.observation_spec[key].shape[-1]
    action_spec = env.full_action_spec_unbatched["action"]
    n_act = action_spec.shape[-1]
    hidden = list(cfg.model.hidden)
    actor_net = nn.Sequential(
        MLP(in_features=n_obs, out_features=2 * n_act, num_cells=hidden, activation_class=nn.ReLU),
        NormalParamExtractor(scale_mapping=f"biased_softplus_{cfg.model.default_scale}", scale_lb=cfg.model.scale_lb),
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[key], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=False,
    )
    q_net = MLP(in_features=n_obs + n_act, out_features=1, num_cells=hidden, activation_class=nn.ReLU)
    qvalue = ValueOperator(q_net, in_keys=["action", key])  # the MLP concatenates its inputs
    return actor, qvalue
