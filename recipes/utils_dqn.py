"""Builders for the off-policy recipes: config, the NChain env, the Q network, evaluation, logging, checkpoints.

``dqn_nchain.py`` reads top to bottom and calls these.
The reward translation, the target machine and the per-batch metrics come from ``utils_ppo.py``,
the config, logger, results rows and checkpoints from ``utils_common.py``.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import ExplorationType, RewardSum, TransformedEnv, set_exploration_type
from torchrl.modules import MLP, QValueActor
from utils_common import Config, policy_observation, replay_buffer
from utils_ppo import target_machine, uses_crm

from torchrl_nrt.envs import make_stacked_env
from torchrl_nrt.rm.reward_table import RewardTable

# ---------------------------------------------------------------------------------------- DQN on NChain


def policy_key(cfg: Config) -> str:
    """The entry the Q network reads: the one-hot position, or position and RM state (``model.rm_observation``)."""
    return "policy_observation" if cfg.model.rm_observation else "observation"


def make_nchain_env(cfg: Config, table: RewardTable | None, num_envs: int) -> TransformedEnv:
    """The batched NChain target with the RM state, optionally its one-hot, the translated reward and the return."""
    rm, conditions = target_machine(cfg)  # conditions: None for the shipped machine, else `nrt generate`'s
    machine = {} if conditions is None else {"rm": rm, "conditions": conditions}
    # labels, RM state, "shaped_reward" = reward + δ (Eq. 3) and the one-hot state, in one transform
    crm = uses_crm(cfg.variant)  # the buffer re-steps stored data: it needs the labels and the env's own terminated
    env = make_stacked_env(
        cfg.env.name,
        table,
        one_hot=cfg.model.rm_observation,
        write_labels=crm,
        write_env_terminated=crm,
        batch_size=[num_envs],
        max_steps=cfg.env.max_steps,
        **machine,
    )
    if cfg.model.rm_observation:
        env.append_transform(policy_observation())
    env.append_transform(RewardSum(in_keys=["reward"], out_keys=["episode_reward"]))
    return env


def make_replay_buffer(cfg: Config, table: RewardTable | None) -> TensorDictReplayBuffer:
    """``utils_common.make_replay_buffer`` for the chain: the ``*-crm`` variants need the RM state observed.

    Raises:
        SystemExit: a ``*-crm`` variant without ``model.rm_observation`` (the Q network must see the RM state).
    """
    if uses_crm(cfg.variant) and not cfg.model.rm_observation:
        raise SystemExit(f"variant={cfg.variant} needs model.rm_observation=true: the Q network must see the RM state")
    return replay_buffer(cfg, target_machine(cfg)[0], table, crm=uses_crm(cfg.variant))


def make_qvalue_actor(cfg: Config, env: TransformedEnv) -> QValueActor:
    """An MLP from the observation to one value per action, with the greedy action (argmax) on top."""
    key = policy_key(cfg)
    n_obs = env.observation_spec[key].shape[-1]
    spec = env.full_action_spec_unbatched["action"]  # unbatched: the exploration module expands it
    net = MLP(in_features=n_obs, out_features=spec.n, num_cells=list(cfg.model.hidden), activation_class=nn.ReLU)
    return QValueActor(net, in_keys=[key], spec=spec)


def evaluate_batched(env: TransformedEnv, actor: Any, max_steps: int, accepting: list[int]) -> dict[str, float]:
    """Greedy episodes, one per env of the batch: success (accepting RM state reached), flag taken, true return.

    Each env's first episode ends within ``max_steps`` (the env truncates), so one rollout of that
    length holds them all; steps after an env's first ``done`` (the auto-reset's next episode) are masked.
    """
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        data = env.rollout(max_steps, actor, break_when_any_done=False)
    nxt = data["next"]
    done = nxt["done"].squeeze(-1).long()
    first = (done.cumsum(-1) - done) == 0  # steps up to and including the first done
    reward = nxt["reward"].squeeze(-1)
    accepted = torch.isin(nxt["rm_state"], torch.tensor(accepting)) & first
    return {
        "eval/success_rate": float(accepted.any(-1).float().mean()),
        "eval/flag_rate": float(((reward > 0) & first).any(-1).float().mean()),
        "eval/return": float((reward * first).sum(-1).mean()),
        "eval/episode_length": float(first.sum(-1).float().mean()),
    }
