"""The PPO recipe's set-up and loop run in this process on tiny budgets (the subprocess tests are in test_recipes)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

RECIPES = Path(__file__).resolve().parent.parent / "recipes"


@pytest.fixture
def recipes(monkeypatch):
    monkeypatch.syspath_prepend(str(RECIPES))


def test_batched_evaluation_scores_each_copy_as_its_single_env(recipes):
    """N copies of seed s play the episodes the single envs of seeds s..s+N-1 play, one each."""
    from utils_common import load_config
    from utils_ppo import accepting_indices, evaluate, make_models, make_target_env
    from variants import PPO_VARIANTS as VARIANTS

    cfg = load_config(RECIPES / "config_ppo_ant.yaml", ["env.name=SparseHopper", "env.max_steps=60"], VARIANTS)
    stats = (torch.zeros(11), torch.ones(11))
    batched = make_target_env(cfg, None, stats, 7, num_envs=3)
    torch.manual_seed(0)
    actor, _ = make_models(cfg, batched)
    accepting = accepting_indices(cfg)
    together = evaluate(batched, actor, 3, accepting, max_steps=60)
    alone = [evaluate(make_target_env(cfg, None, stats, 7 + i), actor, 1, accepting, max_steps=60) for i in range(3)]
    for key, value in together.items():
        assert value == pytest.approx(sum(a[key] for a in alone) / 3, rel=1e-5), key
    # more episodes than copies: further rollouts, and only the episodes asked for are scored
    assert set(evaluate(batched, actor, 4, accepting, max_steps=60)) == set(together)


def test_observation_normalisation_keeps_unseen_entries_unscaled_and_clips(recipes):
    """An entry constant under random actions keeps scale 1; the networks' input stays within +-OBS_CLIP."""
    from utils_common import load_config
    from utils_ppo import OBS_CLIP, make_target_env, observation_stats
    from variants import PPO_VARIANTS as VARIANTS

    cfg = load_config(RECIPES / "config_ppo_ant.yaml", ["env.max_steps=100", "env.contact_forces=true"], VARIANTS)
    torch.manual_seed(1)
    loc, scale = observation_stats(cfg, 1, steps=100)
    # Ant's 78 contact-force entries (observed on request): some bodies never touch the ground in 100 random steps
    constant = scale == 1.0
    assert 0 < int(constant.sum()) < loc.numel() and bool((scale > 0).all())
    sample = make_target_env(cfg, None, (loc, scale), 1).rollout(100, break_when_any_done=False)
    raw = (sample["next", "observation"] * scale + loc)[..., constant]  # un-normalised where not clipped
    assert torch.equal(raw, raw.clamp(loc[constant] - OBS_CLIP, loc[constant] + OBS_CLIP))
    # a tiny scale standardises a real value far outside the clip: the env clips it
    tiny = (loc, torch.full_like(scale, 1e-4))
    clipped = make_target_env(cfg, None, tiny, 1).rollout(20, break_when_any_done=False)["next", "observation"]
    assert float(clipped.abs().max()) == OBS_CLIP


def test_running_norm_holds_the_statistics_of_every_sample_merged(recipes):
    """Merging batches one by one gives the mean and variance of all samples together (the initial
    statistics counted as their sample); an entry with a vanishing std keeps scale 1; the output is
    clipped; features past ``width`` (an RM one-hot) pass through untouched."""
    from utils_ppo import OBS_CLIP, RunningNorm

    gen = torch.Generator().manual_seed(0)
    samples = [torch.randn(n, 3, generator=gen, dtype=torch.float64) * 4 + 2 for n in (50, 7, 300, 1)]
    first = samples[0]
    norm = RunningNorm(first.mean(0), first.var(0, unbiased=False).sqrt(), count=len(first))
    for batch in samples[1:]:
        norm.update(batch.reshape(-1, 1, 3) if len(batch) > 1 else batch)  # any leading shape
    every = torch.cat(samples)
    assert float(norm.count) == len(every)
    torch.testing.assert_close(norm.mean, every.mean(0).float())
    torch.testing.assert_close(norm.var, every.var(0, unbiased=False).float())
    x = torch.cat([every[:5].float(), torch.eye(5)[:, :2]], -1)  # two one-hot features after the three
    out = norm(x)
    torch.testing.assert_close(out[:, :3], (x[:, :3] - norm.mean) / norm.var.sqrt())
    assert torch.equal(out[:, 3:], x[:, 3:])
    # a constant entry (std 0) is divided by 1, and a far value is clipped
    flat = RunningNorm(torch.tensor([5.0, 0.0]), torch.tensor([0.0, 1e-3]), count=10)
    assert torch.equal(flat(torch.tensor([[6.0, 1.0]])), torch.tensor([[1.0, OBS_CLIP]]))


