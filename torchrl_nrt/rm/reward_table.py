r"""Edge-reward tables: what a reward machine pays on each transition.

A table holds, per transition id (edges in text order, then one "stay" per state index):

* ``coefficients[t] = (constant, control, forward)``: a reward linear in the env's control and
  forward terms (a machine's own ``ConstantRewardFunction``/``RewardControl``/... rewards);
* ``shaping[t]``: whether the transition also pays the potential-based term (Eq. 4 of the paper)
  ``γ·φ(u')·(1 − terminated) − φ(u)``.

With ``terminal_potential="zero"`` (the paper's, policy-invariant reading) the potential of the
next state counts as 0 when the step *terminated* (an RM terminal state or the env's own
termination) and is kept on truncation, so over an episode the shaping terms telescope:
``Σ_t γ^t F_t = γ^T φ(u_T)·(1 − terminated_T) − φ(u_0)``. With ``terminal_potential="keep"`` the
next state's own potential is used on every step, terminated or not (the progress shaping of
:func:`~torchrl_nrt.translation.translate`: reaching the goal or dying keeps the progress made).

``failure_penalty`` (with the machine's ``terminal`` states) is a plain reward, not a potential
term: a step that the *env* terminates while the machine's next state is not terminal (a robot
falling over, not the goal) pays ``−failure_penalty``. Sparse robot tasks drop the env's
per-step alive reward, so without it a policy paying a control cost learns to fall at once.

Constant machine rewards, potential shaping and translated tables are all tables.

Examples:
    >>> import torch
    >>> from torchrl_nrt import RewardMachine
    >>> rm = RewardMachine.from_text("0\n[2]\n(0, 1, 'a', ConstantRewardFunction(0))\n"
    ...                              "(1, 2, 'b', ConstantRewardFunction(1))")
    >>> table = RewardTable.potential_shaping(rm, {0: 1.0, 1: 2.0, 2: 0.0}, gamma=0.5)
    >>> u, u_next, t = torch.tensor([0, 1]), torch.tensor([1, 2]), torch.tensor([0, 1])
    >>> table.reward(u, u_next, t, terminated=torch.tensor([False, True]))  # 0.5*2-1, 0.5*0*0-2
    tensor([ 0., -2.])
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
from torch import nn

from torchrl_nrt.errors import RewardTableError
from torchrl_nrt.rm.machine import RewardMachine

__all__ = ["TABLE_FORMAT", "TERMINAL_POTENTIALS", "RewardTable", "potentials_tensor"]

TABLE_FORMAT = "torchrl_nrt.table/1"
TERMINAL_POTENTIALS = ("zero", "keep")


def potentials_tensor(
    rm: RewardMachine, potentials: Mapping[int, float] | Sequence[float] | torch.Tensor
) -> torch.Tensor:
    """A float32 ``[len(rm.states)]`` vector of potentials, indexed by state index.

    Args:
        rm: the machine.
        potentials: state id → potential (every state), or a sequence/tensor in state-index order.

    Raises:
        RewardTableError: on a missing or unknown state, a wrong length or a non-finite value.
    """
    if isinstance(potentials, Mapping):
        unknown = sorted(set(potentials) - set(rm.states))
        missing = [s for s in rm.states if s not in potentials]
        if unknown or missing:
            raise RewardTableError(
                f"potentials must give every state of the machine: missing {missing!r}, unknown {unknown!r}"
            )
        values = torch.tensor([float(potentials[s]) for s in rm.states], dtype=torch.float32)
    else:
        values = torch.as_tensor(potentials, dtype=torch.float32).flatten().clone()
        if values.numel() != len(rm.states):
            raise RewardTableError(
                f"expected {len(rm.states)} potentials (one per state {rm.states!r}), got {values.numel()}"
            )
    if not torch.isfinite(values).all():
        raise RewardTableError(f"potentials must be finite, got {values.tolist()!r}")
    return values


class RewardTable(nn.Module):
    """Per-transition rewards of one machine, as registered buffers.

    Args:
        coefficients: ``[T, 3]`` ``(constant, control, forward)`` per transition id.
        shaping: ``[T]`` bool, the transitions that pay the potential term.
        potentials: ``[U]`` potential per state index.
        gamma: the shaping discount γ_R.
        terminal_potential: ``"zero"`` (φ(next) = 0 on termination) or ``"keep"`` (φ(next) always).
        failure_penalty: paid (negated) on a step the env terminates outside the machine's terminal
            states; needs ``terminal``.
        terminal: ``[U]`` bool, the machine's terminal states (see :meth:`with_failure_penalty`).

    Raises:
        RewardTableError: on inconsistent shapes, a γ outside ``[0, 1]``, an unknown
            ``terminal_potential``, or a negative, non-finite or machine-less ``failure_penalty``.
    """

    def __init__(
        self,
        coefficients: torch.Tensor,
        shaping: torch.Tensor,
        potentials: torch.Tensor,
        gamma: float = 1.0,
        terminal_potential: str = "zero",
        failure_penalty: float = 0.0,
        terminal: torch.Tensor | Sequence[bool] | None = None,
    ) -> None:
        super().__init__()
        coefficients = torch.as_tensor(coefficients, dtype=torch.float32)
        shaping = torch.as_tensor(shaping, dtype=torch.bool)
        potentials = torch.as_tensor(potentials, dtype=torch.float32)
        if coefficients.ndim != 2 or coefficients.shape[1] != 3:
            raise RewardTableError(f"coefficients must have shape [T, 3], got {tuple(coefficients.shape)!r}")
        if shaping.shape != coefficients.shape[:1]:
            raise RewardTableError(
                f"shaping must have shape {tuple(coefficients.shape[:1])!r} (one per transition), "
                f"got {tuple(shaping.shape)!r}"
            )
        if potentials.ndim != 1:
            raise RewardTableError(f"potentials must be a vector, got shape {tuple(potentials.shape)!r}")
        if not (0.0 <= gamma <= 1.0) or not math.isfinite(gamma):
            raise RewardTableError(f"gamma must lie in [0, 1], got {gamma!r}")
        if terminal_potential not in TERMINAL_POTENTIALS:
            raise RewardTableError(
                f"terminal_potential must be one of {TERMINAL_POTENTIALS!r}, got {terminal_potential!r}"
            )
        if not (math.isfinite(failure_penalty) and failure_penalty >= 0):
            raise RewardTableError(f"failure_penalty must be a finite number >= 0, got {failure_penalty!r}")
        if terminal is None and failure_penalty:
            raise RewardTableError("failure_penalty needs the machine's terminal states (terminal=...)")
        terminal = (
            torch.zeros(potentials.shape, dtype=torch.bool)
            if terminal is None
            else torch.as_tensor(terminal, dtype=torch.bool)
        )
        if terminal.shape != potentials.shape:
            raise RewardTableError(
                f"terminal must have shape {tuple(potentials.shape)!r} (one per state), got {tuple(terminal.shape)!r}"
            )
        self.gamma = float(gamma)
        self.terminal_potential = terminal_potential
        self.failure_penalty = float(failure_penalty)
        self.register_buffer("terminal", terminal)
        self.register_buffer("coefficients", coefficients)
        self.register_buffer("shaping", shaping)
        self.register_buffer("potentials", potentials)
        # derived, per-term columns (one index op each per step); not saved in state dicts
        self.register_buffer("constant_coef", coefficients[:, 0].clone(), persistent=False)
        self.register_buffer("control_coef", coefficients[:, 1].clone(), persistent=False)
        self.register_buffer("forward_coef", coefficients[:, 2].clone(), persistent=False)
        self.register_buffer("shaping_weight", shaping.to(torch.float32), persistent=False)
        self._shaping_mode = "none" if not shaping.any() else "all" if shaping.all() else "some"

    @classmethod
    def from_machine(cls, rm: RewardMachine) -> RewardTable:
        """The machine's own edge rewards (stay transitions pay 0), no shaping."""
        coefs = [e.reward.coefficients for e in rm.edges] + [(0.0, 0.0, 0.0)] * len(rm.states)
        return cls(
            torch.tensor(coefs, dtype=torch.float32).reshape(-1, 3),
            torch.zeros(rm.num_transitions, dtype=torch.bool),
            torch.zeros(len(rm.states)),
        )

    @classmethod
    def potential_shaping(
        cls,
        rm: RewardMachine,
        potentials: Mapping[int, float] | Sequence[float] | torch.Tensor,
        gamma: float,
        *,
        keep_machine_rewards: bool = False,
    ) -> RewardTable:
        """Potential-based shaping ``γ·φ(u')·(1 − terminated) − φ(u)`` on every transition (Eq. 4).

        Args:
            rm: the machine.
            potentials: see :func:`potentials_tensor`.
            gamma: the shaping discount γ_R.
            keep_machine_rewards: also pay the machine's own edge rewards.
        """
        base = cls.from_machine(rm).coefficients if keep_machine_rewards else torch.zeros(rm.num_transitions, 3)
        return cls(base, torch.ones(rm.num_transitions, dtype=torch.bool), potentials_tensor(rm, potentials), gamma)

    def with_failure_penalty(self, rm: RewardMachine, penalty: float) -> RewardTable:
        r"""This table, also paying ``−penalty`` on a step the env terminates outside ``rm``'s terminal states.

        Examples:
            >>> from torchrl_nrt import RewardMachine
            >>> rm = RewardMachine.from_text("0\n[1]\n(0, 1, 'a', ConstantRewardFunction(1))")
            >>> table = RewardTable.from_machine(rm).with_failure_penalty(rm, 5.0)
            >>> u, u_next, t = torch.tensor([0, 0, 0]), torch.tensor([0, 1, 0]), torch.tensor([1, 0, 1])
            >>> table.reward(u, u_next, t, terminated=torch.tensor([False, True, True]))  # stay, goal, fall
            tensor([ 0.,  1., -5.])
        """
        self.check_machine(rm)
        terminal = torch.zeros(len(rm.states), dtype=torch.bool)
        terminal[[rm.state_index(s) for s in rm.terminal_states]] = True
        return type(self)(
            self.coefficients, self.shaping, self.potentials, self.gamma, self.terminal_potential, penalty, terminal
        )

    @property
    def num_transitions(self) -> int:
        """Number of transition ids."""
        return self.coefficients.shape[0]

    @property
    def num_states(self) -> int:
        """Number of state indices."""
        return self.potentials.shape[0]

    @property
    def uses_control(self) -> bool:
        """Whether some transition reads the env's control term."""
        return bool((self.coefficients[:, 1] != 0).any())

    @property
    def uses_forward(self) -> bool:
        """Whether some transition reads the env's forward term."""
        return bool((self.coefficients[:, 2] != 0).any())

    def check_machine(self, rm: RewardMachine) -> None:
        """Raises :class:`~torchrl_nrt.errors.RewardTableError` unless the table's sizes fit ``rm``."""
        if self.num_transitions != rm.num_transitions or self.num_states != len(rm.states):
            raise RewardTableError(
                f"the reward table has {self.num_transitions} transitions and {self.num_states} states, "
                f"the machine {rm.num_transitions} transitions and {len(rm.states)} states"
            )
        if self.failure_penalty:
            terminal = [rm.states[i] for i in self.terminal.nonzero().flatten().tolist()]
            if set(terminal) != set(rm.terminal_states):
                raise RewardTableError(
                    f"the reward table's failure_penalty counts states {terminal!r} as terminal, "
                    f"the machine's terminal states are {list(rm.terminal_states)!r}"
                )

    def edge_reward(
        self, transition: torch.Tensor, control: torch.Tensor | None = None, forward: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The linear part ``constant + control·c + forward·f`` of ``transition`` (a term left ``None`` is 0)."""
        out = self.constant_coef[transition]
        if control is not None:
            out = out + self.control_coef[transition] * control.reshape(transition.shape)
        if forward is not None:
            out = out + self.forward_coef[transition] * forward.reshape(transition.shape)
        return out

    def reward(
        self,
        u: torch.Tensor,
        u_next: torch.Tensor,
        transition: torch.Tensor,
        terminated: torch.Tensor,
        control: torch.Tensor | None = None,
        forward: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The table's reward for a batch of transitions (all arguments of one shape; float32 out)."""
        out = self.edge_reward(transition, control, forward)
        terminated = terminated.reshape(transition.shape)
        if self.failure_penalty:
            out = out - self.failure_penalty * (terminated & ~self.terminal[u_next]).to(out.dtype)
        if self._shaping_mode == "none":
            return out
        next_potential = self.potentials[u_next]
        if self.terminal_potential == "zero":
            next_potential = torch.where(terminated, 0.0, next_potential)
        shaped = self.gamma * next_potential - self.potentials[u]
        if self._shaping_mode == "some":
            shaped = self.shaping_weight[transition] * shaped
        return out + shaped

    def step_constants(self, source: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        r"""``[T, 2]``: :meth:`reward` of each transition with the env's terms at 0.

        Column 0 is for a step that does not end the episode, column 1 for one that does.
        A transition fixes the state it leaves (``source[t]``) and enters (``target[t]``), so this is the
        whole reward but ``control_coef·control + forward_coef·forward``: the single-env path of the
        stack reads it from here instead of computing the formula again.

        Examples:
            >>> from torchrl_nrt import RewardMachine
            >>> rm = RewardMachine.from_text("0\n[1]\n(0, 1, 'a', ConstantRewardFunction(1))")
            >>> table = RewardTable.potential_shaping(rm, [0.0, 5.0], gamma=0.9, keep_machine_rewards=True)
            >>> table.step_constants(
            ...     torch.tensor([0, 0, 1]), torch.tensor([1, 0, 1])
            ... ).tolist()  # edge, stay in 0, stay in 1
            [[5.5, 1.0], [0.0, 0.0], [-0.5, -5.0]]
        """
        t = torch.arange(self.num_transitions, device=self.constant_coef.device).unsqueeze(-1).expand(-1, 2)
        terminated = torch.tensor([False, True], device=t.device).expand_as(t)
        source, target = source.to(t.device), target.to(t.device)
        return self.reward(source[t], target[t], t, terminated)

    def to_json(self, rm: RewardMachine | None = None) -> dict[str, object]:
        """The table as a JSON object (with the machine's text when given)."""
        out: dict[str, object] = {
            "format": TABLE_FORMAT,
            "gamma": self.gamma,
            "terminal_potential": self.terminal_potential,
            "coefficients": self.coefficients.tolist(),
            "shaping": self.shaping.tolist(),
            "potentials": self.potentials.tolist(),
        }
        if self.failure_penalty:
            out["failure_penalty"] = self.failure_penalty
            out["terminal"] = self.terminal.tolist()
        if rm is not None:
            self.check_machine(rm)
            out["machine"] = rm.to_text()
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, object], *, source: str = "<json>") -> RewardTable:
        """Reads :meth:`to_json`'s object.

        Raises:
            RewardTableError: naming ``source`` and the key, on a wrong format or a missing key.
        """
        if data.get("format") != TABLE_FORMAT:
            raise RewardTableError(
                f"{source}: not a reward table (format {data.get('format')!r}, expected {TABLE_FORMAT!r})"
            )
        missing = [k for k in ("gamma", "coefficients", "shaping", "potentials") if k not in data]
        if missing:
            raise RewardTableError(f"{source}: missing key(s) {missing!r}")
        return cls(
            torch.tensor(data["coefficients"], dtype=torch.float32).reshape(-1, 3),
            torch.tensor(data["shaping"], dtype=torch.bool),
            torch.tensor(data["potentials"], dtype=torch.float32),
            float(data["gamma"]),  # type: ignore[arg-type]
            str(data.get("terminal_potential", "zero")),  # tables written before the option: "zero"
            float(data.get("failure_penalty", 0.0)),  # type: ignore[arg-type]
            data.get("terminal"),  # type: ignore[arg-type]
        )

    def extra_repr(self) -> str:
        """The table's sizes, discount and terminal-potential mode, for the module's repr."""
        return (
            f"transitions={self.num_transitions}, states={self.num_states}, gamma={self.gamma}, "
            f"terminal_potential={self.terminal_potential!r}"
            + (f", failure_penalty={self.failure_penalty}" if self.failure_penalty else "")
        )
