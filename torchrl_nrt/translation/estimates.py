"""Potentials estimated from TorchRL data and envs.

* :func:`potentials_from_rollout`: Eq. 5 from collected data and any value function: the mean of
  ``V(s, u)`` over the visited steps whose RM state is ``u``. Non-terminal states never visited are
  reported in :attr:`~torchrl_nrt.translation.potentials.Potentials.unvisited` and hold NaN, never a
  silent 0; a terminal state with no sample gets 0 (the value once the task has ended).
* :class:`ProductValues`: value iteration over the product of a deterministic tabular env
  (NChain, TextSign, ...) and its machine, found by stepping the env itself; the exact ``V*(s, u)``
  to check a learned estimate against.

Examples:
    >>> from torchrl_nrt.envs import make_env
    >>> exact = ProductValues(make_env("NChain-5", max_steps=1000), gamma=0.9)
    >>> [round(v, 3) for v in exact.potentials().values.tolist()]
    [0.809, 0.899, 0.999, 0.728, 0.655, 0.0]
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable

import torch
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv

from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.transforms import LabelingTransform, RewardMachineTransform
from torchrl_nrt.transforms.keys import RM_STATE_KEY
from torchrl_nrt.translation.potentials import Potentials, check_gamma

__all__ = ["ProductValues", "potentials_from_rollout"]


def potentials_from_rollout(
    data: TensorDictBase,
    value: Callable[[TensorDictBase], torch.Tensor | TensorDictBase],
    rm: RewardMachine,
    *,
    gamma: float,
    state_key: str = RM_STATE_KEY,
    value_key: str = "state_value",
) -> Potentials:
    """Eq. 5: ``φ(u)`` = mean of ``V(s, u)`` over the samples of ``data`` whose RM state is ``u``.

    Args:
        data: collected transitions (any batch shape) holding ``state_key`` at the root.
        value: a value function of the root samples: returns ``V`` as a tensor, or a tensordict with
            ``value_key`` (a TorchRL ``ValueOperator`` does).
        rm: the source machine.
        gamma: the discount of the value function (kept with the potentials).
        state_key: the entry of ``data`` holding the RM state index.
        value_key: the entry of ``value``'s tensordict output holding ``V``.

    Raises:
        NRTError: the data lacks ``state_key`` or the values do not match its shape.
    """
    if state_key not in data.keys(include_nested=True):
        raise NRTError(
            f"potentials_from_rollout needs {state_key!r} in the data; present: {sorted(map(str, data.keys()))!r}"
        )
    flat = data.reshape(-1)
    with torch.no_grad():
        out = value(flat.exclude("next") if "next" in flat.keys() else flat)
    v = out.get(value_key) if isinstance(out, TensorDictBase) else out
    v = v.reshape(-1).to(torch.float64)
    u = flat.get(state_key).reshape(-1)
    if v.shape != u.shape:
        raise NRTError(f"the value function gave {tuple(v.shape)!r} values for {tuple(u.shape)!r} samples")
    n = len(rm.states)
    sums = torch.zeros(n, dtype=torch.float64).index_add_(0, u.cpu(), v.cpu())
    counts = torch.zeros(n, dtype=torch.int64).index_add_(0, u.cpu(), torch.ones_like(u.cpu()))
    values = torch.where(counts > 0, sums / counts.clamp(min=1), torch.nan)
    terminal = torch.tensor([s in rm.terminal_states for s in rm.states])
    values = torch.where(terminal & (counts == 0), 0.0, values)  # V = 0 once the task has ended
    return Potentials(rm, values.to(torch.float32), counts, gamma)


def _find(env: TransformedEnv, cls: type) -> object:
    for t in env.transform:
        if isinstance(t, cls):
            return t
    raise NRTError(f"ProductValues needs an env built by make_env with a {cls.__name__}; got {env.transform!r}")


class ProductValues:
    """Exact ``V*(s, u)`` of a deterministic tabular env times its machine, by value iteration.

    The product states are found by breadth-first search from the reset state, stepping the base
    env on every action (``env`` as :func:`torchrl_nrt.envs.make_env` builds it, unbatched). Entries
    named in ``frozen`` (the step counter) are held at their reset value, so the values are those of
    the stationary task (rewards as on the first step).

    Args:
        env: the env with its labeler and RM state transform.
        gamma: the discount.

    Keyword Args:
        frozen: state entries held at their reset value.
        max_states: a bound on the search.
    """

    def __init__(
        self, env: TransformedEnv, gamma: float, *, frozen: tuple[str, ...] = ("used_steps",), max_states: int = 200_000
    ) -> None:
        check_gamma(gamma)
        self.gamma = gamma
        self.labeler: LabelingTransform = _find(env, LabelingTransform)  # type: ignore[assignment]
        self.tracker: RewardMachineTransform = _find(env, RewardMachineTransform)  # type: ignore[assignment]
        self.rm = self.tracker.rm
        self.base = env.base_env
        self.state_keys = sorted(str(k) for k in self.base.state_spec.keys(True, True))
        self.frozen = frozen
        self.num_actions = int(self.base.full_action_spec["action"].space.n)
        self._explore(self.base.reset(), max_states)
        self._iterate()

    def key(self, td: TensorDictBase, u: int) -> Hashable:
        """The product-state key of one (unbatched) sample."""
        return tuple(tuple(td.get(k).reshape(-1).tolist()) for k in self.state_keys if k not in self.frozen) + (u,)

    def _explore(self, reset: TensorDictBase, max_states: int) -> None:
        start_state = reset.select(*self.state_keys)
        self._frozen_values = {k: start_state.get(k).clone() for k in self.frozen if k in start_state.keys()}
        start = (start_state, self.rm.initial_index)
        self.states: dict[Hashable, tuple[TensorDictBase, int]] = {self.key(*start): start}
        self.edges: dict[Hashable, list[tuple[float, bool, Hashable]]] = {}
        frontier = [self.key(*start)]
        terminal = self.tracker.compiled.terminal
        while frontier:
            nxt_frontier = []
            for k in frontier:
                state, u = self.states[k]
                if bool(terminal[u]):
                    self.edges[k] = []
                    continue
                self.edges[k] = []
                for a in range(self.num_actions):
                    td = state.clone().set("action", torch.tensor(a))
                    out = self.base.step(td).get("next")
                    labels = self.labeler.label(td, out)
                    u_next = int(self.tracker.compiled.step(torch.tensor(u), labels)[0])
                    ended = bool(out.get("terminated").any()) or bool(terminal[u_next])
                    nxt_state = out.select(*self.state_keys).update(self._frozen_values)
                    nk = self.key(nxt_state, u_next)
                    self.edges[k].append((float(out.get("reward").sum()), ended, nk))
                    if nk not in self.states:
                        if len(self.states) >= max_states:
                            raise NRTError(f"ProductValues found more than max_states={max_states!r} product states")
                        self.states[nk] = (nxt_state, u_next)
                        nxt_frontier.append(nk)
            frontier = nxt_frontier

    def _iterate(self, tol: float = 1e-9) -> None:
        v = dict.fromkeys(self.states, 0.0)
        while True:
            delta = 0.0
            for k, options in self.edges.items():
                if not options:
                    continue
                best = max(r + (0.0 if ended else self.gamma * v[nk]) for r, ended, nk in options)
                delta = max(delta, abs(best - v[k]))
                v[k] = best
            if delta < tol:
                break
        self.values = v

    def value_of(self, td: TensorDictBase) -> torch.Tensor:
        """``V*`` of each sample of a (batched) tensordict holding the state entries and ``rm_state``."""
        flat = td.reshape(-1)
        out = []
        for i in range(flat.shape[0]):
            sample = flat[i]
            k = self.key(sample.select(*self.state_keys), int(sample.get(self.tracker.state_key)))
            if k not in self.values:
                raise NRTError(f"state {k!r} is not reachable in the product MDP")
            out.append(self.values[k])
        return torch.tensor(out, dtype=torch.float32).reshape(td.shape)

    def potentials(self) -> Potentials:
        """``φ(u)``: the mean of ``V*(s, u)`` over the reachable product states with RM state ``u``."""
        n = len(self.rm.states)
        sums, counts = [0.0] * n, [0] * n
        for k, (_, u) in self.states.items():
            sums[u] += self.values[k]
            counts[u] += 1
        values = [s / c if c else math.nan for s, c in zip(sums, counts, strict=True)]
        return Potentials(self.rm, torch.tensor(values, dtype=torch.float32), torch.tensor(counts), self.gamma)
