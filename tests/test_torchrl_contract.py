"""The TorchRL hooks the project overrides still exist, take the same arguments and are still called.

``docs/torchrl_api.md`` lists each non-public TorchRL name the project relies on and why; a TorchRL
release that renames one, changes its arguments or stops calling it per step fails here.
"""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest
from torchrl.collectors import RayWeightUpdater
from torchrl.envs import Compose, Transform, TransformedEnv

from torchrl_nrt.transforms import RewardMachineStack

from . import envs_for_tests as E

HOOKS = {  # class -> method -> its parameters (after self), as the project's overrides take them
    Transform: {"_step": ["tensordict", "next_tensordict"], "_inv_call": ["tensordict"]},
    Compose: {
        "_step": ["tensordict", "next_tensordict"],
        "_inv_call": ["tensordict"],
        "_post_step_mdp_hooks": ["tensordict", "tensordict_"],
        "transform_env_batch_size": ["batch_size"],
        "transform_env_device": ["device"],
        "empty_cache": [],
    },
    RayWeightUpdater: {"_skip_update": ["worker_id"], "_sync_weights_with_worker": ["worker_id", "server_weights"]},
}


@pytest.mark.parametrize(("cls", "name"), [(c, n) for c, methods in HOOKS.items() for n in methods])
def test_overridden_hooks_keep_their_signature(cls, name):
    method = getattr(cls, name, None)
    assert method is not None, f"TorchRL's {cls.__name__} no longer has {name}"
    params = list(inspect.signature(method).parameters)[1:]
    assert params == HOOKS[cls][name], f"{cls.__name__}.{name} now takes {params}"


def test_transformed_env_still_calls_the_stack_hooks_every_step(monkeypatch):
    calls: dict[str, int] = {}
    for name in ("_step", "_inv_call", "_post_step_mdp_hooks"):
        original = getattr(RewardMachineStack, name)

        def counted(self, *args, _original=original, _name=name):
            calls[_name] = calls.get(_name, 0) + 1
            return _original(self, *args)

        monkeypatch.setattr(RewardMachineStack, name, counted)
    env = E.counting_env_with_fused_stack(max_steps=10)
    assert isinstance(env, TransformedEnv)
    env.rollout(4, lambda td: td.set("action", env.action_spec.one()))
    assert calls == {"_step": 4, "_inv_call": 4, "_post_step_mdp_hooks": 4}, calls


def test_the_docs_list_every_overridden_hook():
    text = (Path(__file__).resolve().parent.parent / "docs" / "torchrl_api.md").read_text(encoding="utf-8")
    for cls, methods in HOOKS.items():
        for name in methods:
            assert f"`{cls.__name__}.{name}`" in text, f"docs/torchrl_api.md does not name {cls.__name__}.{name}"
