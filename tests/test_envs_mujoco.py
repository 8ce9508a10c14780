from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_nrt.envs import load_rm, make_env
from torchrl_nrt.envs.mujoco import DEFAULTS, checkpoint_conditions
from torchrl_nrt.errors import NRTError

NAMES = list(DEFAULTS)


def physics_qpos(env):
    """The simulator's qpos array (root x first) behind a make_env env."""
    sim = env.base_env._env
    return sim.physics.data.qpos if hasattr(sim, "physics") else sim.unwrapped.data.qpos


@pytest.mark.parametrize("name", NAMES)
def test_specs_with_rm_transforms(name):
    env = make_env(name)
    try:
        check_env_specs(env, break_when_any_done="both")
    finally:
        env.close()


@pytest.mark.parametrize("name", NAMES)
def test_labeler_covers_exactly_the_machine(name):
    env = make_env(name)
    labeler = env.transform[-2]
    assert set(labeler.propositions) == set(load_rm(name).propositions)
    env.close()


@pytest.mark.parametrize("name", NAMES)
def test_scripted_push_fires_every_checkpoint_in_order_and_pays_at_goal(name):
    """Each step moves the robot's root 1/30 of the way to the goal (plus the physics' own motion)."""
    env = make_env(name, seed=0)
    goal = DEFAULTS[name][2]
    qpos = physics_qpos(env)
    zero = env.full_action_spec["action"].zero()

    def push(td):
        qpos[0] += goal / 30
        return td.set("action", zero)

    data = env.rollout(60, push)
    env.close()
    states = data["next", "rm_state"].tolist()
    visited = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    chain = list(range(len(DEFAULTS[name][1]) + 2))  # every checkpoint's state, then the goal's
    assert visited == chain or visited == chain[1:]
    reward = data["next", "reward"].squeeze(-1)
    assert reward[-1].item() == pytest.approx(1000.0 + data["next", "reward_ctrl"][-1].item())
    assert (reward[:-1] <= 0).all()  # only control penalties before the goal
    assert data["next", "terminated"][-1].item() and not data["next", "terminated"][:-1].any()
    assert data["next", "x_position"][-1].item() > goal


def test_no_control_penalty_is_zero_until_the_goal():
    env = make_env("SparseHalfCheetah", control_penalty=False, seed=0)
    data = env.rollout(20)
    env.close()
    assert (data["next", "reward"] == 0).all()
    assert "dense_reward" in data["next"].keys()


def test_checkpoint_options_are_checked():
    with pytest.raises(
        NRTError,
        match=r"needs increasing checkpoints before the goal, got checkpoints=\(1\.0, 3\.0, 2\.0, 4\.0\), "
        r"goal=5\.0",
    ):
        checkpoint_conditions((1.0, 3.0, 2.0, 4.0), 5.0)
    with pytest.raises(NRTError, match=r"'SparseAnt' does not take option\(s\) \['speed'\]"):
        make_env("SparseAnt", speed=3)
    with pytest.raises(NRTError, match=r"unknown env 'SparseWalker'"):
        make_env("SparseWalker")


def test_custom_checkpoints_move_the_labels():
    env = make_env("SparseAnt", checkpoints=(0.1, 0.2, 0.3, 0.4), goal=0.5)
    labeler = env.transform[-2]
    values = [c.value for c in labeler.conditions]
    assert dict(zip(labeler.propositions, values, strict=True)) == {"a": 0.5, "c": 0.1, "e": 0.2, "f": 0.3, "g": 0.4}
    env.close()


def test_parallel_workers():
    env = make_env("SparseHalfCheetah", num_workers=2)
    try:
        check_env_specs(env, break_when_any_done="both")
        assert env.rollout(5)["next", "rm_state"].shape == (2, 5)
    finally:
        env.close()


def test_bare_task_without_rm_transforms():
    env = make_env("SparseHopper", rm_transforms=False)
    assert "rm_state" not in env.observation_spec.keys()
    check_env_specs(env, break_when_any_done="both")
    env.close()
    assert torch.is_tensor(env.observation_spec["x_position"].zero())


def test_a_fall_pays_the_translated_failure_penalty():
    from torchrl_nrt.envs import load_source, make_stacked_env
    from torchrl_nrt.translation import match, translate

    source, target = load_source("NChain-F"), load_rm("SparseHopper")
    table = translate(source.potentials, match(source.rm, target), target)
    env = make_stacked_env("SparseHopper", table, seed=0)
    try:
        torch.manual_seed(0)
        data = env.rollout(1000, break_when_any_done=True)  # a random Hopper falls within tens of steps
        nxt = data["next"]
        assert bool(nxt["terminated"][-1]) and int(nxt["rm_state"][-1]) not in target.terminal_states
        extra = (nxt["shaped_reward"] - nxt["reward"]).squeeze(-1)
        progress = table.potentials[nxt["rm_state"]] - table.potentials[data["rm_state"]]
        expected = progress - torch.nn.functional.one_hot(torch.tensor(len(extra) - 1), len(extra)) * 100.0
        torch.testing.assert_close(extra, expected)
    finally:
        env.close()


