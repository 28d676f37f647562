"""Annotate with the geometric backend, train stage 1 on the rationales with stock lerobot-train, then
continue into stage 2 from that checkpoint, then generate a rationale with the stage-1 policy."""

import json
import re
import shutil
from pathlib import Path

import pytest
import torch
from lerobot.datasets import LeRobotDataset
from lerobot.policies.factory import make_pre_post_processors
from lerobot.processor import TransitionKey
from lerobot.processor.converters import create_transition

from lerobot_autotraces import AutoTracesPolicy
from lerobot_autotraces.cot.annotate import run
from lerobot_autotraces.cot.configuration_annotate import AnnotateConfig, AnnotateDatasetConfig
from lerobot_autotraces.processor_autotraces import RATIONALE_KEY, AutoTracesRationaleStep
from lerobot_autotraces.prompting.rationale import load_rationale_table
from tests.fixtures import inference_batch, lerobot_train


def _train(*args: str, env: dict[str, str] | None = None) -> str:
    """Two steps of stock lerobot-train, logging every step; returns its log."""
    result = lerobot_train("--log_freq=1", "--steps=2", "--save_freq=2", *args, env=env)
    return result.stdout + result.stderr


@pytest.mark.slow
def test_stage1_trains_on_annotated_rationales_and_stage2_starts_from_it(sample_dataset_root, tmp_path):
    root = Path(shutil.copytree(sample_dataset_root, tmp_path / "dataset"))
    report = run(AnnotateConfig(dataset=AnnotateDatasetConfig(root=root, repo_id="x"), progress=False))
    assert report["done"] == report["samples"] == 72 and not report["failed"]
    assert LeRobotDataset("x", root=root).meta.has_language_columns
    table = load_rationale_table(root, "cot")
    assert sorted(table) == list(range(72))

    # The step of the policy's preprocessor finds each batch sample's rationale by frame index.
    step = AutoTracesRationaleStep(dataset_root=str(root))
    out = step(create_transition(complementary_data={"index": torch.tensor([5, 40]), "task": ["go"] * 2}))
    assert out[TransitionKey.COMPLEMENTARY_DATA][RATIONALE_KEY] == [table[5], table[40]]

    # Stage 1 raises on any batch sample without a rationale (skip_missing_rationale is false), so a
    # finished run means every batch carried rationales; its loss is the rationale cross-entropy.
    stage1 = tmp_path / "stage1"
    log = _train(
        "--policy.type=autotraces",
        "--policy.backbone=tiny",
        "--policy.video_frames=2",
        "--policy.stage=1",
        "--dataset.repo_id=x",
        f"--dataset.root={root}",
        f"--output_dir={stage1}",
    )
    text_losses = [float(v) for v in re.findall(r"text_loss:([0-9.]+)", log)]
    assert text_losses and all(loss > 0 for loss in text_losses)
    assert all(float(v) == 0 for v in re.findall(r"point_loss:([0-9.]+)", log))
    checkpoint = stage1 / "checkpoints" / "last" / "pretrained_model"
    steps = json.loads((checkpoint / "policy_preprocessor.json").read_text())["steps"]
    rationale_step = next(s for s in steps if s["registry_name"] == "autotraces_rationale")
    assert rationale_step["config"]["dataset_root"] == str(root)

    stage2 = tmp_path / "stage2"
    log = _train(
        f"--policy.path={checkpoint}",
        "--policy.stage=2",
        "--dataset.repo_id=x",
        f"--dataset.root={root}",
        f"--output_dir={stage2}",
    )
    assert re.search(r"point_loss:[0-9.]*[1-9]", log)
    continued = stage2 / "checkpoints" / "last" / "pretrained_model"
    assert json.loads((continued / "config.json").read_text())["stage"] == 2

    # The stage-1 policy writes a rationale from an observation (history, goal and frames only).
    policy = AutoTracesPolicy.from_pretrained(checkpoint)
    policy.config.max_rationale_tokens = 16
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    dataset = LeRobotDataset("x", root=root, delta_timestamps={"observation.images.front": [-1.0, 0.0]})
    texts = policy.generate_rationale(pre(inference_batch(dataset, [10], [4])))
    assert len(texts) == 1 and isinstance(texts[0], str)


@pytest.mark.slow
def test_stage1_reads_the_rationales_of_a_dataset_in_the_hub_cache(sample_dataset_root, tmp_path):
    """`--dataset.repo_id` (and the revision) with no root, offline: LeRobot finds the dataset in its Hub
    snapshot cache ($HF_LEROBOT_HOME/hub, laid out as huggingface_hub stores it), and stage 1 finds its
    rationales there."""
    annotated = Path(shutil.copytree(sample_dataset_root, tmp_path / "annotated"))
    run(AnnotateConfig(dataset=AnnotateDatasetConfig(root=annotated, repo_id="x"), progress=False))
    home = tmp_path / "lerobot_home"
    repo = home / "hub" / "datasets--someone--walks"
    commit = "0123456789abcdef0123456789abcdef01234567"
    shutil.copytree(annotated, repo / "snapshots" / commit)
    (repo / "refs").mkdir()
    (repo / "refs" / "main").write_text(commit)
    log = _train(
        "--policy.type=autotraces",
        "--policy.backbone=tiny",
        "--policy.video_frames=2",
        "--policy.stage=1",
        "--dataset.repo_id=someone/walks",
        "--dataset.revision=main",  # offline, LeRobot resolves a version tag only over the network
        f"--output_dir={tmp_path / 'stage1'}",
        env={"HF_LEROBOT_HOME": str(home)},
    )
    assert all(float(v) > 0 for v in re.findall(r"text_loss:([0-9.]+)", log))  # every batch had rationales
    saved = tmp_path / "stage1" / "checkpoints" / "last" / "pretrained_model" / "policy_preprocessor.json"
    step = next(
        s for s in json.loads(saved.read_text())["steps"] if s["registry_name"] == "autotraces_rationale"
    )
    assert step["config"]["dataset_root"] == str((repo / "snapshots" / commit).resolve())
