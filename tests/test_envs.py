from __future__ import annotations

import pytest

from torchrl_nrt.envs import load_rm, machine_names
from torchrl_nrt.errors import NRTError

from .conftest import load


@pytest.mark.parametrize("name", ["SparseHalfCheetah", "SparseHopper", "SparseAnt", "SparseCheetahDMC"])
def test_shipped_mujoco_machines_are_the_paper_a3_machine(name):
    assert load_rm(name) == load("halfcheetah_a3.rm")


def test_unknown_env_name():
    with pytest.raises(NRTError, match=r"no reward machine is shipped for 'Nope'; known: \['MiniworldSign', 'MiniworldSignWithTrap', 'NChain-5', 'NChain-9', 'NChain-F', 'SignWithTrap'"):
        load_rm("Nope")
    assert machine_names() == sorted(machine_names())
