"""RobustVLAConfig: bad values at parse time, the flags, and the two checkpoint sidecars."""

import copy
import json
import pickle
import sys
from pathlib import Path

import draccus
import pytest
import torch
from lerobot.configs import parser
from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.train import TrainPipelineConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.factory import get_policy_class, make_policy_config

import lerobot_care  # noqa: F401  (installs the registry and the RobustVLA hook)
from lerobot_care.care.config import CareConfig, ConfigError, config_error_message
from lerobot_care.checkpoints import METAWORLD_ACTION, METAWORLD_FEATURES, TINY_ACT, save_checkpoint
from lerobot_care.robustvla import DEFAULT_ARMS, PROTOCOL_UPDATES, RobustVLAConfig
from lerobot_care.robustvla.sidecar import ROBUSTVLA_CONFIG_NAME, ROBUSTVLA_STATE_NAME, read_sidecar


@pytest.mark.parametrize(
    "kwargs, field, value",
    [
        (dict(epsilon=0.0), "robustvla.epsilon", "0.0"),
        (dict(epsilon=1.5), "robustvla.epsilon", "1.5"),
        (dict(epsilon=float("nan")), "robustvla.epsilon", "nan"),
        (dict(step_size=-0.01), "robustvla.step_size", "-0.01"),
        (dict(steps=0), "robustvla.steps", "0"),
        (dict(steps=2.5), "robustvla.steps", "2.5"),
        (dict(arms=[]), "robustvla.arms", r"\[\]"),
        (dict(arms=["blur", "fog"]), "robustvla.arms", "'fog'"),
        (dict(arms=["blur", "blur"]), "robustvla.arms", r"\['blur', 'blur'\]"),
        (dict(ucb_alpha=-1.0), "robustvla.ucb_alpha", "-1.0"),
        (dict(ucb_window=0), "robustvla.ucb_window", "0"),
        (dict(ema_beta=0.0), "robustvla.ema_beta", "0.0"),
        (dict(ema_beta=1.2), "robustvla.ema_beta", "1.2"),
        (dict(reward_eps=0.0), "robustvla.reward_eps", "0.0"),
        (dict(enabled="yes"), "robustvla.enabled", "'yes'"),
    ],
)
def test_bad_values_name_field_and_value(kwargs, field, value):
    with pytest.raises(ConfigError, match=rf"{field}.*{value}"):
        RobustVLAConfig(**kwargs)


def test_defaults_are_the_papers_protocol():
    assert RobustVLAConfig().to_dict() == dict(
        enabled=False, epsilon=8 / 255, step_size=2 / 255, steps=3, arms=list(DEFAULT_ARMS),
        ucb_alpha=1.0, ucb_window=100, ema_beta=0.9, reward_eps=1e-6,
    )


def _train_args(*flags):
    return ["--policy.type=act", "--dataset.repo_id=local/x", *flags]


def test_lerobot_train_flags_parse_and_bad_ones_are_rejected_at_parse_time():
    cfg = draccus.parse(
        TrainPipelineConfig,
        args=_train_args("--policy.robustvla.enabled=true", '--policy.robustvla.arms=["blur","none"]', "--peft.r=32"),
    )
    assert type(cfg.policy).__name__ == "CareACTConfig" and cfg.peft.r == 32
    assert cfg.policy.robustvla == RobustVLAConfig(enabled=True, arms=["blur", "none"])
    with pytest.raises(Exception) as err:
        draccus.parse(TrainPipelineConfig, args=_train_args("--policy.robustvla.steps=0"))
    assert config_error_message(err.value) == "robustvla.steps (PGD steps) must be an integer >= 1, got 0"
    with pytest.raises(Exception) as err:
        draccus.parse(TrainPipelineConfig, args=_train_args("--policy.robustvla.epsilon=2"))
    assert "robustvla.epsilon" in config_error_message(err.value) and "got 2" in config_error_message(err.value)


def _save(cfg, d):
    cfg.save_pretrained(d)
    return d


def test_the_block_lives_in_its_sidecar_and_config_json_stays_vanilla(tmp_path):
    on = _save(make_policy_config("act", robustvla=RobustVLAConfig(enabled=True, steps=2)), tmp_path / "on")
    vanilla = _save(ACTConfig(), tmp_path / "vanilla")
    assert json.loads((on / "config.json").read_text()) == json.loads((vanilla / "config.json").read_text())
    assert json.loads((on / ROBUSTVLA_CONFIG_NAME).read_text()) == RobustVLAConfig(enabled=True, steps=2).to_dict()
    off = _save(make_policy_config("act"), on)  # saving with RobustVLA off removes the stale sidecars
    assert not (off / ROBUSTVLA_CONFIG_NAME).exists() and not (off / ROBUSTVLA_STATE_NAME).exists()


