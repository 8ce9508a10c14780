"""The reward-machine model: formulas, the text format, compiled stepping, graphs and pictures.

Torch only; nothing here imports TorchRL.
"""

from __future__ import annotations

from torchrl_nrt.rm.compiled import CompiledRewardMachine
from torchrl_nrt.rm.formula import Formula, parse_formula
from torchrl_nrt.rm.graph import draw, to_networkx
from torchrl_nrt.rm.machine import Overlap, RewardMachine
from torchrl_nrt.rm.reference import ReferenceStepper
from torchrl_nrt.rm.reward_functions import (
    ConstantReward,
    RewardBackwards,
    RewardControl,
    RewardForward,
    RewardFunction,
)
from torchrl_nrt.rm.text_format import Edge, dump_text, parse_text

__all__ = [
    "CompiledRewardMachine",
    "ConstantReward",
    "Edge",
    "Formula",
    "Overlap",
    "ReferenceStepper",
    "RewardBackwards",
    "RewardControl",
    "RewardForward",
    "RewardFunction",
    "RewardMachine",
    "draw",
    "dump_text",
    "parse_formula",
    "parse_text",
    "to_networkx",
]
