"""The SAC recipe's loss (recipes/utils_sac.TanhNormalSACLoss) against TorchRL's SACLoss: same losses, same
gradients."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss

RECIPES = Path(__file__).resolve().parent.parent / "recipes"
N_OBS, N_ACT, BATCH = 5, 3, 32


@pytest.fixture
def utils_sac(monkeypatch):
    monkeypatch.syspath_prepend(str(RECIPES))
    import utils_sac

    return utils_sac


def make_pair(utils_sac, loss_function: str, low: torch.Tensor, high: torch.Tensor, gamma: float = 0.9):
    """TorchRL's SACLoss and the recipe's loss on one actor, the recipe's Q nets holding SACLoss's parameters."""
    torch.manual_seed(0)
    actor_net = nn.Sequential(MLP(in_features=N_OBS, out_features=2 * N_ACT, num_cells=[16]), NormalParamExtractor())
    spec = Bounded(low, high, shape=(N_ACT,))
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], spec=spec, distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high},
    )  # fmt: skip
    qvalue = ValueOperator(
        MLP(in_features=N_OBS + N_ACT, out_features=1, num_cells=[16]), in_keys=["action", "observation"]
    )
    reference = SACLoss(
        actor, qvalue, num_qvalue_nets=2, loss_function=loss_function, delay_qvalue=True, action_spec=spec
    )
    reference.make_value_estimator(gamma=gamma)
    q_nets = nn.ModuleList(MLP(in_features=N_OBS + N_ACT, out_features=1, num_cells=[16]) for _ in range(2))
    loss = utils_sac.TanhNormalSACLoss(
        actor_net, q_nets, obs_key="observation", low=low, high=high, gamma=gamma, loss_function=loss_function
    )
    with torch.no_grad():
        for k in range(2):
            TensorDict.from_module(loss.q_nets[k]).data.copy_(reference.qvalue_network_params[k]["module"].data)
            # distinct delayed parameters, so that the targets' use of them is checked too
            reference.target_qvalue_network_params[k]["module"].data.mul_(0.5)
            TensorDict.from_module(loss.target_q_nets[k]).data.copy_(reference.target_qvalue_network_params[k]["module"].data)
        reference.log_alpha.data.fill_(-0.7)
        loss.log_alpha.data.fill_(-0.7)
    return reference, loss, actor_net


def make_batch(low: torch.Tensor, high: torch.Tensor) -> TensorDict:
    gen = torch.Generator().manual_seed(1)
    terminated = torch.rand(BATCH, 1, generator=gen) < 0.3
    action = low + (high - low) * torch.rand(BATCH, N_ACT, generator=gen)
    return TensorDict(
        {
            "observation": torch.randn(BATCH, N_OBS, generator=gen),
            "action": action,
            "next": {
                "observation": torch.randn(BATCH, N_OBS, generator=gen),
                "reward": torch.randn(BATCH, 1, generator=gen) * 10,
                "terminated": terminated,
                "done": terminated,
            },
        },
        [BATCH],
    )


def grads(module_params: list[torch.Tensor]) -> list[torch.Tensor]:
    return [p.grad.clone() for p in module_params]


@pytest.mark.parametrize("loss_function", ["l2", "smooth_l1"])
@pytest.mark.parametrize("bounds", [(-1.0, 1.0), (-0.4, 2.0)])
def test_losses_and_gradients_equal_torchrl_sacloss(utils_sac, loss_function, bounds):
    low, high = torch.full((N_ACT,), bounds[0]), torch.full((N_ACT,), bounds[1])
    reference, loss, actor_net = make_pair(utils_sac, loss_function, low, high)
    batch = make_batch(low, high)

    torch.manual_seed(7)  # both draw the next actions first, then the actor's
    ref = reference(batch.clone())
    (ref["loss_actor"] + ref["loss_qvalue"] + ref["loss_alpha"]).backward()
    ref_actor = grads(list(actor_net.parameters()))
    q_params = reference.qvalue_network_params["module"]  # leaves of shape [2, ...], one row per Q net
    ref_q = [{key: q_params.get(key).grad[k].clone() for key in q_params.keys(True, True)} for k in range(2)]
    ref_alpha = reference.log_alpha.grad.clone()
    actor_net.zero_grad()

    torch.manual_seed(7)
    out = loss(batch.clone())
    (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()

    for key in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
        torch.testing.assert_close(out[key], ref[key], rtol=1e-5, atol=1e-6, msg=key)
    for got, want in zip(grads(list(actor_net.parameters())), ref_actor, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6)
    for k in range(2):
        mine = TensorDict.from_module(loss.q_nets[k])
        assert set(mine.keys(True, True)) == set(ref_q[k])
        for key, want in ref_q[k].items():
            torch.testing.assert_close(mine.get(key).grad, want, rtol=1e-4, atol=1e-6, msg=str(key))
    torch.testing.assert_close(loss.log_alpha.grad, ref_alpha)
    assert all(p.grad is None for p in loss.target_q_nets.parameters())


def test_terminated_rows_do_not_bootstrap(utils_sac):
    low, high = -torch.ones(N_ACT), torch.ones(N_ACT)
    _, loss, _ = make_pair(utils_sac, "l2", low, high)
    batch = make_batch(low, high)
    batch["next", "terminated"][:] = True
    with torch.no_grad():
        loss.q_nets.apply(lambda m: isinstance(m, nn.Linear) and (m.weight.zero_(), m.bias.zero_()))
        out = loss(batch)
    # Q = 0 everywhere and y = r: the Q loss is twice the mean squared reward
    torch.testing.assert_close(out["loss_qvalue"], 2 * batch["next", "reward"].pow(2).mean())


def test_without_entropy_backup_the_targets_are_the_delayed_q_minimum(utils_sac):
    """``entropy_backup=False``: ``y = r + gamma (1 - terminated) min_k Q'_k(s', a')``, computed here by hand on the
    same draws; the actor's and the temperature's losses are those of SAC's targets."""
    low, high = -torch.ones(N_ACT), torch.ones(N_ACT)
    _, loss, _ = make_pair(utils_sac, "l2", low, high)
    batch = make_batch(low, high)
    torch.manual_seed(7)
    with_entropy = loss(batch.clone())
    loss.entropy_backup = False
    torch.manual_seed(7)
    out = loss(batch.clone())
    with torch.no_grad():
        torch.manual_seed(7)
        next_obs = batch["next", "observation"]
        next_action, _ = loss._sample(next_obs)
        next_q = torch.stack([q(torch.cat([next_action, next_obs], -1)) for q in loss.target_q_nets]).min(0)[0]
        not_terminated = 1.0 - batch["next", "terminated"].float()
        target = batch["next", "reward"] + 0.9 * not_terminated * next_q
        q = torch.stack([q(torch.cat([batch["action"], batch["observation"]], -1)) for q in loss.q_nets])
        want = (q - target).pow(2).sum(0).mean()
    torch.testing.assert_close(out["loss_qvalue"], want)
    assert not torch.allclose(out["loss_qvalue"], with_entropy["loss_qvalue"])
    for key in ("loss_actor", "loss_alpha", "entropy"):
        torch.testing.assert_close(out[key], with_entropy[key], msg=key)


