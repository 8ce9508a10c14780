"""Small helpers shared by the transforms."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_nrt.errors import MissingEntryError


def reset_mask(tensordict: TensorDictBase | None, batch_shape: torch.Size, device: torch.device | None) -> torch.Tensor:
    """The per-env reset mask of shape ``batch_shape`` (all True when no ``"_reset"`` entry is given)."""
    reset = tensordict.get("_reset", None) if tensordict is not None else None
    if reset is None:
        return torch.ones(batch_shape, dtype=torch.bool, device=device)
    return reset.reshape(*batch_shape, -1).any(-1)


def require(tensordict: TensorDictBase, key: NestedKey, owner: str, hint: str = "") -> torch.Tensor:
    """``tensordict[key]``, or a :class:`MissingEntryError` naming the key, the transform and what is there."""
    value = tensordict.get(key, None)
    if value is None:
        keys = sorted(str(k) for k in tensordict.keys(include_nested=True, leaves_only=True))
        raise MissingEntryError(f"{owner} needs the entry {key!r}, which is missing; present: {keys!r}{hint}")
    return value
