"""Copies of one gymnasium env stepped in the calling process, as one batched TorchRL env.

:class:`GymCopies` gives the entries, specs, seeding and resets of TorchRL's
``GymWrapper(gymnasium.vector.SyncVectorEnv(..., autoreset_mode=DISABLED))`` with an info reader
for a few scalar ``info`` keys, at less cost per step: it steps the copies in a loop and writes
their outputs into preallocated arrays, where the two wrapped layers build and merge one info dict
per step. Where the measurements behind it are: ``docs/benchmarks.md``.

Examples:
    >>> env = GymCopies("HalfCheetah-v5", 2, max_episode_steps=50, info_keys={"x_position": torch.float64})
    >>> env.batch_size, env.observation_spec["observation"].shape
    (torch.Size([2]), torch.Size([2, 17]))
    >>> _ = env.set_seed(0)
    >>> data = env.rollout(60, break_when_any_done=False)
    >>> data["next", "x_position"].shape, bool(data["next", "truncated"][:, 49].all())
    (torch.Size([2, 60]), True)
    >>> env.close()
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_nrt.envs._specs import done_spec
from torchrl_nrt.errors import NRTError

__all__ = ["GymCopies"]


class GymCopies(EnvBase):
    """``num_envs`` copies of gymnasium env ``env_id`` (a ``Box`` observation and action), batch size ``[num_envs]``.

    Each copy is ``gymnasium.make(env_id, max_episode_steps=..., **make_kwargs)``; a finished copy is reset only when
    TorchRL asks (``"_reset"``), as with gymnasium's vector env with auto-reset off. ``set_seed(s)``
    resets copy ``i`` with seed ``s + i``, as ``SyncVectorEnv.reset(seed=s)`` does.

    Args:
        env_id: a registered gymnasium id with ``Box`` observation and action spaces.
        num_envs: the number of copies.

    Keyword Args:
        max_episode_steps: the copies' time limit (truncation).
        info_keys: ``info`` entries written each step (and on reset; absent there: 0), name to dtype,
            shape ``[num_envs]``.
        make_kwargs: further keyword arguments of ``gymnasium.make`` (the env's own options).
        device: the device of the returned tensors.

    Raises:
        NRTError: ``num_envs`` below 1, or a space that is not a ``Box``.
    """

    def __init__(
        self,
        env_id: str,
        num_envs: int,
        *,
        max_episode_steps: int | None = None,
        info_keys: Mapping[str, torch.dtype] | None = None,
        make_kwargs: Mapping[str, Any] | None = None,
        device: Any = None,
    ) -> None:
        import gymnasium

        if num_envs < 1:
            raise NRTError(f"GymCopies({env_id!r}): num_envs must be positive, got {num_envs!r}")
        super().__init__(batch_size=torch.Size([num_envs]), device=device)
        self.env_id = env_id
        kwargs = dict(make_kwargs or {})
        self.envs = [gymnasium.make(env_id, max_episode_steps=max_episode_steps, **kwargs) for _ in range(num_envs)]
        obs_space, act_space = self.envs[0].observation_space, self.envs[0].action_space
        for name, space in (("observation", obs_space), ("action", act_space)):
            if not isinstance(space, gymnasium.spaces.Box):
                raise NRTError(f"GymCopies({env_id!r}): the {name} space must be a Box, got {space!r}")
        self.info_keys = dict(info_keys or {})
        n = num_envs
        obs_dtype = torch.from_numpy(np.zeros(0, dtype=obs_space.dtype)).dtype
        self.observation_spec = Composite(
            observation=Unbounded((n, *obs_space.shape), dtype=obs_dtype, device=self.device),
            **{k: Unbounded((n,), dtype=d, device=self.device) for k, d in self.info_keys.items()},
            shape=(n,),
            device=self.device,
        )
        low = torch.as_tensor(np.broadcast_to(act_space.low, (n, *act_space.shape)).copy())
        high = torch.as_tensor(np.broadcast_to(act_space.high, (n, *act_space.shape)).copy())
        self.action_spec = Bounded(low, high, (n, *act_space.shape), dtype=low.dtype, device=self.device)
        self.reward_spec = Unbounded((n, 1), dtype=torch.float32, device=self.device)
        self.done_spec = done_spec(torch.Size([n]), self.device)
        self._obs = np.zeros((n, *obs_space.shape), dtype=obs_space.dtype)
        self._info_np = {k: torch.zeros(0, dtype=d).numpy().dtype for k, d in self.info_keys.items()}

    def _out(self, obs: np.ndarray, info: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        out = {"observation": torch.from_numpy(obs.copy())}
        out.update({k: torch.from_numpy(v) for k, v in info.items()})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get("action").cpu().numpy()
        n = self.batch_size[0]
        reward = np.empty(n, dtype=np.float64)
        flags = np.empty((2, n), dtype=bool)
        info = {k: np.empty(n, dtype=d) for k, d in self._info_np.items()}
        for i, env in enumerate(self.envs):
            self._obs[i], reward[i], flags[0, i], flags[1, i], env_info = env.step(actions[i])
            for k, column in info.items():
                column[i] = env_info[k]
        terminated = torch.from_numpy(flags[0]).unsqueeze(-1)  # fresh arrays each step: no copy needed
        truncated = torch.from_numpy(flags[1]).unsqueeze(-1)
        out = self._out(self._obs, info)
        out.update(
            reward=torch.from_numpy(reward).to(torch.float32).unsqueeze(-1),
            terminated=terminated,
            truncated=truncated,
            done=terminated | truncated,
        )
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        seed = kwargs.get("seed")
        mask = None if tensordict is None else tensordict.get("_reset", None)
        which = range(self.batch_size[0]) if mask is None else mask.reshape(-1).nonzero().reshape(-1).tolist()
        info = {k: np.zeros(self.batch_size[0], dtype=d) for k, d in self._info_np.items()}
        for i in which:
            self._obs[i], env_info = self.envs[i].reset(seed=None if seed is None else seed + i)
            for k, column in info.items():
                column[i] = env_info.get(k, 0)
        out = self._out(self._obs, info)
        flag = torch.zeros(*self.batch_size, 1, dtype=torch.bool)
        out.update(terminated=flag, truncated=flag.clone(), done=flag.clone())
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        self.reset(seed=seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Closes every copy."""
        for env in self.envs:
            env.close()
        super().close(raise_if_closed=raise_if_closed)
