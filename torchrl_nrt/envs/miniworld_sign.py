"""The paper's 3D target tasks ``MiniworldSign`` and ``MiniworldSignWithTrap`` (section 5.1, A.4.2).

The world is the ``miniworld`` package's Sign world (``MiniWorld-Sign-v0``): a U-shaped set of rooms
holding a key and a box of each colour (blue, red, green). The agent sees a first-person RGB image
(partial observability) and acts with ``0`` turn left, ``1`` turn right, ``2`` move forward,
``3`` move back (45° turns, 0.7 m steps). Miniworld's own Sign task (touch the object the sign
names, episode over at the first touch) is replaced by the paper's:

* **MiniworldSign**: reach the red key, then the blue box, then the red box. Progress is
  sequential (reaching a target out of turn does nothing), like the machine ``sign.rm``
  (``0 -red_key-> 1 -blue_box-> 2 -red_box-> 3``). The reward is sparse: ``1000 · (max_steps −
  used_steps) / max_steps`` on the step the last target is reached (the episode then terminates),
  ``0`` on every other step. ``used_steps`` counts the steps taken in the episode, that one included.
* **MiniworldSignWithTrap**: the same, plus a trap region on the floor (drawn as a flat purple
  tile) that gives ``−10`` and terminates the episode at any stage (machine ``sign_with_trap.rm``,
  failing terminal state 4). Stepping into the trap wins over reaching a target on the same step.

Episodes are truncated after ``max_steps`` steps. The image is TorchRL's ``pixels`` entry (uint8,
``[obs_height, obs_width, 3]``).

**Labels.** Each step (and at reset) the env reads the simulator's entity positions and writes,
as float32 entries declared in its observation spec:

* ``dist_red_key``, ``dist_blue_box``, ``dist_red_box``: the horizontal distance (m) from the
  agent's centre to that entity's centre;
* ``in_trap`` (trap variant only): ``1.0`` when the agent's centre is inside the trap region.

A target counts as reached when its distance is below Miniworld's own "near" rule,
``entity radius + agent radius + 1.1 · forward step`` (1.74 m for a box, 1.91 m for the key), and
the labeler conditions returned with the env are exactly these comparisons (``in_trap > 0.5`` for
``trap``), so the env's own progress and the machine's state agree step for step.

**Options** (keyword arguments of :func:`~torchrl_nrt.envs.make_env`):

* ``max_steps`` (default 500, our choice): the step limit, also the ``max_steps`` of the reward;
* ``obs_width``, ``obs_height`` (default 80 × 60, Miniworld's): the size of the RGB observation;
* ``naive_shaping``: the paper's naive shaping baseline (Fig. 11), ``+10`` each time a target is
  reached (in order), on top of the task reward;
* ``categorical_action_encoding``: integer actions instead of TorchRL's default one-hot;
* trap variant: ``trap_region`` ``(min_x, max_x, min_z, max_z)`` in metres (default
  ``(6.5, 8.5, 3.5, 5.5)``, east of the start area, off the shortest route; our choice) and
  ``show_trap`` (draw the tile, default ``True``);
* ``seed``, ``device``: as for any TorchRL env.

**Display.** Miniworld renders with OpenGL through pyglet: on Linux run under an X server
(``xvfb-run -a python ...`` or ``Xvfb :99 & DISPLAY=:99``) or set ``PYGLET_HEADLESS=true`` for
EGL rendering without one. Neither ``miniworld`` nor pyglet is imported before an env is built.

Examples:
    >>> from torchrl_nrt.envs import list_envs
    >>> [name for name in list_envs() if name.startswith("Miniworld")]
    ['MiniworldSign', 'MiniworldSignWithTrap']
    >>> sign_conditions({"red_key": 1.9, "blue_box": 1.7, "red_box": 1.7}, trap=True)["trap"]
    {'key': 'in_trap', 'op': '>', 'value': 0.5}
"""

from __future__ import annotations

import functools
import math
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from torchrl_nrt.envs.registry import Built, EnvSpec, load_rm
from torchrl_nrt.errors import NRTError

