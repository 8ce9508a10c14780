"""torchrl_nrt: reward machines and Neural Reward Translation as TorchRL transforms.

The package root re-exports the reward-machine model; the transforms live in
:mod:`torchrl_nrt.transforms`.
"""

from __future__ import annotations

from torchrl_nrt import errors
from torchrl_nrt.rm import Formula, RewardMachine, parse_formula

__all__ = ["Formula", "RewardMachine", "errors", "parse_formula"]
__version__ = "0.1.0"
