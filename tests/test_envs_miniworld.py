"""MiniworldSign and MiniworldSignWithTrap: specs, scripted episodes, trap, labels, options.

The module starts its own virtual X display when ``DISPLAY`` is unset (see ``miniworld_display``).
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Iterator

import numpy as np
import pytest
import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from torchrl_nrt.envs import load_rm, make_env
from torchrl_nrt.envs.miniworld_sign import DEFAULT_TRAP_REGION, sign_wrapper
from torchrl_nrt.envs.registry import build
from torchrl_nrt.errors import NRTError
from torchrl_nrt.transforms import LabelingTransform

from .miniworld_display import virtual_display

NAMES = ("MiniworldSign", "MiniworldSignWithTrap")
MAX_STEPS = 120
SMALL = {"obs_width": 32, "obs_height": 24}  # rendering cost grows with the image; the task does not care
# RM state -> waypoints (x, z) ending at the stage's target; the waypoints keep clear of the other keys
SIGN_ROUTE = {0: [(1.0, 5.0)], 1: [(1.0, 1.0)], 2: [(5.0, 3.0), (9.0, 1.0)]}
TRAP_CENTRE = (
    (DEFAULT_TRAP_REGION[0] + DEFAULT_TRAP_REGION[1]) / 2,
    (DEFAULT_TRAP_REGION[2] + DEFAULT_TRAP_REGION[3]) / 2,
)


@pytest.fixture(scope="module", autouse=True)
def display() -> Iterator[str | None]:
    with virtual_display() as name:
        yield name


# --- a scripted policy that steers with the simulator's positions ----------------------------


def greedy_action(world, goal: tuple[float, float]) -> int:
    """Turns toward, then steps along, the free heading whose next step ends closest to ``goal``."""
    agent = world.agent
    best, best_cost = None, math.inf
    for k in (0, 1, -1, 2, -2, 3, -3, 4):  # heading offsets in 45° turns (left is positive)
        heading = agent.dir + k * math.pi / 4
        nxt = agent.pos + world.max_forward_step * np.array([math.cos(heading), 0.0, -math.sin(heading)])
        if world.intersect(agent, nxt, agent.radius):
            continue
        cost = math.hypot(goal[0] - nxt[0], goal[1] - nxt[2]) + 0.05 * abs(k)
        if cost < best_cost:
            best, best_cost = k, cost
    if best is None:
        return 3  # boxed in: move back
    return 2 if best == 0 else 0 if best > 0 else 1


class RoutePolicy:
    """Follows ``route[rm_state]`` (waypoints, then the target), reading the RM state from the tensordict."""

    def __init__(self, env: EnvBase, route: dict[int, list[tuple[float, float]]]) -> None:
        self.env = env
        self.world = sign_wrapper(env).world
        self.route = route
        self.passed: set[tuple[int, int]] = set()

    def goal(self, stage: int) -> tuple[float, float]:
        x, _, z = self.world.agent.pos
        waypoints = self.route[stage]
        for i, point in enumerate(waypoints[:-1]):
            if (stage, i) in self.passed:
                continue
            if math.hypot(point[0] - x, point[1] - z) < 0.8:
                self.passed.add((stage, i))
                continue
            return point
        return waypoints[-1]

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        action = greedy_action(self.world, self.goal(int(td["rm_state"])))
        return td.set("action", torch.nn.functional.one_hot(torch.tensor(action), 4).to(self.env.action_spec.dtype))


def run_route(env: EnvBase, route: dict[int, list[tuple[float, float]]], seed: int) -> TensorDictBase:
    env.set_seed(seed)
    return env.rollout(MAX_STEPS, RoutePolicy(env, route))


# --- tests -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_check_env_specs_with_rm_transforms(name: str) -> None:
    env = make_env(name, seed=0, max_steps=MAX_STEPS)
    check_env_specs(env, break_when_any_done="both")
    assert env.observation_spec["pixels"].shape == (60, 80, 3)
    assert env.observation_spec["pixels"].dtype == torch.uint8
    env.close()


@pytest.mark.parametrize("batched", [SerialEnv, ParallelEnv])
def test_check_env_specs_batched(batched: type) -> None:
    # a partial of the module-level make_env pickles into spawned workers; they inherit DISPLAY
    env = batched(2, functools.partial(make_env, "MiniworldSignWithTrap", max_steps=MAX_STEPS, **SMALL))
    try:
        env.set_seed(0)
        check_env_specs(env, break_when_any_done="both")
        data = env.rollout(4)
        assert data["pixels"].shape == (2, 4, 24, 32, 3)
        assert data["next", "rm_state"].shape == (2, 4)
    finally:
        env.close()


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("naive_shaping", [False, True])
def test_scripted_policy_reaches_accepting_state(name: str, naive_shaping: bool) -> None:
    env = make_env(name, seed=0, max_steps=MAX_STEPS, naive_shaping=naive_shaping, **SMALL)
    for seed in (0, 1):
        data = run_route(env, SIGN_ROUTE, seed)
        states = data["next", "rm_state"].tolist()
        steps = len(states)
        assert steps < MAX_STEPS
        assert [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]] == [0, 1, 2, 3]
        assert data["next", "terminated"].squeeze(-1).tolist() == [False] * (steps - 1) + [True]
        assert not data["next", "truncated"].any()
        rewards = data["next", "reward"].squeeze(-1)
        task = 1000.0 * (MAX_STEPS - steps) / MAX_STEPS
        expected = torch.zeros(steps)
        if naive_shaping:
            taken = [i for i in range(steps) if states[i] != (states[i - 1] if i else 0)]
            expected[taken] = 10.0
        expected[-1] += task
        torch.testing.assert_close(rewards, expected)
        assert sign_wrapper(env).task.stage == 3  # the env's own progress agrees with the machine
    env.close()


@pytest.mark.parametrize("stage", [0, 1])
def test_trap_gives_minus_ten_and_ends_the_episode(stage: int) -> None:
    env = make_env("MiniworldSignWithTrap", seed=0, max_steps=MAX_STEPS, **SMALL)
    route = {0: [TRAP_CENTRE]} if stage == 0 else {0: SIGN_ROUTE[0], 1: [TRAP_CENTRE]}
    data = run_route(env, route, seed=2)
    states = data["next", "rm_state"].tolist()
    assert states[-1] == 4 and states[:-1] == sorted(states[:-1]) and set(states[:-1]) == set(range(stage + 1))
    assert data["next", "terminated"][-1].item() and data["next", "done"][-1].item()
    assert data["next", "in_trap"].tolist() == [0.0] * (len(states) - 1) + [1.0]
    rewards = data["next", "reward"].squeeze(-1)
    assert rewards[-1].item() == -10.0 and not rewards[:-1].any()
    env.close()


@pytest.mark.parametrize("name", NAMES)
def test_labeler_covers_exactly_the_machine_propositions(name: str) -> None:
    built = build(name, max_steps=MAX_STEPS, **SMALL)
    rm = load_rm(name)
    assert set(built.conditions) == set(rm.propositions)
    env = make_env(name, max_steps=MAX_STEPS, **SMALL)
    labeler = next(t for t in env.transform if isinstance(t, LabelingTransform))
    assert labeler.propositions == rm.propositions
    spec_keys = set(env.observation_spec.keys())
    assert set(labeler.in_keys) <= spec_keys
    expected = {"dist_red_key", "dist_blue_box", "dist_red_box"} | ({"in_trap"} if "Trap" in name else set())
    assert set(labeler.in_keys) == expected
    built.env.close()
    env.close()


def test_reach_radii_follow_miniworld_near_rule() -> None:
    env = make_env("MiniworldSign", **SMALL)
    wrapper = sign_wrapper(env)
    world = wrapper.world
    margin = world.agent.radius + 1.1 * world.max_forward_step
    assert wrapper.reach["red_key"] == pytest.approx(0.7355467 + margin, abs=1e-5)
    assert wrapper.reach["blue_box"] == pytest.approx(math.sqrt(0.8**2 * 2) / 2 + margin, abs=1e-5)
    td = env.reset()
    for name, ent in wrapper.task._targets.items():
        dx, dz = ent.pos[0] - world.agent.pos[0], ent.pos[2] - world.agent.pos[2]
        assert td[f"dist_{name}"].item() == pytest.approx(math.hypot(dx, dz), abs=1e-5)
        assert td[f"dist_{name}"].item() >= wrapper.reach[name]  # the start area is clear of every target
    env.close()


def test_truncated_after_max_steps() -> None:
    env = make_env("MiniworldSignWithTrap", seed=0, max_steps=5, **SMALL)
    spin = env.action_spec.zero()
    spin[0] = True  # turn left forever
    data = env.rollout(10, lambda td: td.set("action", spin))
    assert data.shape == (5,)
    assert data["next", "truncated"].squeeze(-1).tolist() == [False] * 4 + [True]
    assert not data["next", "terminated"].any() and not data["next", "reward"].any()
    assert data["next", "rm_state"].tolist() == [0] * 5
    env.close()


def test_observation_size_seed_and_action_encoding() -> None:
    first = make_env("MiniworldSign", seed=3, categorical_action_encoding=True, **SMALL)
    second = make_env("MiniworldSign", seed=3, **SMALL)
    assert isinstance(first.action_spec, Categorical) and first.action_spec.n == 4
    a, b = first.reset(), second.reset()
    assert a["pixels"].shape == (24, 32, 3) and a["pixels"].dtype == torch.uint8
    torch.testing.assert_close(a["pixels"], b["pixels"])  # same seed, same start pose
    step = first.step(a.set("action", torch.tensor(2)))  # forward
    assert step["next", "pixels"].shape == (24, 32, 3)
    first.close()
    second.close()


@pytest.mark.parametrize(
    ("name", "options", "match"),
    [
        ("MiniworldSign", {"max_steps": 0}, r"max_steps must be a positive integer, got 0"),
        ("MiniworldSign", {"obs_width": 2.5}, r"obs_width must be a positive integer, got 2.5"),
        ("MiniworldSign", {"naive_shaping": "yes"}, r"naive_shaping must be True or False, got 'yes'"),
        ("MiniworldSign", {"trap_region": (0, 1, 0, 1)}, r"does not take option\(s\) \['trap_region'\]"),
        (
            "MiniworldSignWithTrap",
            {"trap_region": (2, 1, 0, 1)},
            r"min_x < max_x and min_z < max_z, got \(2, 1, 0, 1\)",
        ),
        ("MiniworldSignWithTrap", {"trap_region": (0, 1, 0)}, r"four finite numbers .* got \(0, 1, 0\)"),
        ("MiniworldSignWithTrap", {"trap_region": "abcd"}, r"four numbers .* got 'abcd'"),
        ("MiniworldSignWithTrap", {"show_trap": 1}, r"show_trap must be True or False, got 1"),
    ],
)
def test_bad_options_raise(name: str, options: dict, match: str) -> None:
    with pytest.raises(NRTError, match=match):
        make_env(name, **options)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display check is for X11")
def test_no_display_is_a_typed_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("PYGLET_HEADLESS", raising=False)
    with pytest.raises(NRTError, match=r"needs a display: run under `xvfb-run -a`"):
        make_env("MiniworldSign")


def test_sign_wrapper_rejects_other_envs() -> None:
    from torchrl.testing.mocking_classes import CountingEnv

    with pytest.raises(NRTError, match=r"'CountingEnv' is not a Miniworld Sign env"):
        sign_wrapper(CountingEnv())
