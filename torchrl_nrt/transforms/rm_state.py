r"""Reward-machine state tracking, ``u' = δ_u(u, L(s'))``, as a TorchRL transform.

The RM state lives in the tensordict (declared in the observation and state specs, the
``StepCounter`` pattern), so the transform works outside and inside ``SerialEnv``/``ParallelEnv``
workers, with partial resets, in any collector and replay buffer. The transform holds no tensors:
it steps with the machine's tables on the data's device, from the machine's own cache
(:meth:`RewardMachine.compile <torchrl_nrt.rm.RewardMachine.compile>`).

At reset every env being reset starts in the initial state (``step_on_reset=True`` instead takes
the transition on the labels of s0). At step the transform reads ``u`` from the root tensordict and
the labels from ``"next"``, writes ``u'`` and the transition id, and on reaching a terminal RM state
sets ``terminated`` and ``done`` (never ``truncated``).

Examples:
    >>> import torch
    >>> from torchrl.envs import Compose, TransformedEnv
    >>> from torchrl.testing.mocking_classes import CountingEnv
    >>> from torchrl_nrt import RewardMachine
    >>> from torchrl_nrt.transforms import LabelingTransform
    >>> rm = RewardMachine.from_text("0\n[2]\n(0, 1, 'two', ConstantRewardFunction(0))\n"
    ...                              "(1, 2, 'four', ConstantRewardFunction(1))")
    >>> labeler = LabelingTransform(rm, {"two": {"key": "observation", "op": ">=", "value": 2, "index": 0},
    ...                                  "four": {"key": "observation", "op": ">=", "value": 4, "index": 0}})
    >>> env = TransformedEnv(CountingEnv(max_steps=10), Compose(labeler, RewardMachineTransform(rm)))
    >>> step_one = lambda td: td.set("action", env.action_spec.one())  # always count up
    >>> data = env.rollout(10, step_one)
    >>> data["next", "rm_state"].tolist(), data["next", "terminated"].squeeze(-1).tolist()
    ([0, 1, 1, 2], [False, False, False, True])
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Categorical, Composite
from torchrl.envs import Transform

from torchrl_nrt.errors import require_entry
from torchrl_nrt.rm.compiled import DEFAULT_MAX_TABLE_BITS, CompiledRewardMachine
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.transforms._common import reset_mask
from torchrl_nrt.transforms.keys import RM_LABELS_KEY, RM_STATE_KEY, RM_TRANSITION_KEY

__all__ = ["RewardMachineTransform"]


class RewardMachineTransform(Transform):
    """Tracks the RM state of every env; ends episodes on terminal RM states.

    Args:
        rm: the reward machine.

    Keyword Args:
        labels_key: the labels entry (written by a :class:`~torchrl_nrt.transforms.LabelingTransform`
            placed before this transform).
        state_key: the RM state entry (int64 index into ``rm.states``).
        transition_key: the transition id entry (see :mod:`torchrl_nrt.rm.compiled`).
        step_on_reset: take the transition on the reset observation's labels.
        terminated_key, done_key: the flags set when the machine reaches a terminal state.
        env_terminated_key: also write the env's own ``terminated`` there, before the machine's
            terminal states are added (``None``: not written; see
            :class:`~torchrl_nrt.replay.CounterfactualReplayBuffer`).
        max_table_bits: see :class:`~torchrl_nrt.rm.compiled.CompiledRewardMachine`.
    """

    def __init__(
        self,
        rm: RewardMachine,
        *,
        labels_key: NestedKey = RM_LABELS_KEY,
        state_key: NestedKey = RM_STATE_KEY,
        transition_key: NestedKey = RM_TRANSITION_KEY,
        step_on_reset: bool = False,
        terminated_key: NestedKey = "terminated",
        done_key: NestedKey = "done",
        env_terminated_key: NestedKey | None = None,
        max_table_bits: int = DEFAULT_MAX_TABLE_BITS,
    ) -> None:
        super().__init__(in_keys=[labels_key], out_keys=[state_key, transition_key])
        self.rm = rm
        self.max_table_bits = max_table_bits
        self.step_on_reset = step_on_reset
        self.terminated_key = terminated_key
        self.done_key = done_key
        self.env_terminated_key = env_terminated_key
        self._has_terminals = bool(rm.terminal_states)

    @property
    def compiled(self) -> CompiledRewardMachine:
        """The machine's tensor tables on the CPU (``rm.compile``, the machine's own per-device cache)."""
        return self.compiled_on(torch.device("cpu"))

    def compiled_on(self, device: torch.device) -> CompiledRewardMachine:
        """The machine's tensor tables on ``device``, from ``rm.compile`` (one copy per machine and device)."""
        return self.rm.compile(device, max_table_bits=self.max_table_bits)

    @property
    def labels_key(self) -> NestedKey:
        """The labels entry read."""
        return self.in_keys[0]

    @property
    def state_key(self) -> NestedKey:
        """The RM state entry written."""
        return self.out_keys[0]

    @property
    def transition_key(self) -> NestedKey:
        """The transition id entry written."""
        return self.out_keys[1]

    def _labels(self, tensordict: TensorDictBase) -> torch.Tensor:
        hint = "; put a LabelingTransform before the RewardMachineTransform"
        return require_entry(tensordict, self.labels_key, type(self).__name__, hint)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        device = tensordict_reset.device or torch.device("cpu")
        u0 = torch.full(batch, self.rm.initial_index, dtype=torch.int64, device=device)
        transition = u0 + len(self.rm.edges)
        if self.step_on_reset:
            u0, transition = self.compiled_on(device).step(u0, self._labels(tensordict_reset))
        reset = reset_mask(tensordict, batch, device)
        prev_u = tensordict.get(self.state_key, None) if tensordict is not None else None
        prev_t = tensordict.get(self.transition_key, None) if tensordict is not None else None
        # Envs not being reset keep their values (TorchRL also restores them after _reset).
        if prev_u is not None:
            u0 = torch.where(reset, u0, prev_u)
        if prev_t is not None:
            transition = torch.where(reset, transition, prev_t)
        tensordict_reset.set(self.state_key, u0)
        tensordict_reset.set(self.transition_key, transition)
        if self.env_terminated_key is not None:
            tensordict_reset.set(self.env_terminated_key, torch.zeros((*batch, 1), dtype=torch.bool, device=device))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        u = require_entry(tensordict, self.state_key, type(self).__name__, "; was the env reset?")
        self.write_step(u, self._labels(next_tensordict), next_tensordict)
        return next_tensordict

    def write_step(
        self,
        u: torch.Tensor,
        labels: torch.Tensor,
        next_tensordict: TensorDictBase,
        *,
        write_transition: bool = True,
        owner: str | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One machine step from states ``u`` on ``labels``, written into ``next_tensordict``.

        Writes the next state (and the transition id unless ``write_transition`` is false) and sets
        ``terminated`` and ``done`` where the machine entered a terminal state. The one home of
        this step for every tensor path (this transform's ``_step`` and
        :class:`~torchrl_nrt.transforms.RewardMachineStack`'s).

        Returns:
            ``(next state indices, transition ids)``.
        """
        compiled = self.compiled_on(u.device)
        u_next, transition = compiled.step(u, labels)
        next_tensordict.set(self.state_key, u_next)
        if self.env_terminated_key is not None:
            flag = require_entry(next_tensordict, self.terminated_key, owner or type(self).__name__)
            next_tensordict.set(self.env_terminated_key, flag.clone())
        if write_transition:
            next_tensordict.set(self.transition_key, transition)
        if self._has_terminals:
            ended = compiled.terminal[u_next]
            if ended.device.type != "cpu" or ended.any():  # on CPU the check costs less than the writes
                for key in (self.terminated_key, self.done_key):
                    flag = require_entry(next_tensordict, key, owner or type(self).__name__)
                    next_tensordict.set(key, flag | ended.reshape(flag.shape))
        return u_next, transition

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Not available: RM state tracking needs the env's step order.

        Raises:
            NotImplementedError: always; run the transform inside a ``TransformedEnv``.
        """
        raise NotImplementedError(
            f"{type(self).__name__} tracks state across env steps and only runs inside a TransformedEnv; "
            "to relabel stored data, step the machine with RewardMachine.step"
        )

    def _specs(self, shape: torch.Size, device: torch.device | None) -> tuple[Categorical, Categorical]:
        state = Categorical(n=len(self.rm.states), shape=shape, dtype=torch.int64, device=device)
        transition = Categorical(n=self.rm.num_transitions, shape=shape, dtype=torch.int64, device=device)
        return state, transition

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """Declares the RM state and the transition id."""
        state, transition = self._specs(observation_spec.shape, observation_spec.device)
        observation_spec[self.state_key] = state
        observation_spec[self.transition_key] = transition
        if self.env_terminated_key is not None:
            shape = (*observation_spec.shape, 1)
            observation_spec[self.env_terminated_key] = Categorical(
                2, shape=shape, dtype=torch.bool, device=observation_spec.device
            )
        return observation_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        """Declares the RM state as a state entry, so batched envs and ``env.reset(td)`` carry it."""
        state_spec = input_spec.get("full_state_spec", None)
        if state_spec is None:
            state_spec = Composite(shape=input_spec.shape, device=input_spec.device)
        state_spec[self.state_key] = self._specs(input_spec.shape, input_spec.device)[0]
        input_spec["full_state_spec"] = state_spec
        return input_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(states={len(self.rm.states)}, propositions={list(self.rm.propositions)!r}, "
            f"state_key={self.state_key!r}, step_on_reset={self.step_on_reset})"
        )
