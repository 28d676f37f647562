"""Checkpoints on the Hub, both ways: stock lerobot-train pushes them, `--policy.path=user/repo` loads them.

The network boundary is replaced, nothing else: `HfApi.create_repo` / `upload_folder` record the commit a
push would make (its files filtered as the Hub filters them), and loading reads a Hub cache laid out as
`huggingface_hub` stores snapshots, offline.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.fixtures import TRAIN_ARGS

REPO_ID = "someone/autotraces-tiny"
COMMIT = "0123456789abcdef0123456789abcdef01234567"

PUSH_WITH_LEROBOT_TRAIN = """
import shutil, sys, types
from pathlib import Path
import huggingface_hub
from huggingface_hub.utils import filter_repo_objects

commits = Path(sys.argv[1])
sys.argv = ["lerobot-train", *sys.argv[2:]]

def create_repo(self, repo_id, **kwargs):
    return types.SimpleNamespace(repo_id=repo_id)

def upload_folder(self, *, repo_id, folder_path, allow_patterns=None, ignore_patterns=None, **kwargs):
    folder = Path(folder_path)
    files = [p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()]
    target = commits / str(len(list(commits.iterdir())))
    for name in filter_repo_objects(files, allow_patterns=allow_patterns, ignore_patterns=ignore_patterns):
        (target / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(folder / name, target / name)
    url = types.SimpleNamespace(url=f"https://huggingface.co/{repo_id}")
    return types.SimpleNamespace(repo_url=url, oid="0" * 40, commit_url=url.url)

huggingface_hub.HfApi.create_repo = create_repo
huggingface_hub.HfApi.upload_folder = upload_folder
from lerobot.scripts.lerobot_train import main
main()
"""

LOAD_FROM_THE_HUB_CACHE = """
import sys, torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_pre_post_processors
from safetensors.torch import save_file
from lerobot_autotraces import AutoTracesPolicy
from tests.fixtures import inference_batch

name, root, out = sys.argv[1:4]
policy = AutoTracesPolicy.from_pretrained(name)
pre, _ = make_pre_post_processors(policy.config, pretrained_path=name)
dataset = LeRobotDataset("local/sample", root=root, delta_timestamps=resolve_delta_timestamps(
    policy.config, LeRobotDatasetMetadata("local/sample", root=root)))
prediction = policy.predict_trajectory(pre(inference_batch(dataset, [3, 11], [4, 4])))
save_file({"waypoints": prediction.waypoints.contiguous()}, out)
"""


def _python(code: str, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=Path(__file__).parents[2],
        env=dict(os.environ, HF_HUB_OFFLINE="1", **(env or {})),
    )


@pytest.fixture(scope="module")
def pushed(sample_dataset_root, tmp_path_factory):
    """(files of each recorded commit, the run's last checkpoint) of a tiny run pushed by lerobot-train."""
    base = tmp_path_factory.mktemp("hub")
    commits = base / "commits"
    commits.mkdir()
    run = _python(
        PUSH_WITH_LEROBOT_TRAIN,
        str(commits),
        "--policy.type=autotraces",
        "--policy.backbone=tiny",
        "--policy.video_frames=2",
        *TRAIN_ARGS,
        "--policy.push_to_hub=true",
        f"--policy.repo_id={REPO_ID}",
        "--dataset.repo_id=local/sample",
        f"--dataset.root={sample_dataset_root}",
        f"--output_dir={base / 'run'}",
        "--steps=2",
        "--save_freq=2",
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return sorted(commits.iterdir(), key=lambda p: int(p.name)), base / "run" / "checkpoints" / "last"


@pytest.mark.slow
def test_lerobot_train_pushes_the_checkpoint_both_processors_and_an_autotraces_card(pushed):
    commits, _ = pushed
    files = {p.relative_to(c).as_posix(): p for c in commits for p in c.rglob("*") if p.is_file()}
    assert {"model.safetensors", "config.json", "train_config.json"} <= files.keys()
    assert {"policy_preprocessor.json", "policy_postprocessor.json"} <= files.keys()
    prompt = json.loads(files["policy_preprocessor.json"].read_text())
    assert "autotraces_prompt" in [step["registry_name"] for step in prompt["steps"]]
    cards = [c / "README.md" for c in commits if (c / "README.md").is_file()]
    assert len(cards) == 1, "only the policy's commit carries a card; the processors' must not replace it"
    card = cards[0].read_text()
    assert "AutoTraces: Autoregressive Trajectory Forecasting" in card
    assert "| backbone | `tiny` |" in card and "| training dataset | `local/sample` |" in card
    assert "| stage | 2 (trajectories) |" in card and "`point`: waypoints as `<point>` tokens" in card
    assert f'AutoTracesPolicy.from_pretrained("{REPO_ID}")' in card
    assert "library_name: lerobot" in card and "- autotraces" in card
    assert json.loads(files["config.json"].read_text())["trust_remote_code"] is False


@pytest.mark.slow
def test_a_pushed_checkpoint_loads_offline_from_the_hub_cache(pushed, sample_dataset_root, tmp_path):
    commits, last = pushed
    cache = tmp_path / "hub"
    repo = cache / f"models--{REPO_ID.replace('/', '--')}"
    snapshot = repo / "snapshots" / COMMIT
    for commit in commits:
        for path in commit.rglob("*"):
            if path.is_file():
                target = snapshot / path.relative_to(commit)
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(path.read_bytes())
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text(COMMIT)

    from_hub = _python(
        LOAD_FROM_THE_HUB_CACHE, REPO_ID, sample_dataset_root, str(tmp_path / "hub.safetensors"),
        env={"HF_HUB_CACHE": str(cache)},
    )  # fmt: skip
    assert from_hub.returncode == 0, from_hub.stderr[-3000:]
    local = _python(
        LOAD_FROM_THE_HUB_CACHE, str(last / "pretrained_model"), sample_dataset_root,
        str(tmp_path / "local.safetensors"),
    )  # fmt: skip
    assert local.returncode == 0, local.stderr[-3000:]

    from safetensors.torch import load_file

    hub, here = load_file(tmp_path / "hub.safetensors"), load_file(tmp_path / "local.safetensors")
    assert hub["waypoints"].shape == (2, 4, 2)
    assert (hub["waypoints"] - here["waypoints"]).abs().max() <= 1e-6


def test_the_card_carries_the_runs_evaluation_table(tmp_path):
    from lerobot_autotraces.checkpoints.model_card import autotraces_model_card
    from lerobot_autotraces.configuration_autotraces import AutoTracesConfig

    config = AutoTracesConfig(backbone="tiny", trajectory_mode="text", repo_id=REPO_ID)
    assert "## Evaluation" not in str(autotraces_model_card(config, REPO_ID, "local/sample", tmp_path))
    (tmp_path / "eval").mkdir()
    table = "| Method | T=10 L2 (m) |\n|---|---|\n| autotraces-text | 0.9 |\n"
    (tmp_path / "eval" / "metrics.md").write_text(table)
    card = str(autotraces_model_card(config, REPO_ID, "local/sample", tmp_path))
    assert "## Evaluation" in card and "| autotraces-text | 0.9 |" in card
    assert "`text`: waypoints written as coordinates" in card
