"""TorchRL transforms: labeling, RM state tracking, RM reward and the RM state observation.

A typical stack, in this order::

    TransformedEnv(env, Compose(
        LabelingTransform(rm, conditions),      # L(s') -> "rm_labels"
        RewardMachineTransform(rm),             # u' = δ_u(u, L(s')) -> "rm_state", "rm_transition"
        RewardMachineReward(table),             # reward + δ_r -> "shaped_reward"
        RewardMachineStateObservation(rm),      # one_hot(u) -> "rm_state_onehot"
    ))

or all four fused into one step, writing fewer entries: ``RewardMachineStack(rm, conditions, table)``.
"""

from __future__ import annotations

from torchrl_nrt.transforms.conditions import AllOf, AnyOf, Compare, Condition, NotOf, condition_from_dict
from torchrl_nrt.transforms.keys import (
    ENV_TERMINATED_KEY,
    RM_LABELS_KEY,
    RM_STATE_KEY,
    RM_STATE_ONEHOT_KEY,
    RM_TRANSITION_KEY,
    SHAPED_REWARD_KEY,
)
from torchrl_nrt.transforms.labeling import LabelFunction, LabelingTransform
from torchrl_nrt.transforms.rm_observation import RewardMachineStateObservation
from torchrl_nrt.transforms.rm_reward import RewardMachineReward
from torchrl_nrt.transforms.rm_state import RewardMachineTransform
from torchrl_nrt.transforms.stack import RewardMachineStack

__all__ = [
    "ENV_TERMINATED_KEY",
    "RM_LABELS_KEY",
    "RM_STATE_KEY",
    "RM_STATE_ONEHOT_KEY",
    "RM_TRANSITION_KEY",
    "SHAPED_REWARD_KEY",
    "AllOf",
    "AnyOf",
    "Compare",
    "Condition",
    "LabelFunction",
    "LabelingTransform",
    "NotOf",
    "RewardMachineReward",
    "RewardMachineStack",
    "RewardMachineStateObservation",
    "RewardMachineTransform",
    "condition_from_dict",
]