__all__ = [
    "ACTIONS",
    "DEFAULT_TRAP_REGION",
    "SIGN_ENV_ID",
    "SPECS",
    "TARGETS",
    "SignTask",
    "make_miniworld_sign",
    "make_miniworld_sign_with_trap",
    "sign_conditions",
    "sign_wrapper",
]

#: The gymnasium id of the Miniworld world the tasks run in.
SIGN_ENV_ID = "MiniWorld-Sign-v0"
#: The action names, by action index (Miniworld's turn_left, turn_right, move_forward, move_back).
ACTIONS = ("turn_left", "turn_right", "move_forward", "move_back")
#: The targets in task order: (proposition, entity kind, colour).
TARGETS: tuple[tuple[str, str, str], ...] = (
    ("red_key", "key", "red"),
    ("blue_box", "box", "blue"),
    ("red_box", "box", "red"),
)
#: ``(min_x, max_x, min_z, max_z)`` of the default trap, in metres.
DEFAULT_TRAP_REGION = (6.5, 8.5, 3.5, 5.5)
TASK_REWARD = 1000.0
TRAP_REWARD = -10.0
SHAPING_BONUS = 10.0
TRAP_KEY = "in_trap"
_TRAP_COLOR = "purple"
_TRAP_HEIGHT = 0.01


def distance_key(proposition: str) -> str:
    """The entry holding the agent's distance to the target of ``proposition``."""
    return f"dist_{proposition}"


def sign_conditions(reach: Mapping[str, float], *, trap: bool) -> dict[str, dict[str, Any]]:
    """The labeler conditions: each target reached within its radius, and (``trap``) the trap.

    Args:
        reach: proposition → reach radius (m), as from :meth:`SignTask.reach_radii`.
        trap: add the ``trap`` proposition.
    """
    conditions: dict[str, dict[str, Any]] = {
        name: {"key": distance_key(name), "op": "<", "value": float(reach[name])} for name, _, _ in TARGETS
    }
    if trap:
        conditions["trap"] = {"key": TRAP_KEY, "op": ">", "value": 0.5}
    return conditions


# ---------------------------------------------------------------------------------------------
# The task logic: plain Python over the simulator's state (no gymnasium, no OpenGL needed).


def _find_target(world: Any, kind: str, color: str) -> Any:
    """The one entity of ``kind`` ("box" or "key") and ``color`` in the Miniworld ``world``."""
    from miniworld.entity import Box, Key
    from miniworld.objmesh import ObjMesh

    if kind == "box":
        found = [e for e in world.entities if isinstance(e, Box) and getattr(e, "color", None) == color]
    else:  # a key's colour is its mesh (meshes are cached by name, so identity is a name check)
        mesh = ObjMesh.get(f"key_{color}")
        found = [e for e in world.entities if isinstance(e, Key) and e.mesh is mesh]
    if len(found) != 1:
        raise NRTError(f"the Sign world holds {len(found)!r} {color} {kind}(s), expected exactly one")
    return found[0]


def _xz(pos: Any) -> np.ndarray:
    p = np.asarray(pos, dtype=np.float64)
    return np.array([p[0], p[2]])


def _check_region(region: Sequence[float]) -> tuple[float, float, float, float]:
    """``region`` as four finite floats with ``min < max`` on both axes.

    Raises:
        NRTError: on anything else.
    """
    try:
        values = tuple(float(v) for v in region)
    except (TypeError, ValueError):
        raise NRTError(f"trap_region must be four numbers (min_x, max_x, min_z, max_z), got {region!r}") from None
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise NRTError(f"trap_region must be four finite numbers (min_x, max_x, min_z, max_z), got {region!r}")
    min_x, max_x, min_z, max_z = values
    if not (min_x < max_x and min_z < max_z):
        raise NRTError(f"trap_region needs min_x < max_x and min_z < max_z, got {region!r}")
    return values  # type: ignore[return-value]