def test_running_obs_norm_reaches_the_worker_processes_with_the_weights(recipes):
    """Under ``model.obs_norm=running`` the env's observation is raw, both networks share one RunningNorm,
    and after ``update`` the collector's worker processes act on the new statistics (the stored actor
    outputs equal the learner's actor on the stored observations)."""
    import functools

    from torchrl.envs import ClipTransform, ObservationNorm
    from utils_common import copies_per_worker, load_config, make_collector
    from utils_ppo import make_models, make_target_env, observation_norms, running_norm
    from variants import PPO_VARIANTS as VARIANTS

    overrides = ["env.name=SparseHalfCheetah", "env.max_steps=50", "env.num_envs=4", "collector.num_workers=2"]
    cfg = load_config(RECIPES / "config_ppo_ant.yaml", [*overrides, "model.obs_norm=running"], VARIANTS)
    stats, norm = observation_norms(cfg, 0, steps=100)
    assert stats is None and float(norm.count) == 100
    make = functools.partial(make_target_env, cfg, None, stats, cfg.seed, num_envs=copies_per_worker(cfg))
    env = make()
    assert not any(isinstance(step, (ObservationNorm, ClipTransform)) for step in env.transform)  # raw observation
    torch.manual_seed(0)
    actor, critic = make_models(cfg, env, norm)
    assert running_norm(actor) is norm and running_norm(critic) is norm
    collector = make_collector(cfg, make, env, actor, frames_per_batch=64, total_frames=128)
    try:
        batches = iter(collector)
        data = next(batches)
        before = norm.mean.clone()
        norm.update(data["observation"])
        assert not torch.equal(norm.mean, before)
        collector.update_policy_weights_()
        data = next(batches)
    finally:
        collector.shutdown()
    with torch.no_grad():
        mine = actor.module[0](data.select("observation").clone())["loc"]
        torch.testing.assert_close(data["loc"], mine)
        norm.mean.copy_(before)  # the statistics before the update give other outputs
        assert not torch.allclose(data["loc"], actor.module[0](data.select("observation").clone())["loc"])
    fixed = load_config(RECIPES / "config_ppo_ant.yaml", overrides, VARIANTS)
    fixed_stats, no_norm = observation_norms(fixed, 0, 100)
    assert fixed_stats is not None and no_norm is None
    assert running_norm(make_models(fixed, make_target_env(fixed, None, fixed_stats, 0))[0]) is None
    with pytest.raises(SystemExit, match=r"model.obs_norm must be one of fixed, running, got 'vec'"):
        observation_norms(load_config(RECIPES / "config_ppo_ant.yaml", ["model.obs_norm=vec"], VARIANTS), 0)


def test_ppo_ant_main_in_process(recipes, tmp_path):
    import ppo_ant

    args = [
        "collector.total_frames=1024", "collector.frames_per_batch=512", "loss.ppo_epochs=2",
        "loss.mini_batch_size=128", "env.num_envs=4", "env.max_steps=50", "eval.first=512", "eval.interval=512",
        "eval.episodes=2", "logger.backend=csv", f"logger.dir={tmp_path}", "compile=false",
        "variant=ppo-nrt-rm-reward", "collector.num_workers=1",
    ]  # fmt: skip
    final = ppo_ant.main(args)
    assert set(final) >= {"eval/success_rate", "eval/return", "eval/final_rm_state"}
    run = tmp_path / "SparseAnt-ppo-nrt-rm-reward-s0"
    rows = [json.loads(line) for line in (run / "results.jsonl").read_text().splitlines()]
    assert [r["frames"] for r in rows] == [512, 1024]
    assert rows[-1]["eval_return"] == pytest.approx(final["eval/return"])
    checkpoint = torch.load(run / "checkpoint.pt", weights_only=False)
    assert checkpoint["frames"] == 1024
    # the learning rate fell linearly over the 2 batches x 2 epochs x 4 mini-batches
    lr = [
        float(line.split(",")[1]) for line in (run / run.name / "scalars" / "train" / "lr.csv").read_text().splitlines()
    ]
    assert lr == pytest.approx([3e-4 * 0.5, 0.0])


