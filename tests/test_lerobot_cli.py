"""Stock LeRobot entry points find and train the policy (installed plugin, no extra flag)."""

import json
import os
import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent


def _train(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    return subprocess.run(
        [
            str(BIN / "lerobot-train"),
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--num_workers=0",
            "--batch_size=2",
            "--log_freq=1",
            *args,
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )


def test_plugin_is_discovered_like_lerobot_eval_does():
    code = (
        "from lerobot.utils.import_utils import register_third_party_plugins;"
        "register_third_party_plugins();"
        "from lerobot.policies.factory import get_policy_class;"
        "print(get_policy_class('autotraces').__name__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().endswith("AutoTracesPolicy")


def test_lerobot_train_runs_and_continues_from_checkpoint(sample_dataset_root, tmp_path):
    first = _train(
        "--policy.type=autotraces",
        "--policy.backbone=tiny",
        "--policy.video_frames=2",
        "--dataset.repo_id=local/sample",
        f"--dataset.root={sample_dataset_root}",
        f"--output_dir={tmp_path / 'first'}",
        "--steps=3",
        "--save_freq=3",
    )
    assert first.returncode == 0, first.stderr[-3000:]
    assert "point_loss" in first.stderr + first.stdout
    checkpoint = tmp_path / "first" / "checkpoints" / "last" / "pretrained_model"
    steps = json.loads((checkpoint / "policy_preprocessor.json").read_text())["steps"]
    assert "autotraces_prompt" in [s["registry_name"] for s in steps]

    second = _train(
        f"--policy.path={checkpoint}",
        "--dataset.repo_id=local/sample",
        f"--dataset.root={sample_dataset_root}",
        f"--output_dir={tmp_path / 'second'}",
        "--steps=2",
        "--save_freq=2",
    )
    assert second.returncode == 0, second.stderr[-3000:]
    assert (tmp_path / "second" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()
