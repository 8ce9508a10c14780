"""NChain tasks (paper A.4.1 and A.4.3) as batched TorchRL envs of pure tensor ops.

**NChain-5, NChain-9** (A.4.1): a line of ``n`` cells; actions 0 forward, 1 backward, 2 grab. The
agent starts on checkpoint ``g`` in the middle; ``a`` and then the flag ``b`` lie forward, ``c`` and
``d`` backward (five evenly spaced checkpoints, every cell for n = 5, every other cell for n = 9, so
both chains have the same machine, the paper's A.2.2 structure). Grabbing on the flag pays
``1 − used_steps / max_steps`` and ends the episode; a grab elsewhere does nothing.

**NChain-F** (A.4.3, Fig. 12): the MuJoCo source. Actions 0 forward, 1 backward; checkpoints A..F
every ``spacing`` cells from the start; reaching F pays ``1000 · (max_steps − used_steps) / max_steps``
(Eq. 12) and ends the episode. Its machine (checkpoint passed: A, B, ..., F) has one more state than
the sparse MuJoCo machine, which it is homomorphic to.

State (``position``, ``used_steps``) lives in the tensordict, declared in the specs, so partial
resets and batched workers need nothing more. Observations: ``observation`` (one-hot position,
float32), ``position`` (int64) and, for the 5/9 chains, ``grabbed`` (the agent grabbed this step);
the ``grab`` proposition is a grab on the flag cell.

Examples:
    >>> import torch
    >>> from torchrl_nrt.envs import make_env
    >>> env = make_env("NChain-5", batch_size=[2])
    >>> td = env.reset()
    >>> td["position"].tolist(), td["rm_state"].tolist()
    ([2, 2], [0, 0])
    >>> td = env.step(td.set("action", torch.tensor([0, 1])))["next"]
    >>> td["position"].tolist(), td["rm_state"].tolist()  # onto 'a' (state 1) and onto 'c' (state 3)
    ([3, 1], [1, 3])
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_nrt.envs._specs import done_spec
from torchrl_nrt.envs.registry import Built, EnvSpec, load_rm
from torchrl_nrt.errors import NRTError

__all__ = ["SPECS", "NChainEnv", "NChainFEnv"]

FORWARD, BACKWARD, GRAB = 0, 1, 2


class _ChainBase(EnvBase):
    """Shared specs and stepping of the chain envs; subclasses define the start, the goal and the reward."""

    num_actions = 2

    def __init__(self, n: int, max_steps: int, batch_size: Sequence[int], device: Any, seed: int | None) -> None:
        if n < 2 or max_steps < 1:
            raise NRTError(
                f"{type(self).__name__} needs n >= 2 and max_steps >= 1, got n={n!r}, max_steps={max_steps!r}"
            )
        super().__init__(batch_size=torch.Size(batch_size), device=device)
        self.n = n
        self.max_steps = max_steps
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    def _make_specs(self) -> None:
        shape = self.batch_size
        cells = Bounded(0, self.n - 1, shape=shape, dtype=torch.int64, device=self.device)
        steps = Bounded(0, self.max_steps, shape=shape, dtype=torch.int64, device=self.device)
        obs = Composite(
            observation=Bounded(0, 1, shape=(*shape, self.n), dtype=torch.float32, device=self.device),
            position=cells.clone(),
            used_steps=steps.clone(),
            shape=shape,
            device=self.device,
        )
        self._extra_observation_specs(obs)
        self.observation_spec = obs
        self.state_spec = Composite(position=cells, used_steps=steps, shape=shape, device=self.device)
        self.action_spec = Categorical(self.num_actions, shape=shape, dtype=torch.int64, device=self.device)
        self.reward_spec = Unbounded(shape=(*shape, 1), device=self.device)
        self.done_spec = done_spec(shape, self.device)

    def _extra_observation_specs(self, obs: Composite) -> None:
        """Adds subclass observation entries."""

    def _observe(self, position: torch.Tensor, used: torch.Tensor) -> dict[str, torch.Tensor]:
        return {
            "observation": torch.nn.functional.one_hot(position, self.n).to(torch.float32),
            "position": position,
            "used_steps": used,
        }

    def _start(self) -> int:
        raise NotImplementedError

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        position = torch.full(self.batch_size, self._start(), dtype=torch.int64, device=self.device)
        used = torch.zeros_like(position)
        out = TensorDict(self._observe(position, used), batch_size=self.batch_size, device=self.device)
        flags = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        out.update({"done": flags, "terminated": flags.clone(), "truncated": flags.clone()})
        self._reset_extras(out)
        return out

    def _reset_extras(self, out: TensorDictBase) -> None:
        """Writes subclass reset entries."""

    def _move(self, position: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        delta = (action == FORWARD).to(torch.int64) - (action == BACKWARD).to(torch.int64)
        return (position + delta).clamp(0, self.n - 1)

    def _finish(
        self, position: torch.Tensor, used: torch.Tensor, success: torch.Tensor, reward: torch.Tensor
    ) -> TensorDictBase:
        out = TensorDict(self._observe(position, used), batch_size=self.batch_size, device=self.device)
        truncated = (used >= self.max_steps) & ~success
        out.update(
            {
                "reward": reward.unsqueeze(-1).to(torch.float32),
                "terminated": success.unsqueeze(-1),
                "truncated": truncated.unsqueeze(-1),
                "done": (success | truncated).unsqueeze(-1),
            }
        )
        return out

    def _set_seed(self, seed: int | None) -> None:
        return None  # the dynamics are deterministic


class NChainEnv(_ChainBase):
    """NChain(n) of A.4.1: forward/backward/grab on a line of ``n`` cells, flag at the far end.

    Args:
        n: the chain length (odd, at least 5; checkpoints every ``(n - 1) // 4`` cells).

    Keyword Args:
        max_steps: the episode limit (truncation) and the denominator of the reward.
        batch_size: the env batch size.
        device: the device of every tensor.
        seed: unused (deterministic dynamics), accepted for a uniform interface.
    """

    num_actions = 3

    def __init__(
        self,
        n: int = 5,
        *,
        max_steps: int = 50,
        batch_size: Sequence[int] = (),
        device: Any = None,
        seed: int | None = None,
    ) -> None:
        if n < 5 or (n - 1) % 4:
            raise NRTError(f"NChain needs n = 4k + 1 >= 5 (five evenly spaced checkpoints), got n={n!r}")
        super().__init__(n, max_steps, batch_size, device, seed)

    @property
    def checkpoints(self) -> dict[str, int]:
        """Checkpoint name -> cell: ``d, c, g, a, b`` evenly from the first cell to the last."""
        step = (self.n - 1) // 4
        return {name: i * step for i, name in enumerate("dcgab")}

    def _start(self) -> int:
        return self.checkpoints["g"]

    def _extra_observation_specs(self, obs: Composite) -> None:
        obs["grabbed"] = Categorical(2, shape=self.batch_size, dtype=torch.bool, device=self.device)

    def _reset_extras(self, out: TensorDictBase) -> None:
        out["grabbed"] = torch.zeros(self.batch_size, dtype=torch.bool, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        position, used, action = tensordict["position"], tensordict["used_steps"] + 1, tensordict["action"]
        grabbed = action == GRAB
        position = self._move(position, action)
        success = grabbed & (position == self.checkpoints["b"])
        reward = torch.where(success, 1.0 - used.to(torch.float32) / self.max_steps, 0.0)
        out = self._finish(position, used, success, reward)
        out["grabbed"] = grabbed
        return out


class NChainFEnv(_ChainBase):
    """NChain-F of A.4.3: walk forward past checkpoints A..F; F pays Eq. 12.

    Keyword Args:
        spacing: cells between consecutive checkpoints (A is ``spacing`` cells from the start).
        max_steps: the episode limit (truncation) and the denominator of the reward.
        goal_reward: the reward scale (1000 in the paper).
        batch_size: the env batch size.
        device: the device of every tensor.
        seed: unused (deterministic dynamics), accepted for a uniform interface.
    """

    def __init__(
        self,
        *,
        spacing: int = 2,
        max_steps: int = 100,
        goal_reward: float = 1000.0,
        batch_size: Sequence[int] = (),
        device: Any = None,
        seed: int | None = None,
    ) -> None:
        if spacing < 1:
            raise NRTError(f"NChain-F needs spacing >= 1, got {spacing!r}")
        self.spacing = spacing
        self.goal_reward = goal_reward
        super().__init__(6 * spacing + 1, max_steps, batch_size, device, seed)

    @property
    def checkpoints(self) -> dict[str, int]:
        """Checkpoint name -> cell."""
        return {name: (i + 1) * self.spacing for i, name in enumerate("ABCDEF")}

    def _start(self) -> int:
        return 0

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        position, used = tensordict["position"], tensordict["used_steps"] + 1
        position = self._move(position, tensordict["action"])
        success = position >= self.checkpoints["F"]
        reward = torch.where(
            success, self.goal_reward * (self.max_steps - used).to(torch.float32) / self.max_steps, 0.0
        )
        return self._finish(position, used, success, reward)


def _at(cell: int) -> dict[str, Any]:
    return {"key": "position", "op": "==", "value": cell}


def _make_nchain(
    n: int, *, max_steps: int = 50, batch_size: Sequence[int] = (), device: Any = None, seed: int | None = None
) -> Built:
    """NChain with ``n`` cells (A.4.1: 5 is the source, 9 the target)."""
    env = NChainEnv(n, max_steps=max_steps, batch_size=batch_size, device=device, seed=seed)
    conditions: dict[str, Any] = {name: _at(cell) for name, cell in env.checkpoints.items()}
    # 'grab' is "took the flag": a grab on the flag cell (on NChain-9 the machine can be in state 2 one
    # cell short of the flag, where a grab must not count)
    conditions["grab"] = {"all": [{"key": "grabbed", "op": "==", "value": 1}, _at(env.checkpoints["b"])]}
    return Built(env=env, rm=load_rm(f"NChain-{n}"), conditions=conditions)


def make_nchain_f(
    *,
    spacing: int = 2,
    max_steps: int = 100,
    goal_reward: float = 1000.0,
    batch_size: Sequence[int] = (),
    device: Any = None,
    seed: int | None = None,
) -> Built:
    """NChain-F (A.4.3 source of the MuJoCo experiment)."""
    env = NChainFEnv(
        spacing=spacing, max_steps=max_steps, goal_reward=goal_reward, batch_size=batch_size, device=device, seed=seed
    )
    conditions = {name: {"key": "position", "op": ">=", "value": cell} for name, cell in env.checkpoints.items()}
    return Built(env=env, rm=load_rm("NChain-F"), conditions=conditions)


_CHAIN = ("a", "b", "c", "d", "g")  # positions on one chain: never two at once
_KEYS = ("position", "rm_state")
#: the chain tasks' records (registered by :mod:`torchrl_nrt.envs`)
SPECS = (
    EnvSpec("NChain-5", functools.partial(_make_nchain, 5), "nchain.rm", exclusive=(_CHAIN,), state_keys=_KEYS),
    EnvSpec(
        "NChain-9", functools.partial(_make_nchain, 9), "nchain.rm", exclusive=(_CHAIN,), paired_source="NChain-5",
        state_keys=_KEYS,
    ),
    EnvSpec("NChain-F", make_nchain_f, "nchain_f.rm", state_keys=_KEYS),
)  # fmt: skip