def test_ppo_ant_main_with_running_obs_norm_counts_every_frame_and_checkpoints_it(recipes, tmp_path):
    """``model.obs_norm=running`` through the whole recipe (RM one-hot passed through): the statistics
    merge each collected batch once, after its passes, and are saved with the networks."""
    import ppo_ant

    args = [
        "collector.total_frames=1024", "collector.frames_per_batch=512", "loss.ppo_epochs=1",
        "loss.mini_batch_size=256", "env.num_envs=4", "env.max_steps=50", "eval.first=1024", "eval.interval=1024",
        "eval.episodes=2", "logger.backend=csv", f"logger.dir={tmp_path}", "compile=false",
        "variant=ppo-nrt-rm-reward", "collector.num_workers=1", "model.obs_norm=running",
    ]  # fmt: skip
    ppo_ant.main(args)
    checkpoint = torch.load(tmp_path / "SparseAnt-ppo-nrt-rm-reward-s0" / "checkpoint.pt", weights_only=False)
    counts = {k: float(v) for k, v in checkpoint["loss"].items() if k.endswith(".count")}
    assert counts and set(counts.values()) == {1000 + 1024}, counts  # 1,000 random-action steps, then 2 batches of 512
    means = [v for k, v in checkpoint["loss"].items() if k.endswith(".mean")]
    assert all(m.shape == (27,) for m in means)  # the 27 entries SparseAnt observes, not the RM one-hot


def test_return_norm_divides_by_the_std_of_every_return_so_far_carried_across_batches(recipes):
    """Two batches of a random reward/done stream on 3 copies: the second batch comes out as its rewards
    over the population std of all returns of both batches, each copy's return run step by step over
    the stream and set to 0 after a done."""
    from utils_ppo import ReturnNorm

    gen = torch.Generator().manual_seed(3)
    gamma, envs, steps = 0.9, 3, 7
    rewards = torch.randn(2, envs, steps, 1, generator=gen) * 5
    dones = torch.rand(2, envs, steps, 1, generator=gen) < 0.2
    norm = ReturnNorm(envs, gamma)
    norm(rewards[0], dones[0])
    out = norm(rewards[1], dones[1])

    returns, last = [], []
    for e in range(envs):
        g = 0.0
        for r, d in zip(torch.cat([rewards[0, e], rewards[1, e]]).flatten().tolist(),
                        torch.cat([dones[0, e], dones[1, e]]).flatten().tolist(), strict=True):  # fmt: skip
            g = gamma * g + r
            returns.append(g)
            g = 0.0 if d else g
        last.append(g)
    std = torch.tensor(returns, dtype=torch.float64).std(unbiased=False)
    assert torch.allclose(out.double(), rewards[1].double() / std, rtol=1e-5)
    assert norm.returns.tolist() == pytest.approx(last, rel=1e-5)
    assert float(norm.stats.count) == 2 * envs * steps
    assert norm.scale() == pytest.approx(float(1 / std), rel=1e-5)


def test_return_norm_and_its_key_reject_what_they_cannot_use(recipes):
    from utils_common import load_config
    from utils_ppo import ReturnNorm, make_reward_norm
    from variants import PPO_VARIANTS

    message = (
        r"ReturnNorm holds returns for 4 env copies, "
        r"got a reward batch of shape \(8, 5, 1\) \(8 rows of 5 steps\)"
    )
    with pytest.raises(ValueError, match=message):
        ReturnNorm(4, 0.99)(torch.zeros(8, 5, 1), torch.zeros(8, 5, 1, dtype=torch.bool))
    with pytest.raises(SystemExit, match=r"loss.reward_norm takes true/false, got a string 'yes please'"):
        load_config(RECIPES / "config_ppo_ant.yaml", ["loss.reward_norm=yes please"], PPO_VARIANTS)
    assert make_reward_norm(load_config(RECIPES / "config_ppo_ant.yaml", [], PPO_VARIANTS)) is None