def test_vector_copies_step_like_single_envs_and_reset_alone():
    """Copy i of ``num_envs=2, seed=0`` follows the single env of seed i under the same actions, to its first end."""
    batched = make_env("SparseHopper", num_envs=2, seed=0)
    singles = [make_env("SparseHopper", seed=i) for i in range(2)]
    try:
        check_env_specs(batched, break_when_any_done="both")
        batched.set_seed(0)
        torch.manual_seed(0)
        actions = batched.full_action_spec["action"].rand((200,)).transpose(0, 1)  # [2, 200]
        steps = iter(range(200))

        def play(td):
            return td.set("action", actions[:, next(steps)])

        def replay(own):
            return lambda td: td.set("action", next(own))

        data = batched.rollout(200, play, break_when_any_done=False)
        done = data["next", "done"].squeeze(-1)
        assert done.any(-1).all(), "a random Hopper falls within 200 steps"
        for i, env in enumerate(singles):
            end = int(done[i].nonzero()[0])
            own = iter(actions[i, : end + 1])
            alone = env.rollout(end + 1, replay(own))
            torch.testing.assert_close(data["next", "observation"][i, : end + 1], alone["next", "observation"])
            assert data["next", "rm_state"][i, : end + 1].tolist() == alone["next", "rm_state"].tolist()
            if end + 1 < 200:  # the finished copy restarts from the initial RM state, the other goes on
                assert data["rm_state"][i, end + 1].item() == 0
                restart = data["observation"][i, end + 1] - data["observation"][i, 0]
                assert restart.abs().max() < 0.05  # back at the reset pose (reset noise is 5e-3)
    finally:
        batched.close()
        for env in singles:
            env.close()


def test_any_number_of_checkpoints_gives_a_chain_of_that_length():
    from torchrl_nrt.envs import task_machine
    from torchrl_nrt.envs.mujoco import checkpoint_machine

    points = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
    env = make_env("SparseAnt", checkpoints=points, goal=5.0, seed=0)
    rm = env.transform[-1].rm
    assert rm == task_machine("SparseAnt", checkpoints=points) == checkpoint_machine("SparseAnt", points)
    assert len(rm.states) == 10 and rm.terminal_states == (9,) and rm.accepting_states == (9,)
    assert rm.lint() == []  # every state reachable, no dead end, every proposition used on its own edges
    labeler = env.transform[-2]
    assert labeler.propositions == rm.propositions == ("a", *(f"c{i}" for i in range(1, 9)))
    # the chain moves one state per checkpoint passed: scripted x positions 0 -> 5.2 in 0.1 m steps
    from tensordict import TensorDict

    u = torch.tensor(0)
    visited = [0]
    for x in torch.arange(0.1, 5.3, 0.1, dtype=torch.float64):
        td = TensorDict({"x_position": x}, batch_size=[])
        u = rm.next_state(u, labeler.label(td, td))
        visited.append(int(u))
    assert sorted(set(visited)) == list(range(10)) and visited == sorted(visited)
    env.close()
    assert task_machine("SparseAnt") == load_rm("SparseAnt")
    assert task_machine("SparseAnt", checkpoints=(1, 2, 3, 4)) == load_rm("SparseHopper")  # the A.3 machine


@pytest.mark.parametrize("points", [None, (1.0, 2.0, 3.0, 4.0), (1.0, 2.0)])
def test_the_goal_edge_pays_goal_reward_for_every_checkpoint_count(points):
    from torchrl_nrt.envs.mujoco import checkpoint_machine

    rm = checkpoint_machine("SparseAnt", points, goal_reward=7.5)
    goal_edges = [e for e in rm.edges if e.target in rm.terminal_states]
    assert len(goal_edges) == 1 and goal_edges[0].reward.value == 7.5
    assert all(e.reward.value != 1000.0 for e in rm.edges if hasattr(e.reward, "value"))
    env = make_env("SparseAnt", checkpoints=points, goal_reward=7.5, seed=0)
    assert env.transform[-1].rm == rm  # the env's machine pays what its sparse reward pays
    env.close()


def test_a_denser_target_machine_pays_every_checkpoint():
    from torchrl_nrt.envs import load_source, task_machine
    from torchrl_nrt.translation import match, translate

    source = load_source("NChain-F")
    target = task_machine("SparseAnt", checkpoints=(0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0))
    table = translate(source.potentials, match(source.rm, target), target)
    phi = table.potentials.tolist()
    inner = phi[:-1]  # states 0..8 along the chain, then the goal
    assert all(b > a for a, b in zip(inner, inner[1:], strict=False)), phi  # strictly rising: every checkpoint pays
    assert phi[0] == 0.0 and phi[-1] == pytest.approx(500.0) and max(phi) == pytest.approx(500.0)


@pytest.mark.parametrize("num_envs", [1, 3])
def test_ant_without_contact_forces_observes_the_first_27_entries(num_envs):
    """The 27 entries are Ant-v5's positions and velocities: the full observation's first 27, step by step."""
    full = make_env("SparseAnt", num_envs=num_envs, seed=3)
    short = make_env("SparseAnt", num_envs=num_envs, seed=3, contact_forces=False)
    try:
        assert full.observation_spec["observation"].shape[-1] == 105
        assert short.observation_spec["observation"].shape[-1] == 27
        torch.manual_seed(0)
        actions = full.action_spec.rand((5,))
        a, b = full.reset(), short.reset()
        torch.testing.assert_close(b["observation"], a["observation"][..., :27])
        for action in actions:
            a = full.step(a.set("action", action))["next"]
            b = short.step(b.set("action", action))["next"]
            torch.testing.assert_close(b["observation"], a["observation"][..., :27])
            torch.testing.assert_close(b["x_position"], a["x_position"])
        check_env_specs(short)
    finally:
        full.close()
        short.close()


def test_contact_forces_off_is_refused_where_the_robot_observes_none():
    with pytest.raises(
        NRTError,
        match=r"contact_forces=False applies to SparseAnt \(Ant-v5's contact forces\), "
        r"'SparseHopper' observes none",
    ):
        make_env("SparseHopper", contact_forces=False)
