"""Stock LeRobot entry points find and train the policy (installed plugin, no extra flag)."""

import json
import subprocess
import sys

import pytest

from tests.fixtures import lerobot_train


@pytest.mark.slow
def test_plugin_is_discovered_like_lerobot_eval_does():
    code = (
        "from lerobot.utils.import_utils import register_third_party_plugins;"
        "register_third_party_plugins();"
        "from lerobot.policies.factory import get_policy_class;"
        "print(get_policy_class('autotraces').__name__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().endswith("AutoTracesPolicy")


@pytest.mark.slow
def test_lerobot_train_runs_and_continues_from_checkpoint(sample_dataset_root, tmp_path):
    first = lerobot_train(
        "--policy.type=autotraces",
        "--policy.backbone=tiny",
        "--policy.video_frames=2",
        "--dataset.repo_id=local/sample",
        f"--dataset.root={sample_dataset_root}",
        f"--output_dir={tmp_path / 'first'}",
        "--log_freq=1",
        "--steps=3",
        "--save_freq=3",
    )
    assert "point_loss" in first.stderr + first.stdout
    checkpoint = tmp_path / "first" / "checkpoints" / "last" / "pretrained_model"
    steps = json.loads((checkpoint / "policy_preprocessor.json").read_text())["steps"]
    assert "autotraces_prompt" in [s["registry_name"] for s in steps]

    lerobot_train(
        f"--policy.path={checkpoint}",
        "--dataset.repo_id=local/sample",
        f"--dataset.root={sample_dataset_root}",
        f"--output_dir={tmp_path / 'second'}",
        "--steps=2",
        "--save_freq=2",
    )
    assert (tmp_path / "second" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()


@pytest.mark.slow
def test_a_stage_chained_with_another_mode_builds_its_own_prompts(sample_dataset_root, tmp_path):
    data = ["--dataset.repo_id=local/sample", f"--dataset.root={sample_dataset_root}"]
    tiny = ["--policy.backbone=tiny", "--policy.video_frames=2"]
    lerobot_train(
        "--policy.type=autotraces", *tiny, *data, f"--output_dir={tmp_path / 'point'}", "--steps=1",
        "--save_freq=1",
    )  # fmt: skip
    checkpoint = tmp_path / "point" / "checkpoints" / "last" / "pretrained_model"

    # --policy.path keeps the checkpoint's preprocessor: its `point` prompts are refused, by name.
    kept = lerobot_train(
        f"--policy.path={checkpoint}", "--policy.stage=2", "--policy.trajectory_mode=fixed", *data,
        f"--output_dir={tmp_path / 'kept'}", "--steps=1", "--save_freq=1", check=False,
    )  # fmt: skip
    assert kept.returncode != 0
    assert "trajectory_mode='point' (policy: 'fixed')" in kept.stderr

    chained = lerobot_train(
        "--policy.type=autotraces", "--policy.stage=2", "--policy.trajectory_mode=fixed", *tiny,
        f"--policy.init_checkpoint={checkpoint}", *data,
        f"--output_dir={tmp_path / 'fixed'}", "--steps=2", "--save_freq=2",
    )  # fmt: skip
    assert f"starts from the weights of {checkpoint}" in chained.stderr
    saved = tmp_path / "fixed" / "checkpoints" / "last" / "pretrained_model" / "policy_preprocessor.json"
    steps = json.loads(saved.read_text())["steps"]
    prompt = next(s for s in steps if s["registry_name"] == "autotraces_prompt")
    assert prompt["config"]["trajectory_mode"] == "fixed"