def test_ppo_ant_main_with_reward_norm_merges_every_return_and_checkpoints_them(recipes, tmp_path):
    """``loss.reward_norm=true`` through the recipe: every collected frame's return is merged once,
    the per-copy returns and the statistics are saved, and the factor is logged each batch."""
    import ppo_ant

    args = [
        "collector.total_frames=1024", "collector.frames_per_batch=512", "loss.ppo_epochs=1",
        "loss.mini_batch_size=256", "env.num_envs=4", "env.max_steps=50", "eval.first=1024", "eval.interval=1024",
        "eval.episodes=2", "logger.backend=csv", f"logger.dir={tmp_path}", "compile=false",
        "collector.num_workers=1", "loss.reward_norm=true",
    ]  # fmt: skip
    ppo_ant.main(args)
    run = tmp_path / "SparseAnt-ppo-nrt-reward-s0"
    saved = torch.load(run / "checkpoint.pt", weights_only=False)["reward_norm"]
    assert float(saved["stats.count"]) == 1024 and saved["returns"].shape == (4,)
    scales = (run / run.name / "scalars" / "train" / "reward_norm_scale.csv").read_text().splitlines()
    factors = [float(line.split(",")[1]) for line in scales]
    assert len(factors) == 2 and factors[-1] == pytest.approx(float(1 / saved["stats.var"].sqrt()))


def test_target_kl_stops_the_passes_and_keeps_the_learning_rate_schedule(recipes, tmp_path):
    """A KL target above the first mini-batch's KL (taken at the old policy: 0 up to rounding, ~1e-7) and far below
    the KL after one step at a large learning rate: each batch stops after its second mini-batch, the optimiser
    takes 2 steps a batch instead of 8, the rate still falls to 0 over the frames."""
    import ppo_ant

    args = [
        "collector.total_frames=1024", "collector.frames_per_batch=512", "loss.ppo_epochs=2",
        "loss.mini_batch_size=128", "env.num_envs=4", "env.max_steps=50", "eval.first=1024", "eval.interval=1024",
        "eval.episodes=1", "logger.backend=csv", f"logger.dir={tmp_path}", "compile=false", "collector.num_workers=1",
        "optim.lr=0.05", "loss.target_kl=1e-5",
    ]  # fmt: skip
    ppo_ant.main(args)
    run = tmp_path / "SparseAnt-ppo-nrt-reward-s0"
    scalars = run / run.name / "scalars" / "train"

    def column(name: str) -> list[float]:
        return [float(line.split(",")[1]) for line in (scalars / f"{name}.csv").read_text().splitlines()]

    assert column("epochs") == [1.0, 1.0]
    assert all(kl > 1.5e-5 for kl in column("kl_approx"))
    assert column("lr") == pytest.approx([0.05 * 0.5, 0.0])
    optim_state = torch.load(run / "checkpoint.pt", weights_only=False)["optim"]["state"]
    assert {float(s["step"]) for s in optim_state.values()} == {4.0}  # 2 batches x 2 mini-batches
    with pytest.raises(SystemExit, match=r"loss.target_kl must be a positive number or null, got 0"):
        ppo_ant.main([*args[:-1], "loss.target_kl=0"])
    with pytest.raises(SystemExit, match=r"loss.ppo_epochs must be a positive integer, got 0"):
        ppo_ant.main([*args[:-1], "loss.ppo_epochs=0"])
    frames = next(arg for arg in args if arg.startswith("collector.frames_per_batch=")).split("=")[1]
    message = rf"loss.mini_batch_size must be an integer from 1 to collector.frames_per_batch \({frames}\), got 4096"
    with pytest.raises(SystemExit, match=message):
        ppo_ant.main([*args[:-1], "loss.mini_batch_size=4096"])


def test_compile_falls_back_without_a_compiler(recipes, monkeypatch, capsys):
    from utils_common import compile_enabled, load_config
    from variants import PPO_VARIANTS as VARIANTS

    cfg = load_config(RECIPES / "config_ppo_ant.yaml", [], VARIANTS)
    assert cfg.compile is True
    monkeypatch.setenv("PATH", "")
    monkeypatch.delenv("CXX", raising=False)
    assert compile_enabled(cfg) is False
    assert "torch.compile needs a C++ compiler on PATH" in capsys.readouterr().out
    assert compile_enabled(load_config(RECIPES / "config_ppo_ant.yaml", ["compile=false"], VARIANTS)) is False


