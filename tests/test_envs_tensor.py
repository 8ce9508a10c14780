from __future__ import annotations

import pytest
import torch
from torchrl.envs import SerialEnv
from torchrl.envs.utils import check_env_specs

from torchrl_nrt.envs import load_rm, make_env
from torchrl_nrt.envs.nchain import BACKWARD, FORWARD, GRAB, NChainEnv
from torchrl_nrt.envs.sign import SignEnv
from torchrl_nrt.errors import NRTError

NAMES = ["NChain-5", "NChain-9", "NChain-F", "TextSign", "SignWithTrap"]
UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3


def scripted(actions):
    it = iter(actions)
    return lambda td: td.set("action", torch.full(td.batch_size, next(it), dtype=torch.int64))


def run(name, actions, **options):
    env = make_env(name, **options)
    return env.rollout(len(actions) + 5, scripted(list(actions) + [0] * 5))


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("batch_size", [(), (4,)])
def test_specs_with_rm_transforms(name, batch_size):
    check_env_specs(make_env(name, batch_size=batch_size), break_when_any_done="both")


@pytest.mark.parametrize("name", NAMES)
def test_specs_in_serial_workers(name):
    env = SerialEnv(2, lambda: make_env(name))
    check_env_specs(env, break_when_any_done="both")
    env.close()


@pytest.mark.parametrize("name", NAMES)
def test_labeler_covers_exactly_the_machine(name):
    env = make_env(name)
    labeler = env.transform[0]
    assert labeler.propositions == load_rm(name).propositions
    assert len(labeler.conditions) == len(load_rm(name).propositions)


@pytest.mark.parametrize(("name", "n"), [("NChain-5", 5), ("NChain-9", 9)])
def test_nchain_optimal_policy(name, n):
    hops = (n - 1) // 2  # from g (middle) to b (last cell)
    data = run(name, [FORWARD] * hops + [GRAB], max_steps=50)
    states = data["next", "rm_state"].tolist()
    step = (n - 1) // 4
    expected = [0] * (step - 1) + [1] * step + [2] + [5]  # before a: 0, from a: 1, on b: 2, grab: 5
    assert states == expected[: len(states)] and states[-1] == 5
    reward = data["next", "reward"].squeeze(-1)
    assert reward[:-1].eq(0).all()
    assert reward[-1].item() == pytest.approx(1 - (hops + 1) / 50)
    assert data["next", "terminated"][-1].item()


def test_nchain_backward_side_and_grab_elsewhere():
    data = run("NChain-5", [BACKWARD, BACKWARD, GRAB, FORWARD, FORWARD])[:5]
    assert data["next", "rm_state"].tolist() == [3, 4, 4, 3, 0]
    assert data["next", "reward"].eq(0).all() and not data["next", "done"].any()


def test_nchain_f_optimal_policy():
    data = run("NChain-F", [FORWARD] * 12, spacing=2, max_steps=100)
    assert data["next", "rm_state"].tolist() == [0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6]
    assert data["next", "reward"].squeeze(-1)[-1].item() == pytest.approx(1000 * (100 - 12) / 100)
    assert data["next", "terminated"][-1].item()


SIGN_PATH = [DOWN] * 4 + [RIGHT] * 4 + [UP] * 4  # red key (4,0), blue box (4,4), red box (0,4)


@pytest.mark.parametrize("name", ["TextSign", "SignWithTrap"])
def test_sign_optimal_policy(name):
    data = run(name, SIGN_PATH, max_steps=100)
    assert data["next", "rm_state"].tolist() == [0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3]
    reward = data["next", "reward"].squeeze(-1)
    assert reward[:-1].eq(0).all() and reward[-1].item() == pytest.approx(880.0)
    assert data["next", "progress"].tolist()[-1] == 3
    assert data["next", "observation"][-1, 1:4].sum().item() == 0  # every object taken and cleared


def test_sign_with_trap_fails_at_any_stage():
    data = run("SignWithTrap", [DOWN, DOWN, RIGHT, RIGHT])
    assert data["next", "rm_state"].tolist() == [0, 0, 0, 4]
    assert data["next", "reward"].squeeze(-1).tolist() == [0.0, 0.0, 0.0, -10.0]
    assert data["next", "terminated"][-1].item()
    after_key = run("SignWithTrap", [DOWN] * 4 + [UP, UP, RIGHT, RIGHT])
    assert after_key["next", "rm_state"].tolist()[-2:] == [1, 4]


def test_naive_shaping_pays_ten_per_object():
    data = run("TextSign", SIGN_PATH, naive_shaping=True)
    reward = data["next", "reward"].squeeze(-1)
    assert reward.tolist()[3] == 10.0 and reward.tolist()[7] == 10.0
    assert reward[-1].item() == pytest.approx(890.0)


def test_partial_resets_in_a_batch():
    env = make_env("NChain-5", batch_size=[2], max_steps=6)
    actions = iter(
        [torch.tensor([FORWARD, BACKWARD]), torch.tensor([FORWARD, BACKWARD]), torch.tensor([GRAB, FORWARD])]
        + [torch.tensor([FORWARD, FORWARD])] * 10
    )
    data = env.rollout(8, lambda td: td.set("action", next(actions)), break_when_any_done=False)
    # env 0 takes the flag at step 3 and restarts on g; env 1 keeps going until truncation at 6
    assert data["next", "done"].squeeze(-1)[0].tolist() == [False, False, True, False, False, False, False, False]
    assert data["position"][0].tolist()[3] == 2 and data["rm_state"][0].tolist()[3] == 0
    assert data["next", "truncated"].squeeze(-1)[1].tolist()[5]
    assert data["used_steps"][1].tolist()[6] == 0


def test_bad_options():
    with pytest.raises(NRTError, match=r"NChain needs n = 4k \+ 1 >= 5 \(five evenly spaced checkpoints\), got n=6"):
        NChainEnv(6)
    with pytest.raises(NRTError, match=r"layout cells must be distinct and inside the 5x5 grid"):
        SignEnv(layout={"start": (0, 0), "red_key": (0, 0), "blue_box": (1, 1), "red_box": (2, 2)})
    with pytest.raises(NRTError, match=r"missing \['trap'\]"):
        SignEnv(trap=True, layout={"start": (0, 0), "red_key": (1, 0), "blue_box": (1, 1), "red_box": (2, 2)})


def test_nchain9_grab_short_of_the_flag_is_not_the_goal():
    # forward to b (state 2), back one cell (still state 2: no checkpoint there), grab: no flag, no goal
    data = run("NChain-9", [FORWARD] * 4 + [BACKWARD, GRAB])[:6]
    assert data["next", "rm_state"].tolist() == [0, 1, 1, 2, 2, 2]
    assert not data["next", "done"].any() and data["next", "reward"].eq(0).all()