@dataclass
class SignTask:
    """The sequential Sign task over a Miniworld Sign world: progress, reward, trap, info entries.

    Args:
        max_steps: the step limit (also the ``max_steps`` of the reward).
        trap_region: ``(min_x, max_x, min_z, max_z)`` of the trap, or ``None`` for no trap.
        naive_shaping: pay ``+10`` each time a target is reached.

    Attributes:
        stage: how many targets have been reached this episode (0 to 3).
    """

    max_steps: int
    trap_region: tuple[float, float, float, float] | None = None
    naive_shaping: bool = False
    stage: int = 0
    _targets: dict[str, Any] = field(default_factory=dict, init=False, repr=False)

    def info_keys(self) -> list[str]:
        """The entries :meth:`info` writes, in order."""
        keys = [distance_key(name) for name, _, _ in TARGETS]
        return [*keys, TRAP_KEY] if self.trap_region is not None else keys

    def bind(self, world: Any) -> None:
        """Finds the target entities of a freshly generated ``world``."""
        self._targets = {name: _find_target(world, kind, color) for name, kind, color in TARGETS}

    def reach_radii(self, world: Any) -> dict[str, float]:
        """Proposition → reach radius: Miniworld's ``near`` rule, rounded to float32."""
        self.bind(world)
        margin = world.agent.radius + 1.1 * world.max_forward_step
        return {name: float(np.float32(ent.radius + margin)) for name, ent in self._targets.items()}

    def distances(self, world: Any) -> dict[str, np.float32]:
        """Proposition → horizontal distance (float32) from the agent to that target."""
        agent = _xz(world.agent.pos)
        return {name: np.float32(np.linalg.norm(_xz(ent.pos) - agent)) for name, ent in self._targets.items()}

    def in_trap(self, world: Any) -> bool:
        """Whether the agent's centre is inside the trap region (``False`` without a trap)."""
        if self.trap_region is None:
            return False
        x, z = _xz(world.agent.pos)
        min_x, max_x, min_z, max_z = self.trap_region
        return bool(min_x <= x <= max_x and min_z <= z <= max_z)

    def info(self, world: Any) -> dict[str, np.float32]:
        """The label entries of the current state."""
        out = {distance_key(name): d for name, d in self.distances(world).items()}
        if self.trap_region is not None:
            out[TRAP_KEY] = np.float32(self.in_trap(world))
        return out

    def reset(self, world: Any) -> dict[str, np.float32]:
        """Starts an episode in a freshly generated ``world``; returns its info entries."""
        self.bind(world)
        self.stage = 0
        return self.info(world)

    def step(self, world: Any, reach: Mapping[str, float]) -> tuple[float, bool, bool, dict[str, np.float32]]:
        """Scores the state the simulator has just moved to.

        Args:
            world: the Miniworld world, after its step.
            reach: proposition → reach radius (:meth:`reach_radii`).

        Returns:
            ``(reward, terminated, truncated, info)``.
        """
        info = self.info(world)
        used = int(world.step_count)
        reward, terminated = 0.0, False
        if self.trap_region is not None and info[TRAP_KEY] > 0.5:
            reward, terminated = TRAP_REWARD, True
        elif self.stage < len(TARGETS):
            name = TARGETS[self.stage][0]
            if info[distance_key(name)] < np.float32(reach[name]):
                reward, terminated = self._advance(used)
        truncated = not terminated and used >= self.max_steps
        return reward, terminated, truncated, info

    def _advance(self, used: int) -> tuple[float, bool]:
        """Moves to the next target; returns the reward and whether the task is complete."""
        self.stage += 1
        reward = SHAPING_BONUS if self.naive_shaping else 0.0
        done = self.stage == len(TARGETS)
        if done:
            reward += TASK_REWARD * (self.max_steps - used) / self.max_steps
        return reward, done


# ---------------------------------------------------------------------------------------------
# The gymnasium wrapper (defined on first use: gymnasium is an optional dependency).


def _add_trap_tile(world: Any, region: tuple[float, float, float, float]) -> None:
    """Draws the trap as a flat tile; it never collides (its radius is -inf)."""
    from miniworld.entity import Box

    min_x, max_x, min_z, max_z = region
    tile = Box(color=_TRAP_COLOR, size=(max_x - min_x, _TRAP_HEIGHT, max_z - min_z))
    tile.pos = np.array([(min_x + max_x) / 2, 0.0, (min_z + max_z) / 2])
    tile.dir = 0.0
    tile.radius = -math.inf  # Miniworld collides when distance < r1 + r2: never with this tile
    tile.randomize(world.params, None)
    world.entities.append(tile)