def test_worker_processes_split_the_copies_and_replay_distinct_resets(recipes):
    """collector.num_workers=2 with 4 copies in all: 2 per worker, and no two copies start from the same state."""
    import functools

    from utils_common import copies_per_worker, load_config, make_collector
    from utils_ppo import make_models, make_target_env
    from variants import PPO_VARIANTS as VARIANTS

    overrides = ["env.name=SparseHalfCheetah", "env.max_steps=50", "env.num_envs=4", "collector.num_workers=2"]
    cfg = load_config(RECIPES / "config_ppo_ant.yaml", overrides, VARIANTS)
    stats = (torch.zeros(17), torch.ones(17))
    make = functools.partial(make_target_env, cfg, None, stats, cfg.seed, num_envs=copies_per_worker(cfg))
    env = make()
    assert env.batch_size == (2,)
    actor, _ = make_models(cfg, env)
    collector = make_collector(cfg, make, env, actor, frames_per_batch=64, total_frames=64)
    try:
        data = next(iter(collector))
    finally:
        collector.shutdown()
    assert data.shape[:2] == (2, 2) and data.numel() == 64  # [workers, copies per worker, steps]
    first = data["observation"][..., 0, :].reshape(4, -1)  # each copy's first observation
    assert len({tuple(row.tolist()) for row in first}) == 4
    with pytest.raises(SystemExit, match=r"env.num_envs=3 copies do not split over collector.num_workers=2 workers"):
        copies_per_worker(
            load_config(RECIPES / "config_ppo_ant.yaml", ["env.num_envs=3", "collector.num_workers=2"], VARIANTS)
        )


def test_evaluation_scores_a_machine_without_accepting_states_by_its_loops(recipes):
    """CheetahLoop has no accepting state: an episode succeeds when it completes a loop."""
    from tensordict.nn import TensorDictModule
    from utils_ppo import evaluate

    from torchrl_nrt.envs import make_stacked_env
    from torchrl_nrt.envs.cheetah_loop import loops

    def play(episode_steps: int):
        env = make_stacked_env("CheetahLoop", None, max_steps=episode_steps, lower=-0.6, upper=-0.03, seed=0)
        policy = TensorDictModule(lambda obs: torch.rand(*obs.shape[:-1], 6) * 2 - 1, ["observation"], ["action"])
        return env, policy

    for steps in (400, 5):  # a random cheetah drifts back past -0.6 within 400 steps, not within 5
        env, policy = play(steps)
        torch.manual_seed(0)
        data = env.rollout(steps, policy)
        expected = float(loops(data["rm_state"], data["next", "rm_state"]).sum() > 0)
        env, policy = play(steps)
        torch.manual_seed(0)
        scored = evaluate(env, policy, 1, [], max_steps=steps)
        assert scored["eval/success_rate"] == expected == (1.0 if steps == 400 else 0.0)


def test_a_resumed_run_drops_the_results_rows_after_its_checkpoint(recipes, tmp_path, capsys):
    """Rows past the checkpoint's frames belong to the interrupted continuation: dropped, and said so."""
    from utils_common import results_file

    path = tmp_path / "results.jsonl"
    path.write_text("".join(json.dumps({"frames": f, "eval_success_rate": 0.1}) + "\n" for f in (100, 200, 300, 400)))
    assert results_file(tmp_path, resumed_at=200) == path
    assert [json.loads(line)["frames"] for line in path.read_text().splitlines()] == [100, 200]
    assert "results.jsonl: 2 rows after the checkpoint's 200 frames dropped" in capsys.readouterr().out
    results_file(tmp_path, resumed_at=200)  # nothing later: the file stays, nothing said
    assert len(path.read_text().splitlines()) == 2 and capsys.readouterr().out == ""
    results_file(tmp_path, resumed_at=None)  # a fresh run
    assert not path.exists()


