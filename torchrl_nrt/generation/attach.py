r"""Putting a generated machine on an env, in place of the shipped one.

:func:`attach_machine` appends the labeler and the RM state transform (what
:func:`~torchrl_nrt.envs.make_env` appends for a shipped machine) to any env;
:func:`make_env_generated` builds a named env bare (``rm_transforms=False``) and attaches the machine
of a generation folder::

    env = make_env_generated("SparseHalfCheetah", "out/cheetah")   # OUT_DIR of `nrt generate`

Examples:
    >>> from torchrl.testing.mocking_classes import CountingEnv
    >>> from torchrl_nrt import RewardMachine
    >>> rm = RewardMachine.from_text("0\n[2]\n(0, 1, 'two', RewardControl())\n(1, 2, 'four', RewardControl())")
    >>> conditions = {"two": {"key": "observation", "op": ">=", "value": 2, "index": 0},
    ...               "four": {"key": "observation", "op": ">=", "value": 4, "index": 0}}
    >>> env = attach_machine(CountingEnv(max_steps=10), rm, conditions)
    >>> step_one = lambda td: td.set("action", env.action_spec.one())
    >>> env.rollout(10, step_one)["next", "rm_state"].tolist()
    [0, 1, 1, 2]
"""

from __future__ import annotations

from os import PathLike
from typing import Any

from torchrl.envs import TransformedEnv

from torchrl_nrt.envs.registry import attach_machine
from torchrl_nrt.generation.files import load_generated

__all__ = ["attach_machine", "make_env_generated"]


def make_env_generated(
    name: str, folder: str | PathLike[str], *, step_on_reset: bool = False, **options: Any
) -> TransformedEnv:
    """The env ``name`` of :func:`~torchrl_nrt.envs.make_env` with the machine generated in ``folder``.

    Shorthand for ``make_env(name, rm=rm, conditions=conditions)`` with ``rm, conditions =
    load_generated(folder)``.

    Args:
        name: a :func:`~torchrl_nrt.envs.list_envs` name (its task transforms, such as the sparse goal
            reward, are kept; its shipped machine is not used).
        folder: holds ``machine.rm`` and ``labeler.json`` (``nrt generate -o folder``).
        step_on_reset: see :class:`~torchrl_nrt.transforms.RewardMachineTransform`.
        **options: the env's own options.

    Raises:
        GeneratedFilesError: the folder's files are missing, malformed or do not fit each other.
    """
    from torchrl_nrt.envs import make_env

    rm, conditions = load_generated(folder)
    return make_env(name, rm=rm, conditions=conditions, step_on_reset=step_on_reset, **options)
