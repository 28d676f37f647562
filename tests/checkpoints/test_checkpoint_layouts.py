"""Checkpoints saved by earlier layouts of the policy still load and give the same answers."""

import json
from pathlib import Path

import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_pre_post_processors

from lerobot_autotraces.modeling_autotraces import AutoTracesPolicy
from tests.fixtures import inference_batch, raw_batch

# Saved by tests/data/checkpoint_65ce48f/make_fixture.py on commit 65ce48f, before the policy and its network
# were split: its weights are named `vlm.*`, `point_head.*`, ... with no `model.` prefix.
BEFORE_SPLIT = Path(__file__).parents[1] / "data" / "checkpoint_65ce48f"


def test_a_checkpoint_from_before_the_network_split_loads_and_answers_as_it_did(sample_dataset_root):
    folder = BEFORE_SPLIT / "checkpoint"
    expected = json.loads((BEFORE_SPLIT / "expected.json").read_text())
    policy = AutoTracesPolicy.from_pretrained(folder)
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(folder))
    meta = LeRobotDatasetMetadata("local/sample", root=sample_dataset_root)
    dataset = LeRobotDataset(
        "local/sample",
        root=sample_dataset_root,
        delta_timestamps=resolve_delta_timestamps(policy.config, meta),
    )
    policy.eval()
    prediction = policy.predict_trajectory(
        pre(inference_batch(dataset, expected["indices"], expected["horizons"]))
    )
    assert prediction.waypoints.tolist() == expected["waypoints"]
    with torch.no_grad():
        torch.manual_seed(2)  # the preprocessor draws each training sample's horizon, as when it was saved
        losses, _ = policy(pre(raw_batch(dataset, expected["indices"])), reduction="none")
    torch.testing.assert_close(losses, torch.tensor(expected["per_sample_loss"]), rtol=1e-5, atol=1e-5)
    saved = {key for key in policy._weights_to_save()}
    assert saved and all(key.startswith("model.") for key in saved)  # saving again writes the new layout