@functools.cache
def _wrapper_class() -> type:
    import gymnasium as gym

    class SignTaskWrapper(gym.Wrapper):
        """Runs :class:`SignTask` on ``MiniWorld-Sign-v0``; Miniworld's own reward and ending are dropped."""

        def __init__(self, env: gym.Env, task: SignTask, *, show_trap: bool = True) -> None:
            super().__init__(env)
            self.task = task
            self.show_trap = show_trap
            self.world = env.unwrapped
            self.world.max_episode_steps = task.max_steps
            self.reach = task.reach_radii(self.world)
            self.observation_space = env.observation_space["obs"]
            self.action_space = gym.spaces.Discrete(len(ACTIONS))

        def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
            obs, _ = self.env.reset(seed=seed, options=options)
            image = obs["obs"]
            if self.show_trap and self.task.trap_region is not None:
                _add_trap_tile(self.world, self.task.trap_region)
                image = self.world.render_obs()
            return image, self.task.reset(self.world)

        def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
            action = int(action)
            if not 0 <= action < len(ACTIONS):
                raise NRTError(f"action must be in 0..{len(ACTIONS) - 1} {ACTIONS!r}, got {action!r}")
            obs, _, _, _, _ = self.env.step(action)
            reward, terminated, truncated, info = self.task.step(self.world, self.reach)
            return obs["obs"], reward, terminated, truncated, info

    return SignTaskWrapper


def sign_wrapper(env: Any) -> Any:
    """The task wrapper inside an env built here (its ``.task``, ``.world`` and ``.reach``).

    ``env`` is what :func:`~torchrl_nrt.envs.make_env` returned (a ``TransformedEnv`` or the bare
    ``GymWrapper``), in this process. Scripted policies and tests read the simulator through it.

    Raises:
        NRTError: ``env`` is not a Miniworld Sign env of this module.
    """
    base = getattr(env, "base_env", env)
    gym_env = getattr(base, "_env", None)
    while gym_env is not None:
        if type(gym_env).__name__ == "SignTaskWrapper":
            return gym_env
        gym_env = getattr(gym_env, "env", None)
    raise NRTError(f"{type(env).__name__!r} is not a Miniworld Sign env built by torchrl_nrt.envs")


# ---------------------------------------------------------------------------------------------
# Builders.


def _check_positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise NRTError(f"{name} must be a positive integer, got {value!r}")
    return value


def _check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise NRTError(f"{name} must be True or False, got {value!r}")
    return value


def _require_display() -> None:
    """Fails early, with the fix, where pyglet would find no display."""
    headless = os.environ.get("PYGLET_HEADLESS", "").lower() in ("1", "true", "yes")
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY") and not headless:
        raise NRTError(
            "Miniworld renders with OpenGL and needs a display: run under `xvfb-run -a`, start `Xvfb :99` "
            "and set DISPLAY=':99', or set PYGLET_HEADLESS='true' (EGL); DISPLAY is unset"
        )


def _import_miniworld() -> None:
    try:
        import miniworld  # noqa: F401  (registers MiniWorld-Sign-v0 with gymnasium)
    except ModuleNotFoundError as err:
        raise ModuleNotFoundError(
            f"the Miniworld envs need the 'miniworld' package (pip install 'torchrl-nrt[miniworld]'): {err}",
            name=err.name,
        ) from err