def test_recipe_loss_steps_as_torchrl_functional_loss_and_loads_its_checkpoint(recipes, tmp_path):
    """``make_ppo_loss`` (``functional=False``) gives TorchRL's default loss's updates to the bit; a checkpoint of
    the functional loss (``*_network_params.*`` keys) restores into it, and a wrong key still fails."""
    import copy

    from utils_common import load_checkpoint, load_config, save_checkpoint
    from utils_ppo import make_models, make_ppo_loss, make_target_env, make_update, ppo_epochs
    from variants import PPO_VARIANTS as VARIANTS

    overrides = [
        "env.name=SparseHopper", "collector.frames_per_batch=64", "loss.mini_batch_size=16", "loss.ppo_epochs=2"
    ]
    cfg = load_config(RECIPES / "config_ppo_ant.yaml", overrides, VARIANTS)
    env = make_target_env(cfg, None, (torch.zeros(11), torch.ones(11)), 3, num_envs=2)
    torch.manual_seed(0)
    actor, critic = make_models(cfg, env)
    with torch.no_grad():
        data = env.rollout(32, actor, break_when_any_done=False)
    data["next", "train_reward"] = data["next", "reward"]
    params = {}
    for functional in (False, True):
        a, c = copy.deepcopy(actor), copy.deepcopy(critic)
        loss, advantage = make_ppo_loss(cfg, a, c, functional=functional)  # True: TorchRL's default
        assert loss.functional is functional
        optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
        torch.manual_seed(5)
        ppo_epochs(cfg, data.clone(), advantage, loss, make_update(loss, optim, 0.5), optim, 0, 100)
        params[functional] = torch.cat([p.detach().flatten() for p in loss.parameters()])
        if functional:
            assert any(key.startswith("actor_network_params.") for key in loss.state_dict())
            save_checkpoint(tmp_path, {"loss": loss, "optim": optim}, 64)
    before = torch.cat([p.detach().flatten() for module in (actor, critic) for p in module.parameters()])
    assert not torch.equal(params[True], before)  # the passes moved the parameters
    assert torch.equal(params[False], params[True])
    fresh, _ = make_ppo_loss(cfg, *make_models(cfg, env))
    fresh_optim = torch.optim.Adam(fresh.parameters(), lr=1e-3)
    assert load_checkpoint(tmp_path / "checkpoint.pt", {"loss": fresh, "optim": fresh_optim}) == (64, False)
    assert torch.equal(torch.cat([p.detach().flatten() for p in fresh.parameters()]), params[True])
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    state["loss"]["actor_network_params.module.0.nonsense"] = state["loss"].pop(
        "actor_network_params.module.0.module.0.0.bias"
    )
    torch.save(state, tmp_path / "broken.pt")
    with pytest.raises(RuntimeError, match="nonsense"):
        load_checkpoint(tmp_path / "broken.pt", {"loss": fresh})


def test_resuming_a_checkpoint_at_its_budget_says_so_instead_of_training_on(recipes, tmp_path):
    """A checkpoint already at ``collector.total_frames`` stops the run with a message naming both; ``eval.only`` still
    loads it, and one below the budget resumes."""
    from utils_common import load_config, resume, save_checkpoint
    from variants import PPO_VARIANTS as VARIANTS

    module = torch.nn.Linear(2, 1)
    path = save_checkpoint(tmp_path, {"loss": module}, 4096)
    base = [f"checkpoint.resume={path}", "env.name=SparseHopper"]
    cfg = load_config(RECIPES / "config_ppo_ant.yaml", [*base, "collector.total_frames=4096"], VARIANTS)
    with pytest.raises(SystemExit, match=r"is at 4096 frames, collector.total_frames=4096: nothing left to train"):
        resume(cfg, {"loss": module})
    cfg = load_config(
        RECIPES / "config_ppo_ant.yaml", [*base, "collector.total_frames=4096", "eval.only=true"], VARIANTS
    )
    assert resume(cfg, {"loss": module}) == 4096
    cfg = load_config(RECIPES / "config_ppo_ant.yaml", [*base, "collector.total_frames=8192"], VARIANTS)
    assert resume(cfg, {"loss": module}) == 4096


