"""A tabular Q-learning source agent for the batched tensor envs (NChain, TextSign, ...).

The table is indexed by the product state: the named integer entries of the tensordict (the env's
position entries and the RM state), each with a finite range read from the env's specs, folded
into one index. Training steps the batched env with ε-greedy actions and one-step Q-learning
targets; ``value(td)`` is ``max_a Q`` for any batch of samples, the value function Eq. 5 averages.

Examples:
    >>> from torchrl_nrt.envs import make_env
    >>> agent = TabularQ(make_env("NChain-5", batch_size=[32], max_steps=200), ["position", "rm_state"], gamma=0.9)
    >>> stats = agent.train(frames=6400, seed=0)
    >>> stats["episodes"] > 0, agent.greedy_return(max_steps=20) > 0.9
    (True, True)
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from torchrl_nrt.errors import NRTError

__all__ = ["TabularQ"]


class TabularQ:
    """ε-greedy tabular Q-learning over the product of named integer entries.

    Args:
        env: a batched env with a categorical ``action`` (e.g. ``make_env("NChain-F", batch_size=[256])``).
        keys: the integer entries that identify a state (each needs finite bounds in the specs).

    Keyword Args:
        gamma: the discount.
        lr: the step size.
        epsilon: the final exploration rate; training decays it linearly from 1 over its first half.
    """

    def __init__(
        self, env: EnvBase, keys: Sequence[str], *, gamma: float, lr: float = 0.5, epsilon: float = 0.2
    ) -> None:
        self.env = env
        self.keys = list(keys)
        self.gamma, self.lr, self.epsilon = gamma, lr, epsilon
        self.num_actions = int(env.full_action_spec["action"].space.n)
        self._sizes = [self._size(k) for k in self.keys]
        size = 1
        for s in self._sizes:
            size *= s
        self.q = torch.zeros(size, self.num_actions)

    def _size(self, key: str) -> int:
        spec = self.env.observation_spec.get(key, None)
        if spec is None:
            raise NRTError(
                f"TabularQ: no observation entry {key!r}; "
                f"entries: {sorted(map(str, self.env.observation_spec.keys()))!r}"
            )
        space = spec.space
        if hasattr(space, "n"):
            per = int(space.n)
        elif hasattr(space, "high"):
            per = int(space.high.max().item()) + 1
        else:
            raise NRTError(f"TabularQ: entry {key!r} has no finite range ({type(spec).__name__})")
        return per ** max(1, spec.shape[len(self.env.batch_size) :].numel())

    def index(self, td: TensorDictBase) -> torch.Tensor:
        """The table row of each sample."""
        out = torch.zeros(td.batch_size, dtype=torch.int64)
        for key, size in zip(self.keys, self._sizes, strict=True):
            x = td.get(key).to(torch.int64)
            if x.ndim > len(td.batch_size):  # a vector entry such as a (row, col) position
                per = round(size ** (1 / x.shape[-1]))
                flat = torch.zeros(td.batch_size, dtype=torch.int64)
                for i in range(x.shape[-1]):
                    flat = flat * per + x[..., i]
                x = flat
            out = out * size + x
        return out

    def value(self, td: TensorDictBase) -> torch.Tensor:
        """``max_a Q(s, a)`` of each sample."""
        return self.q[self.index(td)].max(-1).values

    def act(self, td: TensorDictBase, epsilon: float) -> torch.Tensor:
        """ε-greedy actions (ties between equal values broken at random)."""
        q = self.q[self.index(td)]
        greedy = (q + 1e-6 * torch.rand(q.shape)).argmax(-1)
        explore = torch.rand(td.batch_size) < epsilon
        return torch.where(explore, torch.randint(self.num_actions, td.batch_size), greedy)

    def train(self, frames: int, *, seed: int = 0) -> dict[str, float]:
        """Runs Q-learning for ``frames`` env steps (summed over the batch); returns a few statistics."""
        torch.manual_seed(seed)
        batch = max(self.env.batch_size.numel(), 1)
        td = self.env.reset()
        episodes, returns = 0, []
        iterations = max(1, frames // batch)
        for it in range(iterations):
            row = self.index(td)
            epsilon = max(self.epsilon, 1.0 - (1.0 - self.epsilon) * it / max(1, iterations // 2))
            action = self.act(td, epsilon)
            out = self.env.step(td.set("action", action))
            nxt = out["next"]
            alive = ~nxt["terminated"].reshape(td.batch_size)
            target = nxt["reward"].reshape(td.batch_size) + self.gamma * alive * self.value(nxt)
            self.q[row, action] += self.lr * (target - self.q[row, action])
            done = nxt["done"].reshape(td.batch_size)
            episodes += int(done.sum())
            returns.extend(nxt["reward"].reshape(td.batch_size)[done].tolist())
            td = self.env.step_mdp(out)
            if done.any():
                td = self.env.reset(td.set("_reset", done.reshape(*td.batch_size, 1)))
        return {"episodes": episodes, "mean_final_reward": sum(returns) / max(len(returns), 1)}

    def rollout(self, steps: int, *, epsilon: float, seed: int = 0) -> TensorDictBase:
        """A rollout of the ε-greedy policy (the data Eq. 5 averages over)."""
        torch.manual_seed(seed)
        return self.env.rollout(steps, lambda td: td.set("action", self.act(td, epsilon)), break_when_any_done=False)

    def greedy_return(self, max_steps: int) -> float:
        """The mean undiscounted return of one greedy episode per env of the batch."""
        data = self.env.rollout(max_steps, lambda td: td.set("action", self.act(td, 0.0)), break_when_any_done=True)
        return float(data["next", "reward"].sum() / max(self.env.batch_size.numel(), 1))
