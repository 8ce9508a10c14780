"""The paper's environments, each with its reward machine (package data) and labeler.

``make_env(name, **options)`` returns a TorchRL env with its labeler and RM state tracking attached
(``rm_transforms=False`` leaves them off); ``make_stacked_env(name, table)`` the same with the
whole stack fused into one transform; ``load_rm(name)`` returns the shipped machine;
``list_envs()`` the names; ``load_source(name)`` a shipped source artifact and
``paired_source(target)`` the name of the source the paper pairs with a target.

Examples:
    >>> rm = load_rm("SparseHalfCheetah")
    >>> rm.propositions, rm.terminal_states
    (('a', 'c', 'e', 'f', 'g'), (5,))
    >>> load_rm("SignWithTrap").terminal_states
    (3, 4)
    >>> paired_source("MiniworldSignWithTrap"), paired_source("SparseAnt")
    ('SignWithTrap', 'NChain-F')
"""

from __future__ import annotations

import importlib
from importlib import resources
from typing import TYPE_CHECKING

from torchrl_nrt.envs.registry import Built, attach_machine, build, list_envs, make_env, make_stacked_env, register
from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.machine import RewardMachine

if TYPE_CHECKING:
    from torchrl_nrt.translation.artifact import SourceArtifact

__all__ = [
    "Built",
    "attach_machine",
    "build",
    "list_envs",
    "load_rm",
    "load_source",
    "machine_names",
    "make_env",
    "make_stacked_env",
    "paired_source",
    "register",
    "source_names",
]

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

# target env -> the source task the paper translates its reward from (a shipped source artifact)
_PAIRED_SOURCES = {
    "NChain-9": "NChain-5",
    "SparseHalfCheetah": "NChain-F",
    "SparseHopper": "NChain-F",
    "SparseAnt": "NChain-F",
    "SparseCheetahDMC": "NChain-F",
    "MiniworldSign": "TextSign",
    "MiniworldSignWithTrap": "SignWithTrap",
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


def source_names() -> list[str]:
    """The source tasks with a shipped source artifact (made by ``recipes/train_source.py``)."""
    folder = resources.files("torchrl_nrt.envs") / "sources"
    return sorted(p.name.removesuffix(".json") for p in folder.iterdir() if p.name.endswith(".json"))


def load_source(name: str) -> SourceArtifact:
    """The shipped source artifact of source task ``name`` (machine, Eq. 5 potentials, γ, provenance).

    Raises:
        NRTError: for a task without a shipped artifact.
    """
    from torchrl_nrt.translation.artifact import SourceArtifact

    if name not in source_names():
        raise NRTError(f"no source artifact is shipped for {name!r}; shipped: {source_names()!r}")
    with resources.as_file(resources.files("torchrl_nrt.envs") / "sources" / f"{name}.json") as path:
        return SourceArtifact.load(path)


def paired_source(target: str) -> str:
    """The shipped source task the paper pairs with target env ``target`` (a name for ``load_source``).

    Raises:
        NRTError: for a target without a paired source (the message lists the targets that have one).
    """
    if target not in _PAIRED_SOURCES:
        raise NRTError(f"no source task is paired with {target!r}; paired targets: {sorted(_PAIRED_SOURCES)!r}")
    return _PAIRED_SOURCES[target]


for _module in _ENV_MODULES:
    importlib.import_module(f"torchrl_nrt.envs.{_module}")
