"""Builders for ``ppo_sign.py``: the Miniworld target env with the variant's transforms and the CNN models."""

from __future__ import annotations

from typing import Any

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Composite
from torchrl.envs import RewardSum, StepCounter, ToTensorImage, TransformedEnv
from torchrl.modules import MLP, ConvNet, OneHotCategorical, ProbabilisticActor, ValueOperator
from utils_common import Config
from utils_ppo import target_machine, uses_rm_observation

from torchrl_nrt.envs import make_stacked_env
from torchrl_nrt.rm.reward_table import RewardTable


def make_sign_env(cfg: Config, table: RewardTable | None, seed: int) -> TransformedEnv:
    """MiniworldSign(WithTrap) with the RM stack, the image as a float ``[3, H, W]`` tensor and the variant's extras."""
    options: dict[str, Any] = {
        "max_steps": cfg.env.max_steps,
        "obs_width": cfg.env.obs_width,
        "obs_height": cfg.env.obs_height,
        "naive_shaping": cfg.variant == "naive-shaping",
    }
    rm, conditions = target_machine(cfg)  # conditions: None for the shipped machine, else `nrt generate`'s
    machine = {} if conditions is None else {"rm": rm, "conditions": conditions}
    # labels, RM state, "shaped_reward" = reward + δ (Eq. 3) and the one-hot state, in one transform
    one_hot = uses_rm_observation(cfg.variant)
    env = make_stacked_env(cfg.env.name, table, one_hot=one_hot, seed=seed, **machine, **options)
    env.append_transform(ToTensorImage(in_keys=["pixels"]))  # uint8 [H, W, 3] -> float [3, H, W] in [0, 1]
    env.append_transform(RewardSum(in_keys=["reward"], out_keys=["episode_reward"]))
    env.append_transform(StepCounter())
    return env


class SignNet(nn.Module):
    """CNN over the image, then (optionally with the one-hot RM state) an MLP to ``out_features``."""

    def __init__(self, cfg: Config, image_shape: torch.Size, num_states: int, out_features: int) -> None:
        super().__init__()
        self.cnn = ConvNet(
            num_cells=list(cfg.model.channels), kernel_sizes=[8, 4, 3], strides=[4, 2, 1], activation_class=nn.ReLU
        )
        with torch.no_grad():
            flat = self.cnn(torch.zeros(1, *image_shape)).shape[-1]
        self.head = MLP(
            in_features=flat + num_states,
            out_features=out_features,
            num_cells=[cfg.model.hidden],
            activation_class=nn.ReLU,
        )

    def forward(self, pixels: torch.Tensor, onehot: torch.Tensor | None = None) -> torch.Tensor:
        features = self.cnn(pixels)
        return self.head(features if onehot is None else torch.cat([features, onehot], -1))


def make_sign_models(cfg: Config, env: TransformedEnv) -> tuple[ProbabilisticActor, ValueOperator]:
    """A categorical actor and a value critic, each its own :class:`SignNet`."""
    image = env.observation_spec["pixels"].shape
    keys = ["pixels", "rm_state_onehot"] if uses_rm_observation(cfg.variant) else ["pixels"]
    num_states = len(target_machine(cfg)[0].states) if len(keys) == 2 else 0
    action_spec = env.full_action_spec["action"]
    n_actions = action_spec.shape[-1]
    actor = ProbabilisticActor(
        TensorDictModule(SignNet(cfg, image, num_states, n_actions), in_keys=keys, out_keys=["logits"]),
        in_keys=["logits"],
        spec=Composite(action=action_spec),
        distribution_class=OneHotCategorical,
        return_log_prob=True,
    )
    critic = ValueOperator(SignNet(cfg, image, num_states, 1), in_keys=keys)
    return actor, critic
