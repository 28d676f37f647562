"""Every shipped lerobot-train config parses into LeRobot's training config with the AutoTraces policy."""

from pathlib import Path

import draccus
import pytest
from lerobot.configs.train import TrainPipelineConfig

import lerobot_autotraces  # noqa: F401  (registers the policy type)

CONFIGS = sorted((Path(__file__).parents[1] / "configs" / "train").glob("*.json"))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_train_config_parses(path):
    cfg = draccus.parse(TrainPipelineConfig, config_path=path, args=["--dataset.repo_id=local/x"])
    assert cfg.policy.type == "autotraces"
    assert cfg.policy.stage in (1, 2)
    assert cfg.policy.learning_rate == (2e-5 if cfg.policy.stage == 1 else 2e-4)
