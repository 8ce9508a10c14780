"""Small helpers shared by the transforms (the entry check every reader uses is :func:`torchrl_nrt.errors.require_entry`)."""  # noqa: E501

from __future__ import annotations

import torch
from tensordict import TensorDictBase

__all__ = ["reset_mask"]


def reset_mask(tensordict: TensorDictBase | None, batch_shape: torch.Size, device: torch.device | None) -> torch.Tensor:
    """The per-env reset mask of shape ``batch_shape`` (all True when no ``"_reset"`` entry is given)."""
    reset = tensordict.get("_reset", None) if tensordict is not None else None
    if reset is None:
        return torch.ones(batch_shape, dtype=torch.bool, device=device)
    return reset.reshape(*batch_shape, -1).any(-1)