def test_from_pretrained_restores_the_block_and_user_flags_win(tmp_path):
    block = RobustVLAConfig(enabled=True, arms=["shift", "none"])
    d = _save(make_policy_config("act", care=CareConfig(tau=1.0), robustvla=block), tmp_path / "ckpt")
    loaded = PreTrainedConfig.from_pretrained(d)
    assert loaded.robustvla == RobustVLAConfig(enabled=True, arms=["shift", "none"]) and loaded.care.tau == 1.0
    over = PreTrainedConfig.from_pretrained(d, cli_overrides=["--robustvla.steps=1", "--care.tau=2.0"])
    assert over.robustvla == RobustVLAConfig(enabled=True, steps=1, arms=["shift", "none"]) and over.care.tau == 2.0
    arms = PreTrainedConfig.from_pretrained(d, cli_overrides=['--robustvla.arms=["blur","none"]'])
    assert arms.robustvla.arms == ["blur", "none"]
    valid = r"--policy.robustvla.stpes.*--policy.robustvla.enabled, --policy.robustvla.epsilon"
    with pytest.raises(ConfigError, match=valid):
        PreTrainedConfig.from_pretrained(d, cli_overrides=["--robustvla.stpes=1"])
    with pytest.raises(Exception) as err:
        PreTrainedConfig.from_pretrained(d, cli_overrides=["--robustvla.ucb_window=0"])
    assert config_error_message(err.value) == "robustvla.ucb_window must be an integer >= 1, got 0"


def test_the_bandit_state_is_saved_with_the_policy_and_restored_from_its_checkpoint(tmp_path):
    cfg = make_policy_config("act", device="cpu", robustvla=RobustVLAConfig(enabled=True), **TINY_ACT)
    cfg.input_features, cfg.output_features = dict(METAWORLD_FEATURES), dict(METAWORLD_ACTION)
    policy = get_policy_class("act")(cfg)
    bandit = policy.robustvla_objective.bandit
    for loss in (3.0, 2.0, 2.5):
        bandit.update(bandit.select(), loss)
    # the config carries the objective for saving; it stays plain data (copyable, picklable)
    assert pickle.loads(pickle.dumps(policy.config)).robustvla == cfg.robustvla
    assert copy.deepcopy(policy.config)._robustvla_objective.bandit.state_dict() == bandit.state_dict()
    policy.save_pretrained(tmp_path / "ckpt")
    assert read_sidecar(tmp_path / "ckpt", ROBUSTVLA_STATE_NAME)["bandit"]["total_pulls"] == [1, 1, 1, 0, 0, 0, 0, 0]

    loaded_cfg = PreTrainedConfig.from_pretrained(tmp_path / "ckpt")
    loaded_cfg.pretrained_path = tmp_path / "ckpt"  # what lerobot-train --resume sets
    restored = get_policy_class("act").from_pretrained(tmp_path / "ckpt", config=loaded_cfg)
    assert restored.robustvla_objective.bandit.state_dict() == bandit.state_dict()
    for a, b in zip(restored.state_dict().values(), policy.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    fresh = get_policy_class("act")(cfg)
    assert fresh.robustvla_objective.bandit.updates == 0  # no checkpoint, no state


def test_robustvla_needs_a_camera():
    cfg = make_policy_config("act", device="cpu", robustvla=RobustVLAConfig(enabled=True), **TINY_ACT)
    cfg.input_features = {"observation.state": METAWORLD_FEATURES["observation.state"]}
    cfg.input_features["observation.environment_state"] = PolicyFeature(FeatureType.ENV, (4,))
    cfg.output_features = dict(METAWORLD_ACTION)
    with pytest.raises(ConfigError, match="robustvla.enabled=True needs at least one camera"):
        get_policy_class("act")(cfg)


def test_sidecar_is_read_through_the_hub_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    repo, rev = "someone/robustvla-ckpt", "0" * 40
    snap = tmp_path / "models--someone--robustvla-ckpt" / "snapshots" / rev
    _save(make_policy_config("act", robustvla=RobustVLAConfig(enabled=True, steps=1)), snap)
    (tmp_path / "models--someone--robustvla-ckpt" / "refs").mkdir()
    (tmp_path / "models--someone--robustvla-ckpt" / "refs" / "main").write_text(rev)
    assert read_sidecar(repo, ROBUSTVLA_CONFIG_NAME, cache_dir=str(tmp_path))["steps"] == 1
    assert read_sidecar("someone/absent", ROBUSTVLA_CONFIG_NAME, cache_dir=str(tmp_path)) is None
    assert PreTrainedConfig.from_pretrained(repo, cache_dir=str(tmp_path)).robustvla.steps == 1


PRESETS = Path(lerobot_care.robustvla.__file__).parent / "presets"


@pytest.mark.parametrize("preset, peft_rank", [("robustvla_lora32.yaml", 32), ("robustvla_full.yaml", None)])
def test_protocol_presets_parse_through_the_stock_train_parser(preset, peft_rank, tmp_path, monkeypatch):
    ckpt = save_checkpoint(tmp_path / "base", "act", METAWORLD_FEATURES, METAWORLD_ACTION, **TINY_ACT)
    seen = {}

    @parser.wrap()
    def main(cfg: TrainPipelineConfig):
        seen["cfg"] = cfg

    argv = [f"--config_path={PRESETS / preset}", f"--policy.path={ckpt}", "--dataset.repo_id=local/x",
            "--policy.robustvla.ucb_window=10", "--policy.push_to_hub=false", f"--output_dir={tmp_path / 'out'}"]
    monkeypatch.setattr(sys, "argv", ["lerobot-train", *argv])
    monkeypatch.setattr(parser, "_config_path_args", {})
    monkeypatch.setattr(parser, "_config_yaml_overrides", {})
    main()
    cfg = seen["cfg"]
    cfg.validate()  # what lerobot-train's train() does first: loads the base config with the overrides
    assert cfg.steps == PROTOCOL_UPDATES and str(cfg.policy.pretrained_path) == str(ckpt)
    assert (cfg.peft.r if cfg.peft else None) == peft_rank
    assert cfg.policy.robustvla == RobustVLAConfig(enabled=True, ucb_window=10)
