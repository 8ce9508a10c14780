from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_nrt.envs import build, load_rm, machine_names, make_env, make_stacked_env
from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.transforms import RewardMachineReward, RewardMachineStateObservation

from .conftest import load


@pytest.mark.parametrize("name", ["SparseHalfCheetah", "SparseHopper", "SparseCheetahDMC"])
def test_shipped_mujoco_machines_are_the_paper_a3_machine(name):
    assert load_rm(name) == load("halfcheetah_a3.rm")


def test_sparse_ants_shipped_machine_is_the_a3_chain_with_eight_checkpoints():
    from torchrl_nrt.envs.mujoco import checkpoint_machine

    rm = load_rm("SparseAnt")
    assert rm == checkpoint_machine("SparseAnt", [0.5, 1, 1.5, 2, 2.5, 3, 3.5, 4])
    assert len(rm.states) == 10 and rm.terminal_states == (9,)
    assert checkpoint_machine("SparseAnt", [1, 2, 3, 4]) == load("halfcheetah_a3.rm")


def test_unknown_env_name():
    with pytest.raises(
        NRTError,
        match=r"no reward machine is shipped for 'Nope'; known: \['CheetahLoop', 'MiniworldSign', "
        r"'MiniworldSignWithTrap', 'NChain-5', 'NChain-9', 'NChain-F', 'SignWithTrap'",
    ):
        load_rm("Nope")
    assert machine_names() == sorted(machine_names())


def _rollout(env, steps: int = 80):
    torch.manual_seed(0)
    env.set_seed(0)
    return env.rollout(steps, break_when_any_done=False)


@pytest.mark.parametrize("batch_size", [(), (3,)])
def test_make_stacked_env_equals_the_separate_transforms(batch_size):
    rm = load_rm("NChain-9")
    potentials = [float(u) for u in range(len(rm.states))]
    table = RewardTable.potential_shaping(rm, potentials, gamma=0.9, keep_machine_rewards=True)
    separate = make_env("NChain-9", batch_size=batch_size, max_steps=40)
    separate.append_transform(RewardMachineReward(table))
    separate.append_transform(RewardMachineStateObservation(rm))
    stacked = make_stacked_env("NChain-9", table, one_hot=True, batch_size=batch_size, max_steps=40)
    check_env_specs(stacked, break_when_any_done="both")
    a, b = _rollout(separate), _rollout(stacked)
    assert len(torch.unique(a["next", "rm_state"])) >= 2  # the walk really moves the machine
    for key in ("rm_state", "rm_state_onehot", "shaped_reward", "reward", "terminated", "done", "observation"):
        torch.testing.assert_close(b["next", key], a["next", key], rtol=0, atol=0)
    assert "rm_labels" not in b["next"].keys() and "rm_transition" not in b["next"].keys()


def test_make_stacked_env_takes_a_machine_and_its_conditions_together():
    rm = load_rm("NChain-9")
    with pytest.raises(NRTError, match=r"make_stacked_env\('NChain-9'\): give both rm and conditions or neither"):
        make_stacked_env("NChain-9", rm=rm)
    built = build("NChain-9")
    env = make_stacked_env("NChain-9", rm=built.rm, conditions=built.conditions)
    assert "rm_state_onehot" not in env.observation_spec.keys()


def test_every_env_has_one_spec_with_its_machine_source_and_keys():
    from torchrl_nrt.envs import env_spec, list_envs, load_source, paired_source, source_names

    for name in list_envs():
        spec = env_spec(name)
        assert spec.name == name and load_rm(name) == spec.load_rm()
        if spec.paired_source is not None:  # a target: its source is shipped and is itself a registered env
            assert paired_source(name) == spec.paired_source in source_names()
            assert load_source(spec.paired_source).rm == load_rm(spec.paired_source)
    assert env_spec("NChain-9").exclusive == (("a", "b", "c", "d", "g"),)
    assert env_spec("SparseAnt").defaults == {"checkpoints": (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0), "goal": 5.0}
    assert env_spec("SparseAnt").simulator == "Ant-v5"
    assert {n for n in list_envs() if env_spec(n).state_keys} == {*source_names(), "NChain-9"}  # the tabular tasks
    with pytest.raises(NRTError, match=r"unknown env 'Nope'; known: \['CheetahLoop', 'MiniworldSign'"):
        env_spec("Nope")
    with pytest.raises(NRTError, match="no source task is paired with 'NChain-5'; paired targets:"):
        paired_source("NChain-5")


def test_registering_a_name_twice_is_an_error():
    from torchrl_nrt.envs import EnvSpec, env_spec, register

    with pytest.raises(NRTError, match="env name 'NChain-5' is registered twice"):
        register(EnvSpec("NChain-5", env_spec("NChain-5").builder, "nchain.rm"))


def test_another_machine_goes_in_as_rm_and_conditions_in_both_builders():
    from torchrl_nrt import RewardMachine

    rm = RewardMachine.from_text("0\n[1]\n(0, 1, 'far', ConstantRewardFunction(1))")
    conditions = {"far": {"key": "position", "op": ">=", "value": 3}}
    separate = make_env("NChain-5", rm=rm, conditions=conditions)
    fused = make_stacked_env("NChain-5", RewardTable.from_machine(rm), rm=rm, conditions=conditions)
    for env in (separate, fused):
        torch.manual_seed(0)
        data = env.rollout(
            30, lambda td: td.set("action", torch.zeros((), dtype=torch.int64)), break_when_any_done=True
        )
        assert data["next", "rm_state"][-1].item() == 1 and data["next", "position"][-1].item() >= 3
    with pytest.raises(NRTError, match=r"make_env\('NChain-5'\): give both rm and conditions or neither"):
        make_env("NChain-5", rm=rm)
