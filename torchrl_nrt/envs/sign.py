"""TextSign and SignWithTrap (paper 5.1, A.4.2, Fig. 10) as batched TorchRL grid envs.

A fully observed ``size × size`` grid; actions 0 up, 1 down, 2 left, 3 right (moves into a wall
stay put). The agent must take the red key, then the blue box, then the red box: stepping onto
the next object in that order takes it (objects out of order stay where they are). Taking the last
one pays Eq. 12, ``1000 · (max_steps − used_steps) / max_steps``, and ends the episode.
``SignWithTrap`` adds a trap cell: stepping on it pays −10 and ends the episode at any stage.
``naive_shaping=True`` is the paper's Fig. 11 baseline: +10 each time an object is taken.

Observation: ``observation`` is float32 ``[5, size, size]`` planes (agent, red key, blue box, red
box, trap), with objects already taken cleared; ``position`` (row, col), ``progress`` (objects
taken, 0..3) and one bool entry per object, true on the step the agent stands on it
(``on_red_key``, ``on_blue_box``, ``on_red_box``, ``on_trap``), which the labeler reads.

Examples:
    >>> import torch
    >>> from torchrl_nrt.envs import make_env
    >>> env = make_env("TextSign")
    >>> td = env.reset()
    >>> td["position"].tolist(), td["observation"].shape
    ([0, 0], torch.Size([5, 5, 5]))
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_nrt.envs._specs import done_spec
from torchrl_nrt.envs.registry import Built, EnvSpec, load_rm
from torchrl_nrt.errors import NRTError

__all__ = ["DEFAULT_LAYOUT", "SPECS", "SignEnv"]

OBJECTS = ("red_key", "blue_box", "red_box")
#: cell of each item on the default 5×5 grid, (row, col)
DEFAULT_LAYOUT: dict[str, tuple[int, int]] = {
    "start": (0, 0),
    "red_key": (4, 0),
    "blue_box": (4, 4),
    "red_box": (0, 4),
    "trap": (2, 2),
}
_MOVES = torch.tensor([[-1, 0], [1, 0], [0, -1], [0, 1]])


class SignEnv(EnvBase):
    """The grid Sign task, batched.

    Keyword Args:
        size: the grid side.
        layout: cells of ``start``, ``red_key``, ``blue_box``, ``red_box`` and (with ``trap=True``) ``trap``.
        trap: add the trap cell (SignWithTrap).
        max_steps: the episode limit (truncation) and the denominator of Eq. 12.
        naive_shaping: +10 each time an object is taken (the paper's naive baseline).
        batch_size: the env batch size.
        device: the device of every tensor.
        seed: unused (deterministic dynamics), accepted for a uniform interface.
    """

    def __init__(
        self,
        *,
        size: int = 5,
        layout: Mapping[str, Sequence[int]] | None = None,
        trap: bool = False,
        max_steps: int = 100,
        naive_shaping: bool = False,
        batch_size: Sequence[int] = (),
        device: Any = None,
        seed: int | None = None,
    ) -> None:
        super().__init__(batch_size=torch.Size(batch_size), device=device)
        self.size = size
        self.trap = trap
        self.max_steps = max_steps
        self.naive_shaping = naive_shaping
        self.layout = self._check_layout(dict(DEFAULT_LAYOUT if layout is None else layout))
        cells = [self.layout[name] for name in OBJECTS]
        self.register_buffer("_objects", torch.tensor(cells, dtype=torch.int64, device=self.device))
        trap_cell = self.layout.get("trap", (-1, -1)) if trap else (-1, -1)
        self.register_buffer("_trap", torch.tensor(trap_cell, dtype=torch.int64, device=self.device))
        self.register_buffer("_moves", _MOVES.to(self.device))
        self.register_buffer("_object_index", torch.arange(len(OBJECTS), device=self.device))
        static = torch.zeros(len(OBJECTS) + 1, size, size, device=self.device)  # object planes, then the trap
        for k, name in enumerate(OBJECTS):
            static[(k, *self.layout[name])] = 1.0
        if trap:
            static[(len(OBJECTS), *self.layout["trap"])] = 1.0
        self.register_buffer("_object_planes", static[: len(OBJECTS)].clone())
        self.register_buffer("_trap_plane", static[len(OBJECTS) :].clone())
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    def _check_layout(self, layout: dict[str, Sequence[int]]) -> dict[str, tuple[int, int]]:
        needed = ["start", *OBJECTS] + (["trap"] if self.trap else [])
        missing = [k for k in needed if k not in layout]
        if missing or self.size < 2 or self.max_steps < 1:
            raise NRTError(
                f"SignEnv needs size >= 2, max_steps >= 1 and cells for {needed!r}; missing {missing!r} "
                f"(size={self.size!r}, max_steps={self.max_steps!r})"
            )
        out = {k: (int(layout[k][0]), int(layout[k][1])) for k in needed}
        bad = {k: v for k, v in out.items() if not all(0 <= c < self.size for c in v)}
        if bad or len(set(out.values())) != len(out):
            raise NRTError(
                f"SignEnv layout cells must be distinct and inside the {self.size}x{self.size} grid, got {out!r}"
            )
        return out

    def _make_specs(self) -> None:
        shape, dev = self.batch_size, self.device
        flag = Categorical(2, shape=shape, dtype=torch.bool, device=dev)
        obs = Composite(
            observation=Bounded(0, 1, shape=(*shape, 5, self.size, self.size), dtype=torch.float32, device=dev),
            position=Bounded(0, self.size - 1, shape=(*shape, 2), dtype=torch.int64, device=dev),
            progress=Bounded(0, len(OBJECTS), shape=shape, dtype=torch.int64, device=dev),
            used_steps=Bounded(0, self.max_steps, shape=shape, dtype=torch.int64, device=dev),
            shape=shape,
            device=dev,
        )
        for name in (*OBJECTS, "trap"):
            obs[f"on_{name}"] = flag.clone()
        self.observation_spec = obs
        self.state_spec = Composite(
            position=obs["position"].clone(),
            progress=obs["progress"].clone(),
            used_steps=obs["used_steps"].clone(),
            shape=shape,
            device=dev,
        )
        self.action_spec = Categorical(4, shape=shape, dtype=torch.int64, device=dev)
        self.reward_spec = Unbounded(shape=(*shape, 1), device=dev)
        self.done_spec = done_spec(shape, dev)

    def _observe(self, position: torch.Tensor, progress: torch.Tensor, used: torch.Tensor) -> TensorDict:
        on = (position.unsqueeze(-2) == self._objects).all(-1)  # [..., 3]
        on_trap = (position == self._trap).all(-1)
        batch = position.shape[:-1]
        cell = (position[..., 0] * self.size + position[..., 1]).unsqueeze(-1)
        agent = torch.zeros((*batch, self.size * self.size), device=self.device).scatter_(-1, cell, 1.0)
        remaining = (progress.unsqueeze(-1) <= self._object_index).to(torch.float32)  # objects not yet taken
        objects = remaining[..., :, None, None] * self._object_planes
        trap = self._trap_plane.expand(*batch, 1, self.size, self.size)
        planes = torch.cat([agent.view(*batch, 1, self.size, self.size), objects, trap], dim=-3)
        out = {
            "observation": planes, "position": position, "progress": progress, "used_steps": used, "on_trap": on_trap
        }
        out.update({f"on_{name}": on[..., k] for k, name in enumerate(OBJECTS)})
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        start = torch.tensor(self.layout["start"], dtype=torch.int64, device=self.device)
        position = start.expand(*self.batch_size, 2).clone()
        zeros = torch.zeros(self.batch_size, dtype=torch.int64, device=self.device)
        out = self._observe(position, zeros, zeros.clone())
        flags = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        out.update({"done": flags, "terminated": flags.clone(), "truncated": flags.clone()})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        position = (tensordict["position"] + self._moves[tensordict["action"]]).clamp(0, self.size - 1)
        progress, used = tensordict["progress"], tensordict["used_steps"] + 1
        target = self._objects[progress.clamp(max=len(OBJECTS) - 1)]
        took = (position == target).all(-1) & (progress < len(OBJECTS))
        progress = progress + took.to(torch.int64)
        success = progress == len(OBJECTS)
        trapped = (position == self._trap).all(-1) & ~success
        reward = torch.where(success, 1000.0 * (self.max_steps - used).to(torch.float32) / self.max_steps, 0.0)
        reward = torch.where(trapped, -10.0, reward)
        if self.naive_shaping:
            reward = reward + 10.0 * took.to(torch.float32)
        out = self._observe(position, progress, used)
        terminated = success | trapped
        truncated = (used >= self.max_steps) & ~terminated
        out.update(
            {
                "reward": reward.unsqueeze(-1),
                "terminated": terminated.unsqueeze(-1),
                "truncated": truncated.unsqueeze(-1),
                "done": (terminated | truncated).unsqueeze(-1),
            }
        )
        return out

    def _set_seed(self, seed: int | None) -> None:
        return None  # the dynamics are deterministic


def _conditions(trap: bool) -> dict[str, dict[str, Any]]:
    names = [*OBJECTS, "trap"] if trap else list(OBJECTS)
    return {name: {"key": f"on_{name}", "op": "==", "value": 1} for name in names}


def _make_sign(
    name: str,
    trap: bool,
    *,
    size: int = 5,
    layout: Mapping[str, Sequence[int]] | None = None,
    max_steps: int = 100,
    naive_shaping: bool = False,
    batch_size: Sequence[int] = (),
    device: Any = None,
    seed: int | None = None,
) -> Built:
    """TextSign (``trap=False``, the grid source of the Sign experiment) or SignWithTrap (Fig. 10)."""
    env = SignEnv(
        size=size,
        layout=layout,
        trap=trap,
        max_steps=max_steps,
        naive_shaping=naive_shaping,
        batch_size=batch_size,
        device=device,
        seed=seed,
    )
    return Built(env=env, rm=load_rm(name), conditions=_conditions(trap))


_KEYS = ("position", "progress", "rm_state")
#: the grid Sign tasks' records (registered by :mod:`torchrl_nrt.envs`)
SPECS = (
    EnvSpec("TextSign", functools.partial(_make_sign, "TextSign", False), "sign.rm", state_keys=_KEYS),
    EnvSpec("SignWithTrap", functools.partial(_make_sign, "SignWithTrap", True), "sign_with_trap.rm", state_keys=_KEYS),
)
