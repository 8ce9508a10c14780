"""The paper's environments and their reward machines (shipped as package data).

So far this holds the shipped machines; the environments themselves come with
``make_env`` (see the project's issues).

Examples:
    >>> rm = load_rm("SparseHalfCheetah")
    >>> rm.propositions, rm.terminal_states
    (('a', 'c', 'e', 'f', 'g'), (5,))
    >>> "SparseAnt" in machine_names()
    True
"""

from __future__ import annotations

import warnings
from importlib import resources

from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.machine import RewardMachine

__all__ = ["load_rm", "machine_names"]

# env name -> machine file in torchrl_nrt/envs/machines
_MACHINES = {
    "SparseHalfCheetah": "sparse_mujoco.rm",
    "SparseHopper": "sparse_mujoco.rm",
    "SparseAnt": "sparse_mujoco.rm",
    "SparseCheetahDMC": "sparse_mujoco.rm",
}


def machine_names() -> list[str]:
    """The env names that have a shipped reward machine."""
    return sorted(_MACHINES)


def load_rm(name: str) -> RewardMachine:
    """The shipped reward machine of env ``name``.

    Raises:
        NRTError: for a name without a shipped machine (the message lists the known names).
    """
    if name not in _MACHINES:
        raise NRTError(f"no reward machine is shipped for {name!r}; known: {machine_names()!r}")
    path = resources.files("torchrl_nrt.envs") / "machines" / _MACHINES[name]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a shipped machine must load without overlap warnings
        return RewardMachine.from_text(path.read_text(encoding="utf-8"), source=f"torchrl_nrt/envs/machines/{_MACHINES[name]}")
