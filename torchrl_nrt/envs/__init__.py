"""The paper's environments, each with its reward machine (package data) and labeler.

``make_env(name, **options)`` returns a TorchRL env with its labeler and RM state tracking attached
(``rm_transforms=False`` leaves them off); ``make_stacked_env(name, table)`` the same with the
whole stack fused into one transform; ``load_rm(name)`` returns the shipped machine;
``list_envs()`` the names; ``env_spec(name)`` the env's one record (:class:`EnvSpec`: builder,
machine file, exclusive propositions, paired source, state keys, defaults); ``load_source(name)``
a shipped source artifact and ``paired_source(target)`` the name of the source the paper pairs
with a target. Importing this package registers the specs of its env modules (``SPECS`` in
``nchain``, ``sign``, ``mujoco``, ``cheetah_loop``, ``miniworld_sign``); none imports an optional simulator before an
env is built.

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

from importlib import resources
from typing import TYPE_CHECKING

from torchrl_nrt.envs import cheetah_loop, miniworld_sign, mujoco, nchain, sign
from torchrl_nrt.envs.registry import (
    Built,
    EnvSpec,
    attach_machine,
    build,
    env_spec,
    list_envs,
    load_rm,
    make_env,
    make_stacked_env,
    register,
    task_machine,
)
from torchrl_nrt.errors import NRTError

if TYPE_CHECKING:
    from torchrl_nrt.translation.artifact import SourceArtifact

__all__ = [
    "Built",
    "EnvSpec",
    "attach_machine",
    "build",
    "env_spec",
    "list_envs",
    "load_rm",
    "load_source",
    "machine_names",
    "make_env",
    "make_stacked_env",
    "paired_source",
    "register",
    "source_names",
    "task_machine",
]

for _spec in (*nchain.SPECS, *sign.SPECS, *mujoco.SPECS, *cheetah_loop.SPECS, *miniworld_sign.SPECS):
    register(_spec)


def machine_names() -> list[str]:
    """The env names that have a shipped reward machine (every registered env)."""
    return list_envs()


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
    paired = sorted(name for name in list_envs() if env_spec(name).paired_source)
    if target not in paired:
        raise NRTError(f"no source task is paired with {target!r}; paired targets: {paired!r}")
    return env_spec(target).paired_source
