"""Every shipped lerobot-train config parses into LeRobot's training config with the AutoTraces policy."""

from pathlib import Path

import draccus
import pytest
from lerobot.configs.train import TrainPipelineConfig

import lerobot_policy_autotraces  # noqa: F401  (registers the policy type)

CONFIGS = sorted((Path(__file__).parents[1] / "configs" / "train").glob("*.json"))
# The paper's rates for the 7B recipes; the CPU stage 2 uses the demo's short-budget rate.
LEARNING_RATES = {
    "stage1_llava_next_video_7b.json": 2e-5,
    "stage2_llava_next_video_7b.json": 2e-4,
    "stage1_smollm2_cpu.json": 2e-5,
    "stage2_smollm2_cpu.json": 1e-3,
}


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_train_config_parses(path):
    cfg = draccus.parse(TrainPipelineConfig, config_path=path, args=["--dataset.repo_id=local/x"])
    assert cfg.policy.type == "autotraces"
    assert cfg.policy.stage in (1, 2)
    assert cfg.policy.learning_rate == LEARNING_RATES[path.name]