def test_soft_update_is_polyak_averaging(utils_sac):
    low, high = -torch.ones(N_ACT), torch.ones(N_ACT)
    _, loss, _ = make_pair(utils_sac, "l2", low, high)
    before = [p.clone() for p in loss.target_q_nets.parameters()]
    loss.soft_update(tau=0.25)
    for new, old, param in zip(loss.target_q_nets.parameters(), before, loss.q_nets.parameters(), strict=True):
        torch.testing.assert_close(new, 0.75 * old + 0.25 * param)


def test_the_recipe_s_reward_scale_scales_the_q_targets(utils_sac):
    """``loss.reward_scale`` reaches the targets: terminal rows' targets are the scaled reward, exactly."""
    import utils_ppo
    from omegaconf import OmegaConf

    low, high = -torch.ones(N_ACT), torch.ones(N_ACT)
    _, loss, _ = make_pair(utils_sac, "l2", low, high)
    loss.reward_key = "train_reward"  # as sac_ant.py builds it
    batch = make_batch(low, high)
    batch["next", "terminated"][:] = True
    utils_ppo.training_reward(batch, batch["next", "reward"], OmegaConf.create({"loss": {"reward_scale": 0.01}}), None)
    with torch.no_grad():
        loss.q_nets.apply(lambda m: isinstance(m, nn.Linear) and (m.weight.zero_(), m.bias.zero_()))
        out = loss(batch)
    torch.testing.assert_close(out["loss_qvalue"], 2 * (0.01 * batch["next", "reward"]).pow(2).mean())


@pytest.mark.parametrize("layer_norm", [False, True])
def test_q_layer_norm_makes_each_hidden_layer_scale_invariant(utils_sac, layer_norm):
    """``model.q_layer_norm=true``: a positive factor on a hidden linear layer's weight and bias leaves each Q
    network's values unchanged (a LayerNorm follows the layer); without it the values change."""
    import utils_ppo
    from utils_common import load_config
    from variants import SAC_VARIANTS

    cfg = load_config(
        RECIPES / "config_sac_ant.yaml",
        ["env.name=SparseHopper", "model.hidden=[16,8]", f"model.q_layer_norm={str(layer_norm).lower()}"],
        SAC_VARIANTS,
    )
    env = utils_ppo.make_target_env(cfg, None, None, seed=0)
    _, _, q_nets = utils_sac.make_sac_models(cfg, env)
    torch.manual_seed(0)
    n_act, n_obs = env.full_action_spec_unbatched["action"].shape[-1], env.observation_spec["observation"].shape[-1]
    action, obs = torch.rand(7, n_act) * 2 - 1, torch.randn(7, n_obs)
    for net in q_nets:
        layers = [m for m in net if isinstance(m, nn.Linear)]
        assert len(layers) == 3 and sum(isinstance(m, nn.LayerNorm) for m in net) == (2 if layer_norm else 0)
        for layer in layers[:2]:  # the two hidden layers
            before = net(action, obs)
            with torch.no_grad():
                layer.weight.mul_(3.0), layer.bias.mul_(3.0)
            after = net(action, obs)
            if layer_norm:
                torch.testing.assert_close(after, before, rtol=1e-4, atol=1e-5)
            else:  # ReLU is positively homogeneous: the output's non-bias part scales by 3
                assert not torch.allclose(after, before, rtol=1e-3, atol=1e-5)
    env.close()


@pytest.mark.parametrize("rate", [-0.1, 1.5])
def test_actor_ema_outside_0_1_is_refused(utils_sac, rate):
    from omegaconf import OmegaConf

    with pytest.raises(ValueError, match=rf"eval.actor_ema={rate}: the averaging rate is a fraction in \[0, 1\]"):
        utils_sac.make_actor_average(OmegaConf.create({"eval": {"actor_ema": rate}}), nn.Linear(1, 1))