def _build(
    name: str,
    task: SignTask,
    *,
    obs_width: int,
    obs_height: int,
    show_trap: bool,
    categorical_action_encoding: bool,
    seed: int | None,
    device: Any,
) -> Built:
    """The ``GymWrapper`` over the wrapped Sign world, its info reader, machine and conditions."""
    from torchrl.data import Unbounded
    from torchrl.envs.libs.gym import GymWrapper, default_info_dict_reader

    _require_display()
    _import_miniworld()
    import gymnasium as gym
    import torch

    sim = gym.make(SIGN_ENV_ID, obs_width=obs_width, obs_height=obs_height, disable_env_checker=True)
    wrapped = _wrapper_class()(sim, task, show_trap=show_trap)
    env = GymWrapper(wrapped, device=device, categorical_action_encoding=categorical_action_encoding)
    keys = task.info_keys()
    env.set_info_dict_reader(default_info_dict_reader(keys, spec=[Unbounded((), dtype=torch.float32) for _ in keys]))
    if seed is not None:
        env.set_seed(seed)
    return Built(
        env=env, rm=load_rm(name), conditions=sign_conditions(wrapped.reach, trap=task.trap_region is not None)
    )


def make_miniworld_sign(
    *,
    max_steps: int = 500,
    obs_width: int = 80,
    obs_height: int = 60,
    naive_shaping: bool = False,
    categorical_action_encoding: bool = False,
    seed: int | None = None,
    device: Any = None,
) -> Built:
    """Miniworld Sign: red key, then blue box, then red box (see the module docstring).

    Args:
        max_steps: the step limit and the ``max_steps`` of the reward.
        obs_width: width of the RGB observation, in pixels.
        obs_height: height of the RGB observation, in pixels.
        naive_shaping: ``+10`` each time a target is reached (the paper's naive baseline).
        categorical_action_encoding: integer actions instead of one-hot.
        seed: seeds the start pose.
        device: the TorchRL env's device.

    Raises:
        NRTError: a bad option, or no display to render with.
    """
    task = SignTask(
        max_steps=_check_positive_int("max_steps", max_steps), naive_shaping=_check_bool("naive_shaping", naive_shaping)
    )
    return _build(
        "MiniworldSign",
        task,
        obs_width=_check_positive_int("obs_width", obs_width),
        obs_height=_check_positive_int("obs_height", obs_height),
        show_trap=False,
        categorical_action_encoding=_check_bool("categorical_action_encoding", categorical_action_encoding),
        seed=seed,
        device=device,
    )


def make_miniworld_sign_with_trap(
    *,
    max_steps: int = 500,
    obs_width: int = 80,
    obs_height: int = 60,
    trap_region: Sequence[float] = DEFAULT_TRAP_REGION,
    show_trap: bool = True,
    naive_shaping: bool = False,
    categorical_action_encoding: bool = False,
    seed: int | None = None,
    device: Any = None,
) -> Built:
    """Miniworld Sign with a trap: ``-10`` and the end of the episode at any stage.

    Args:
        max_steps: the step limit and the ``max_steps`` of the reward.
        obs_width: width of the RGB observation, in pixels.
        obs_height: height of the RGB observation, in pixels.
        trap_region: ``(min_x, max_x, min_z, max_z)`` of the trap, in metres.
        show_trap: draw the trap as a flat tile on the floor.
        naive_shaping: ``+10`` each time a target is reached (the paper's naive baseline).
        categorical_action_encoding: integer actions instead of one-hot.
        seed: seeds the start pose.
        device: the TorchRL env's device.

    Raises:
        NRTError: a bad option, or no display to render with.
    """
    task = SignTask(
        max_steps=_check_positive_int("max_steps", max_steps),
        trap_region=_check_region(trap_region),
        naive_shaping=_check_bool("naive_shaping", naive_shaping),
    )
    return _build(
        "MiniworldSignWithTrap",
        task,
        obs_width=_check_positive_int("obs_width", obs_width),
        obs_height=_check_positive_int("obs_height", obs_height),
        show_trap=_check_bool("show_trap", show_trap),
        categorical_action_encoding=_check_bool("categorical_action_encoding", categorical_action_encoding),
        seed=seed,
        device=device,
    )


#: the Miniworld Sign tasks' records (registered by :mod:`torchrl_nrt.envs`)
SPECS = (
    EnvSpec("MiniworldSign", make_miniworld_sign, "sign.rm", paired_source="TextSign", simulator=SIGN_ENV_ID),
    EnvSpec(
        "MiniworldSignWithTrap", make_miniworld_sign_with_trap, "sign_with_trap.rm", paired_source="SignWithTrap",
        simulator=SIGN_ENV_ID,
    ),
)  # fmt: skip
