"""The registry behind :func:`torchrl_nrt.envs.make_env`.

Each env name has one :class:`EnvSpec`: its builder, machine file, exclusive propositions, paired
source, state keys and per-env defaults. Env modules list theirs in ``SPECS``;
:mod:`torchrl_nrt.envs` registers them with :func:`register` (a user registers an own env the same
way). A builder takes the user's options as keyword arguments and returns a :class:`Built`: the
base TorchRL env (with whatever transforms the task itself needs, such as a step limit or a reward
change), the machine the env pairs with, and the labeler conditions for that machine (see
:mod:`torchrl_nrt.transforms.conditions`). :func:`make_env` then appends the labeler and the RM
state transform, unless asked not to; :func:`make_stacked_env` appends the whole stack (labels,
RM state, optionally the RM reward and the one-hot state) as one fused
:class:`~torchrl_nrt.transforms.RewardMachineStack`, which writes fewer entries and steps faster.

Examples:
    >>> sorted(name for name in list_envs() if name.startswith("Sparse"))[:1]
    ['SparseAnt']
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

from torchrl.envs import Compose, EnvBase, TransformedEnv

from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.rm.reward_table import RewardTable
from torchrl_nrt.transforms import LabelingTransform, RewardMachineStack, RewardMachineTransform

__all__ = [
    "Built",
    "EnvSpec",
    "attach_machine",
    "build",
    "env_spec",
    "list_envs",
    "load_rm",
    "make_env",
    "make_stacked_env",
    "register",
    "task_machine",
]


@dataclass(frozen=True)
class Built:
    """What a builder returns.

    Attributes:
        env: the base env (may already be a ``TransformedEnv`` with task transforms).
        rm: the reward machine of the task.
        conditions: proposition → label condition (JSON form or :data:`Condition`).
    """

    env: EnvBase
    rm: RewardMachine
    conditions: Mapping[str, Any]


Builder = Callable[..., Built]


@dataclass(frozen=True)
class EnvSpec:
    """Everything the project knows about one env name, in one record.

    Attributes:
        name: the name :func:`make_env` takes.
        builder: makes the env from the user's options (see :class:`Built`); its keyword defaults
            are the env's option defaults.
        machine: the shipped reward machine's file in ``torchrl_nrt/envs/machines``.
        exclusive: groups of the machine's propositions that never hold together (positions on
            one chain), declared when the machine is loaded.
        paired_source: the source task the paper translates this target's reward from (a shipped
            source artifact, :func:`~torchrl_nrt.envs.load_source`); ``None`` for a source task.
        state_keys: the integer entries that identify a state (with the RM state) for a tabular
            source agent (``recipes/train_source.py``); empty for envs no table can hold.
        simulator: the simulator's own id (``"Ant-v5"``), for the record.
        defaults: defaults of options that differ per env of one builder (checkpoints and goal
            of the sparse MuJoCo tasks).
        machine_for: the machine for given options when they change it (the sparse MuJoCo
            tasks' ``checkpoints``); ``None``: the shipped machine whatever the options.
    """

    name: str
    builder: Builder
    machine: str
    exclusive: tuple[tuple[str, ...], ...] = ()
    paired_source: str | None = None
    state_keys: tuple[str, ...] = ()
    simulator: str | None = None
    defaults: Mapping[str, Any] = field(default_factory=dict)
    machine_for: Callable[..., RewardMachine] | None = None

    def load_rm(self) -> RewardMachine:
        """The shipped reward machine, checked strictly (no overlapping edges once ``exclusive`` is declared)."""
        text = (resources.files("torchrl_nrt.envs") / "machines" / self.machine).read_text(encoding="utf-8")
        source = f"torchrl_nrt/envs/machines/{self.machine}"
        return RewardMachine.from_text(text, source=source, exclusive=self.exclusive, strict=True)


_SPECS: dict[str, EnvSpec] = {}


def register(spec: EnvSpec) -> EnvSpec:
    """Makes ``spec.name`` known to :func:`make_env` (and :func:`load_rm`, :func:`env_spec`); returns ``spec``.

    Raises:
        NRTError: the name is registered already.
    """
    if spec.name in _SPECS:
        raise NRTError(f"env name {spec.name!r} is registered twice")
    _SPECS[spec.name] = spec
    return spec


def list_envs() -> list[str]:
    """The names :func:`make_env` accepts, sorted."""
    return sorted(_SPECS)


def env_spec(name: str) -> EnvSpec:
    """The :class:`EnvSpec` of ``name``.

    Raises:
        NRTError: an unknown name (the message lists the known ones).
    """
    if name not in _SPECS:
        raise NRTError(f"unknown env {name!r}; known: {list_envs()!r}")
    return _SPECS[name]


def task_machine(name: str, **options: Any) -> RewardMachine:
    """The machine :func:`make_env` attaches to ``name`` built with ``options``, without building the env.

    The shipped machine unless the options change it (``checkpoints`` of the sparse MuJoCo tasks).

    Examples:
        >>> len(task_machine("SparseAnt").states), len(task_machine("SparseAnt", checkpoints=[1, 2], goal=3).states)
        (10, 4)
    """
    spec = env_spec(name)
    return spec.load_rm() if spec.machine_for is None else spec.machine_for(**options)


def load_rm(name: str) -> RewardMachine:
    """The shipped reward machine of env ``name``.

    Raises:
        NRTError: for an unknown name (the message lists the known names).
    """
    if name not in _SPECS:
        raise NRTError(f"no reward machine is shipped for {name!r}; known: {list_envs()!r}")
    return _SPECS[name].load_rm()


def build(name: str, **options: Any) -> Built:
    """Runs the builder of ``name``; unknown options are an error naming the accepted ones."""
    builder = env_spec(name).builder
    params = inspect.signature(builder).parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    unknown = sorted(set(options) - set(params))
    if unknown and not takes_any:
        raise NRTError(f"{name!r} does not take option(s) {unknown!r}; options: {sorted(params)!r}")
    return builder(**options)


def make_env(
    name: str,
    *,
    rm: RewardMachine | None = None,
    conditions: Mapping[str, Any] | None = None,
    rm_transforms: bool = True,
    step_on_reset: bool = False,
    **options: Any,
) -> EnvBase:
    """The TorchRL env ``name`` with its labeler and RM state tracking attached.

    Another machine than the shipped one is given as ``rm`` with its labeler ``conditions`` — the
    one way to swap a machine, here and in :func:`make_stacked_env` (a file:
    ``RewardMachine.from_file``; a folder of ``nrt generate``:
    ``rm, conditions = torchrl_nrt.generation.load_generated(folder)``).

    Args:
        name: one of :func:`list_envs`.
        rm: a machine replacing the shipped one (with ``conditions``).
        conditions: the labeler conditions of ``rm`` (with ``rm``).
        rm_transforms: attach the labeler and the RM state transform (``False``: the bare task).
        step_on_reset: passed to :class:`~torchrl_nrt.transforms.RewardMachineTransform`.
        **options: the env's own options (see each builder's docstring).

    Raises:
        NRTError: an unknown name or option, or only one of ``rm`` and ``conditions``.
    """
    if (rm is None) != (conditions is None):
        raise NRTError(f"make_env({name!r}): give both rm and conditions or neither")
    built = build(name, **options)
    if not rm_transforms:
        return built.env
    if rm is None or conditions is None:
        rm, conditions = built.rm, built.conditions
    return attach_machine(built.env, rm, conditions, step_on_reset=step_on_reset)


def attach_machine(
    env: EnvBase, rm: RewardMachine, conditions: Mapping[str, Any], *, step_on_reset: bool = False
) -> TransformedEnv:
    """``env`` with a :class:`LabelingTransform` and a :class:`RewardMachineTransform` for ``rm`` appended.

    Args:
        env: any TorchRL env (a ``TransformedEnv`` gets the transforms appended to its own).
        rm: the machine.
        conditions: proposition → condition (JSON form or condition), one per machine proposition.
        step_on_reset: see :class:`~torchrl_nrt.transforms.RewardMachineTransform`.

    Raises:
        UnknownPropositionError: ``conditions`` does not cover the machine's propositions exactly.
        MissingEntryError: a condition reads an entry the env does not provide (when the specs are read).
    """
    stack = [LabelingTransform(rm, conditions), RewardMachineTransform(rm, step_on_reset=step_on_reset)]
    if isinstance(env, TransformedEnv):
        for t in stack:
            env.append_transform(t)
        return env
    return TransformedEnv(env, Compose(*stack))


def make_stacked_env(
    name: str,
    table: RewardTable | None = None,
    *,
    rm: RewardMachine | None = None,
    conditions: Mapping[str, Any] | None = None,
    one_hot: bool = False,
    write_labels: bool = False,
    write_env_terminated: bool = False,
    **options: Any,
) -> TransformedEnv:
    """The TorchRL env ``name`` with one fused :class:`~torchrl_nrt.transforms.RewardMachineStack`.

    The entries equal those of :func:`make_env` followed by
    :class:`~torchrl_nrt.transforms.RewardMachineReward` (when ``table`` is given) and
    :class:`~torchrl_nrt.transforms.RewardMachineStateObservation` (when ``one_hot``), less the
    labels and transition entries, which the stack keeps to itself.

    Args:
        name: one of :func:`list_envs`.
        table: the RM reward table (``None``: no RM reward stage).
        rm: a machine replacing the shipped one (with ``conditions``; see :func:`make_env`).
        conditions: the labeler conditions of ``rm`` (with ``rm``).
        one_hot: also write the one-hot RM state (``"rm_state_onehot"``).
        write_labels: also write the labels (what
            :class:`~torchrl_nrt.replay.CounterfactualReplayBuffer` reads from stored data).
        write_env_terminated: also write the env's own ``terminated`` (read by the same buffer).
        **options: the env's own options (see each builder's docstring).

    Raises:
        NRTError: an unknown name or option, or only one of ``rm`` and ``conditions``.

    Examples:
        >>> from torchrl_nrt.rm.reward_table import RewardTable
        >>> from torchrl_nrt.envs import load_rm
        >>> env = make_stacked_env("NChain-5", RewardTable.from_machine(load_rm("NChain-5")), one_hot=True)
        >>> sorted(k for k in env.observation_spec.keys() if k.startswith("rm_"))
        ['rm_state', 'rm_state_onehot']
    """
    if (rm is None) != (conditions is None):
        raise NRTError(f"make_stacked_env({name!r}): give both rm and conditions or neither")
    built = build(name, **options)
    if rm is None or conditions is None:
        rm, conditions = built.rm, built.conditions
    stack = RewardMachineStack(
        rm, conditions, table, one_hot=one_hot, write_labels=write_labels, write_env_terminated=write_env_terminated
    )
    if isinstance(built.env, TransformedEnv):
        built.env.append_transform(stack)
        return built.env
    return TransformedEnv(built.env, stack)