def test_evaluation_counts_the_episodes_the_env_ended_without_success(recipes):
    """``eval/termination_rate``: Hopper driven at full torque falls (the env terminates) in every
    episode; HalfCheetah has no unhealthy state, so its failures all run to the time limit."""
    from tensordict.nn import TensorDictModule
    from utils_common import load_config
    from utils_ppo import accepting_indices, evaluate, make_target_env
    from variants import PPO_VARIANTS as VARIANTS

    for name, n_obs, n_act, fell in (("SparseHopper", 11, 3, 1.0), ("SparseHalfCheetah", 17, 6, 0.0)):
        cfg = load_config(RECIPES / "config_ppo_ant.yaml", [f"env.name={name}", "env.max_steps=300"], VARIANTS)
        env = make_target_env(cfg, None, (torch.zeros(n_obs), torch.ones(n_obs)), 2, num_envs=3)
        full_torque = TensorDictModule(
            lambda obs, n_act=n_act: torch.ones(*obs.shape[:-1], n_act), ["observation"], ["action"]
        )
        scored = evaluate(env, full_torque, 3, accepting_indices(cfg), max_steps=300)
        assert scored["eval/success_rate"] == 0.0, name
        assert scored["eval/termination_rate"] == fell, name
        data = env.rollout(300, full_torque, break_when_any_done=False)  # read directly: every copy ends, or none
        assert bool(data["next", "terminated"].any(-2).all()) == (fell == 1.0), name
        fresh = make_target_env(cfg, None, (torch.zeros(n_obs), torch.ones(n_obs)), 2, num_envs=3)
        data = fresh.rollout(300, full_torque, break_when_any_done=False)  # the same seed: evaluate's first rollout
        done = data["next", "done"].squeeze(-1)  # [3 copies, 300 steps]
        lengths = torch.where(done.any(-1), done.int().argmax(-1) + 1, 300).float()
        assert scored["eval/steps"] == pytest.approx(float(lengths.mean())), name
        assert (scored["eval/steps"] < 300) == (fell == 1.0), name


def test_contact_forces_false_reaches_the_statistics_and_the_networks(recipes):
    """env.contact_forces=false: the fixed statistics, the env and the first layer have Ant's 27 entries."""
    from utils_common import load_config
    from utils_ppo import make_models, make_target_env, observation_stats
    from variants import PPO_VARIANTS as VARIANTS

    cfg = load_config(RECIPES / "config_ppo_ant.yaml", ["env.max_steps=50", "env.contact_forces=false"], VARIANTS)
    loc, scale = observation_stats(cfg, 1, steps=50)
    assert loc.shape == scale.shape == (27,)
    env = make_target_env(cfg, None, (loc, scale), 1, num_envs=2)
    actor, critic = make_models(cfg, env)
    with torch.no_grad():
        data = env.rollout(5, actor)
    assert data["observation"].shape == (2, 5, 27)
    with torch.no_grad():
        assert critic(data)["state_value"].shape == (2, 5, 1)
    env.close()
    with pytest.raises(SystemExit, match=r"env.contact_forces takes true/false, got a string 'maybe'"):
        load_config(RECIPES / "config_ppo_ant.yaml", ["env.contact_forces=maybe"], VARIANTS)


def test_state_independent_scale_starts_at_the_default_and_ignores_the_state(recipes):
    """model.scale=independent: one learned scale per action entry, model.default_scale at start, for every state."""
    from utils_common import load_config
    from utils_ppo import make_models, make_ppo_loss, make_target_env
    from variants import PPO_VARIANTS as VARIANTS

    cfg = load_config(
        RECIPES / "config_ppo_ant.yaml",
        ["env.name=SparseHopper", "env.max_steps=40", "model.scale=independent"],
        VARIANTS,
    )
    env = make_target_env(cfg, None, (torch.zeros(11), torch.ones(11)), 0, num_envs=3)
    torch.manual_seed(0)
    actor, critic = make_models(cfg, env)
    with torch.no_grad():
        data = env.rollout(8, actor, break_when_any_done=False)
    assert data["scale"].shape == (3, 8, 3)
    torch.testing.assert_close(data["scale"], torch.full((3, 8, 3), cfg.model.default_scale))
    assert not torch.allclose(data["loc"][:, :1], data["loc"][:, -1:])  # the mean does depend on the state
    loss_module, advantage = make_ppo_loss(cfg, actor, critic)
    data["next", "train_reward"] = data["next", "reward"]
    with torch.no_grad():
        advantage(data)
    losses = loss_module(data.reshape(-1))
    (losses["loss_objective"] + losses["loss_critic"]).backward()
    params = dict(actor.named_parameters())
    (name,) = [k for k in params if k.endswith("state_independent_scale")]
    assert params[name].shape == (3,) and bool(params[name].grad.abs().gt(0).all())
    env.close()
    with pytest.raises(SystemExit, match=r"model.scale must be one of state, independent, got 'global'"):
        make_models(load_config(RECIPES / "config_ppo_ant.yaml", ["model.scale=global"], VARIANTS), env)
