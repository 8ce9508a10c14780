"""The recipes' configuration: config_shared.yaml under each recipe's YAML, command-line overrides, clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

RECIPES = Path(__file__).resolve().parent.parent / "recipes"


@pytest.fixture
def load(monkeypatch):
    monkeypatch.syspath_prepend(str(RECIPES))
    from utils_common import load_config

    def load(name: str, *overrides: str, variants=None):
        import yaml

        own = yaml.safe_load((RECIPES / f"config_{name}.yaml").read_text())
        return load_config(RECIPES / f"config_{name}.yaml", list(overrides), variants or [own["variant"], "other"])

    return load


def test_every_recipe_gets_the_shared_sections(load):
    import yaml

    shared = yaml.safe_load((RECIPES / "config_shared.yaml").read_text())
    for name in ("ppo_ant", "ppo_sign", "sac_ant"):
        cfg = load(name)
        assert dict(cfg.nrt) == shared["nrt"] and dict(cfg.logger) == shared["logger"], name
    chain = load("dqn_nchain")  # sets two nrt keys of its own, takes the rest
    assert (chain.nrt.source, chain.nrt.shaping) == ("NChain-5", "progress")
    assert chain.nrt.failure == shared["nrt"]["failure"] and chain.logger.dir == shared["logger"]["dir"]


def test_overrides_are_read_as_yaml_and_kept(load):
    cfg = load("ppo_ant", "nrt.failure=0.2", "model.hidden=[256,256]", "env.goal=null", "optim.lr=1", "logger.tag=x")
    assert cfg.nrt.failure == 0.2 and list(cfg.model.hidden) == [256, 256] and cfg.env.goal is None
    assert cfg.optim.lr == 1 and cfg.logger.tag == "x"
    assert load("ppo_ant", "optim.lr=3e-4").optim.lr == pytest.approx(3e-4)  # exponent notation is a number
    assert load("ppo_ant", "loss.target_kl=1E-2", "logger.tag=1e5x").loss.target_kl == pytest.approx(0.01)
    assert load("ppo_ant", "logger.tag=1e5x").logger.tag == "1e5x"
    cfg.env.name = "SparseHopper"  # attribute assignment sticks (struct mode allows existing keys)
    assert cfg.env.name == "SparseHopper"
    with pytest.raises(AttributeError, match="nme"):
        cfg.env.nme  # noqa: B018


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("env.nme=SparseAnt", r"override 'env.nme=SparseAnt': unknown key 'nme' \(known: \[.*'name'"),
        (
            "nev.name=SparseAnt",
            r"override 'nev.name=SparseAnt': unknown section 'nev' \(sections of the top level: \[.*'env'",
        ),
        ("seed=abc", r"override 'seed=abc': seed takes a whole number, got a string 'abc'"),
        ("optim.lr=fast", r"override 'optim.lr=fast': optim.lr takes a number, got a string 'fast'"),
        ("model.hidden=64", r"override 'model.hidden=64': model.hidden takes a list, got a whole number 64"),
        ("compile=1", r"override 'compile=1': compile takes true/false, got a whole number 1"),
        ("env.name", r"override 'env.name' is not key=value"),
        ("variant=nope", r"variant must be one of \('ppo-nrt-reward', 'other'\), got 'nope'"),
        ("eval.episodes=0", r"eval.episodes must be a whole number of at least 1, got 0"),
        ("eval.only=true", r"eval.only=true evaluates a saved policy: give its checkpoint as checkpoint.resume=PATH"),
    ],
)
def test_bad_overrides_fail_naming_them(load, override, message):
    with pytest.raises(SystemExit, match=message):
        load("ppo_ant", override)


def test_a_tasks_block_sets_its_env_s_values_and_the_command_line_still_wins(load):
    """config_ppo_ant.yaml's tasks.SparseAnt applies to SparseAnt only; an override beats it."""
    import yaml

    own = yaml.safe_load((RECIPES / "config_ppo_ant.yaml").read_text())
    task = own["tasks"]["SparseAnt"]["model"]["default_scale"]
    assert own["model"]["default_scale"] != task  # the block changes something
    assert load("ppo_ant").model.default_scale == task  # SparseAnt is the default env
    assert load("ppo_ant", "env.name=SparseHalfCheetah").model.default_scale == own["model"]["default_scale"]
    assert load("ppo_ant", "model.default_scale=0.7").model.default_scale == 0.7
    assert load("ppo_ant", "model.default_scale=0.7", "env.name=SparseAnt").model.default_scale == 0.7
    assert load("ppo_ant", "env.name=SparseHopper", "env.name=SparseAnt").model.default_scale == task
    block = own["tasks"]["SparseAnt"]
    task_values = (block["env"]["contact_forces"], block["loss"]["clip_epsilon"])
    file_values = (own["env"]["contact_forces"], own["loss"]["clip_epsilon"])
    assert task_values != file_values  # the block changes these too
    ant, cheetah = load("ppo_ant"), load("ppo_ant", "env.name=SparseHalfCheetah")
    assert (ant.env.contact_forces, ant.loss.clip_epsilon) == task_values
    assert (cheetah.env.contact_forces, cheetah.loss.clip_epsilon) == file_values
    assert load("ppo_ant", "loss.clip_epsilon=0.2").loss.clip_epsilon == 0.2


def test_the_hopper_block_sets_the_entropy_bonus_and_the_shared_failure_penalty(load):
    """tasks.SparseHopper sets a loss key and an nrt key of config_shared.yaml, for SparseHopper only."""
    hopper, cheetah = load("ppo_ant", "env.name=SparseHopper"), load("ppo_ant", "env.name=SparseHalfCheetah")
    assert (hopper.loss.entropy_coeff, hopper.nrt.failure) == (0.01, 0.3)
    assert (cheetah.loss.entropy_coeff, cheetah.nrt.failure) == (0.0, 0.1)
    assert load("ppo_ant").nrt.failure == 0.1  # SparseAnt keeps the shared penalty
    assert load("ppo_ant", "env.name=SparseHopper", "nrt.failure=0.1").nrt.failure == 0.1
    assert load("sac_ant", "env.name=SparseHopper").nrt.failure == 0.1  # the block is the PPO recipe's


@pytest.mark.parametrize(
    ("block", "message"),
    [
        (
            "model: {default_scal: 0.5}",
            r"config_x.yaml: tasks.SparseAnt.model.default_scal: unknown key 'default_scal'",
        ),
        ("modl: {default_scale: 0.5}", r"config_x.yaml: tasks.SparseAnt.modl.default_scale: unknown section 'modl'"),
        (
            "model: {hidden: 64}",
            r"config_x.yaml: tasks.SparseAnt.model.hidden: model.hidden takes a list, got a whole number 64",
        ),
    ],
)
def test_a_bad_tasks_entry_fails_naming_the_file_and_the_entry(monkeypatch, tmp_path, block, message):
    monkeypatch.syspath_prepend(str(RECIPES))
    from utils_common import load_config

    text = (RECIPES / "config_ppo_ant.yaml").read_text().split("\ntasks:")[0]
    path = tmp_path / "config_x.yaml"
    path.write_text(text + f"\ntasks:\n  SparseAnt: {{{block}}}\n")
    with pytest.raises(SystemExit, match=message):
        load_config(path, [], ["ppo-nrt-reward"])
    # other tasks unaffected
    assert load_config(path, ["env.name=SparseHopper"], ["ppo-nrt-reward"]).env.name == "SparseHopper"
