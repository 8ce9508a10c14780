"""The RM state as a one-hot observation for the policy (the paper's "PPO-RM" variants).

Combine it with the env observation using TorchRL's own ``CatTensors`` when the policy takes one
vector.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> onehot = RewardMachineStateObservation(num_states=3)
    >>> onehot(TensorDict({"rm_state": torch.tensor([0, 2])}, batch_size=[2]))["rm_state_onehot"]
    tensor([[1., 0., 0.],
            [0., 0., 1.]])
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite
from torchrl.envs import Transform

from torchrl_nrt.errors import NRTError, require_entry
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.transforms.keys import RM_STATE_KEY, RM_STATE_ONEHOT_KEY

__all__ = ["RewardMachineStateObservation"]


class RewardMachineStateObservation(Transform):
    """Writes ``one_hot(rm_state)`` as a float observation ``[*batch, num_states]``.

    Args:
        rm: the machine (its state count is used); or give ``num_states``.

    Keyword Args:
        num_states: the number of RM states, when no machine is given.
        in_key: the RM state entry.
        out_key: the one-hot entry.
        dtype: the one-hot dtype (a float type for networks).
    """

    def __init__(
        self,
        rm: RewardMachine | None = None,
        *,
        num_states: int | None = None,
        in_key: NestedKey = RM_STATE_KEY,
        out_key: NestedKey = RM_STATE_ONEHOT_KEY,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        if (rm is None) == (num_states is None):
            raise NRTError("RewardMachineStateObservation takes exactly one of `rm` and `num_states`")
        self.num_states = len(rm.states) if rm is not None else int(num_states)  # type: ignore[arg-type]
        if self.num_states < 1:
            raise NRTError(f"num_states must be positive, got {self.num_states!r}")
        self.dtype = dtype
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        # rows of the identity: one index op per step (F.one_hot checks the range, which costs more)
        self.register_buffer("eye", torch.eye(self.num_states, dtype=dtype))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        u = require_entry(next_tensordict, self.in_keys[0], type(self).__name__, "; put a RewardMachineTransform first")
        return self.write(u, next_tensordict)

    def write(self, u: torch.Tensor, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes the one-hot rows of state indices ``u`` into ``tensordict`` (shared with the fused stack)."""
        tensordict.set(self.out_keys[0], self.eye[u])
        return tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes the one-hot entry of ``tensordict`` (offline use, e.g. on replay data)."""
        return self._call(tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """Declares the one-hot entry."""
        observation_spec[self.out_keys[0]] = Bounded(
            low=0,
            high=1,
            shape=(*observation_spec.shape, self.num_states),
            dtype=self.dtype,
            device=observation_spec.device,
        )
        return observation_spec
