"""Spec helpers shared by the tensor envs."""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data import Categorical, Composite

__all__ = ["done_spec"]


def done_spec(shape: torch.Size, device: Any) -> Composite:
    """``done``, ``terminated`` and ``truncated`` flags of shape ``[*shape, 1]``."""
    flag = Categorical(2, shape=(*shape, 1), dtype=torch.bool, device=device)
    return Composite(done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=shape, device=device)
