"""Chaining stages: a run starts from another checkpoint's weights, and stale prompts are refused."""

import json
import shutil

import pytest
import torch
from lerobot.datasets import LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy, make_pre_post_processors

from lerobot_autotraces.modeling_autotraces import AutoTracesPolicy
from tests.fixtures import build, raw_batch, tiny_config


@pytest.fixture(scope="module")
def stage1_checkpoint(sample_dataset_root, tmp_path_factory):
    """A saved policy whose point head is not at its initial values."""
    policy, pre, _, _ = build(sample_dataset_root, stage=1)
    with torch.no_grad():
        for param in policy.model.point_head.parameters():
            param.add_(0.5)
    directory = tmp_path_factory.mktemp("stage1")
    policy.save_pretrained(directory)
    pre.save_pretrained(directory)
    return directory, {k: v.clone() for k, v in policy.model.point_head.state_dict().items()}


def _policy(root, **overrides):
    meta = LeRobotDatasetMetadata("local/sample", root=root)
    return make_policy(tiny_config(**overrides), ds_meta=meta)


def test_init_checkpoint_starts_from_its_weights_with_this_runs_mode(sample_dataset_root, stage1_checkpoint):
    directory, head = stage1_checkpoint
    policy = _policy(sample_dataset_root, init_checkpoint=str(directory), trajectory_mode="fixed")
    for name, value in policy.model.point_head.state_dict().items():
        assert torch.equal(value, head[name]), name
    fresh = _policy(sample_dataset_root, trajectory_mode="fixed")
    assert not torch.equal(fresh.model.point_head.state_dict()["mlp.0.weight"], head["mlp.0.weight"])


def test_init_checkpoint_with_other_modules_is_refused(sample_dataset_root, stage1_checkpoint):
    directory, _ = stage1_checkpoint
    with pytest.raises(ValueError, match=r"point_head_hidden=32 \(this run: 16\)"):
        _policy(sample_dataset_root, init_checkpoint=str(directory), point_head_hidden=16)


def test_a_chained_checkpoint_loads_without_its_init_checkpoint(
    sample_dataset_root, stage1_checkpoint, tmp_path
):
    source = tmp_path / "stage1"
    shutil.copytree(stage1_checkpoint[0], source)
    policy = _policy(sample_dataset_root, init_checkpoint=str(source))
    with torch.no_grad():
        policy.model.point_encoder.mlp[0].weight.add_(1.0)
    policy.save_pretrained(tmp_path / "stage2")
    shutil.rmtree(source)  # the Hub copy of a chained run has no access to the trainer's stage 1
    reloaded = AutoTracesPolicy.from_pretrained(tmp_path / "stage2")
    assert torch.equal(reloaded.model.point_encoder.mlp[0].weight, policy.model.point_encoder.mlp[0].weight)


def test_prompts_built_for_another_mode_are_refused(sample_dataset_root):
    policy, _, _, dataset = build(sample_dataset_root, trajectory_mode="fixed")
    meta = LeRobotDatasetMetadata("local/sample", root=sample_dataset_root)
    stale, _ = make_pre_post_processors(tiny_config(), dataset_stats=meta.stats)
    batch = stale(raw_batch(dataset, [3, 9]))
    with pytest.raises(ValueError, match=r"trajectory_mode='point' \(policy: 'fixed'\).*init_checkpoint"):
        policy.forward(batch)
    with pytest.raises(ValueError, match="trajectory_mode='point'"):
        policy.predict_trajectory(batch)


def test_a_module_setting_newer_than_the_checkpoint_is_read_as_its_default(
    sample_dataset_root, stage1_checkpoint, tmp_path
):
    source = tmp_path / "older"
    shutil.copytree(stage1_checkpoint[0], source)
    config = json.loads((source / "config.json").read_text())
    del config["point_head_input_norm"]  # as written before the setting existed
    (source / "config.json").write_text(json.dumps(config))
    policy = _policy(sample_dataset_root, init_checkpoint=str(source))
    assert torch.equal(
        policy.model.point_head.state_dict()["mlp.0.weight"], stage1_checkpoint[1]["mlp.0.weight"]
    )
    with pytest.raises(ValueError, match=r"point_head_input_norm=False \(this run: True\)"):
        _policy(sample_dataset_root, init_checkpoint=str(source), point_head_input_norm=True)
