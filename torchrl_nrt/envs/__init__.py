"""The paper's environments, each with its reward machine (package data) and labeler.

``make_env(name, **options)`` returns a TorchRL env with its labeler and RM state tracking attached
(``rm_transforms=False`` leaves them off); ``load_rm(name)`` returns the shipped machine;
``list_envs()`` the names.

Examples:
    >>> rm = load_rm("SparseHalfCheetah")
    >>> rm.propositions, rm.terminal_states
    (('a', 'c', 'e', 'f', 'g'), (5,))
    >>> load_rm("SignWithTrap").terminal_states
    (3, 4)
"""

from __future__ import annotations

import importlib
from importlib import resources

from torchrl_nrt.envs.registry import Built, list_envs, make_env, register
from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.machine import RewardMachine

__all__ = ["Built", "list_envs", "load_rm", "machine_names", "make_env", "register"]

# env name -> machine file in torchrl_nrt/envs/machines
_MACHINES = {
    "NChain-5": "nchain.rm",
    "NChain-9": "nchain.rm",
    "NChain-F": "nchain_f.rm",
    "SparseHalfCheetah": "sparse_mujoco.rm",
    "SparseHopper": "sparse_mujoco.rm",
    "SparseAnt": "sparse_mujoco.rm",
    "SparseCheetahDMC": "sparse_mujoco.rm",
    "TextSign": "sign.rm",
    "MiniworldSign": "sign.rm",
    "SignWithTrap": "sign_with_trap.rm",
    "MiniworldSignWithTrap": "sign_with_trap.rm",
}

# machine file -> groups of propositions that never hold together (positions on one chain)
_EXCLUSIVE = {"nchain.rm": [("a", "b", "c", "d", "g")]}

# modules that register builders on import (none imports an optional simulator at module level)
_ENV_MODULES = ("nchain", "sign", "mujoco", "miniworld_sign")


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
    file = _MACHINES[name]
    path = resources.files("torchrl_nrt.envs") / "machines" / file
    text = path.read_text(encoding="utf-8")
    # a shipped machine has no overlapping edges once its exclusive propositions are declared
    return RewardMachine.from_text(text, source=f"torchrl_nrt/envs/machines/{file}", exclusive=_EXCLUSIVE.get(file, ()), strict=True)


for _module in _ENV_MODULES:
    try:
        importlib.import_module(f"torchrl_nrt.envs.{_module}")
    except ModuleNotFoundError as err:  # a module not written yet; the others still register
        if err.name != f"torchrl_nrt.envs.{_module}":
            raise
