import ast
import json
import logging
import shutil
from pathlib import Path

import pytest
import torch

from lerobot_autotraces import dataset_contract
from lerobot_autotraces.backbones import load_backbone
from lerobot_autotraces.dataset_contract import NAVIGATION_METADATA
from lerobot_autotraces.model.tokenization import add_trajectory_tokens, fit_embeddings_to_tokenizer
from tests.fixtures import build, raw_batch


def test_dataset_without_navigation_metadata_trains_with_a_warning(sample_dataset_root, tmp_path, caplog):
    root = tmp_path / "bare"
    shutil.copytree(sample_dataset_root, root)
    (root / NAVIGATION_METADATA).unlink()
    with caplog.at_level(logging.WARNING):
        policy, pre, _, dataset = build(str(root))
    assert "navigation.json" in caplog.text
    assert policy.config.history_length == 8 and policy.config.dataset_fps == 1.0
    loss, _ = policy.forward(pre(raw_batch(dataset, [5, 6])))
    assert torch.isfinite(loss)


def test_metadata_that_contradicts_the_features_is_refused(sample_dataset_root, tmp_path):
    root = tmp_path / "wrong"
    shutil.copytree(sample_dataset_root, root)
    meta = json.loads((root / NAVIGATION_METADATA).read_text())
    (root / NAVIGATION_METADATA).write_text(json.dumps({**meta, "history_length": 5}))
    with pytest.raises(ValueError, match="history_length=5"):
        build(str(root))


def test_embeddings_grow_only_when_the_tokenizer_outgrows_them():
    backbone = load_backbone("tiny")
    tokenizer, model = backbone.processor.tokenizer, backbone.model
    model.resize_token_embeddings(len(tokenizer) + 8)
    rows = model.get_input_embeddings().weight.shape[0]
    ids = add_trajectory_tokens(tokenizer)
    fit_embeddings_to_tokenizer(model, tokenizer)
    assert model.get_input_embeddings().weight.shape[0] == rows
    assert max(ids.as_list()) < rows
    assert add_trajectory_tokens(tokenizer) == ids


def test_peft_cli_points_to_the_policy_options(sample_dataset_root):
    policy, *_ = build(sample_dataset_root)
    with pytest.raises(ValueError, match="--policy.lora_r"):
        policy.wrap_with_peft(peft_cli_overrides={"r": 8})


def test_a_goal_no_further_than_the_horizon_is_warned_about(sample_dataset_root, tmp_path, caplog):
    root = tmp_path / "near_goal"
    shutil.copytree(sample_dataset_root, root)
    meta = json.loads((root / NAVIGATION_METADATA).read_text())
    assert meta["goal_horizon_steps"] > 8  # the default goal (30 s) is a destination
    (root / NAVIGATION_METADATA).write_text(
        json.dumps({**meta, "goal_horizon_steps": 5, "goal_horizon_s": 5})
    )
    with caplog.at_level(logging.WARNING):
        build(str(root))
    assert "goal lies 5 steps ahead" in caplog.text and "T=5" in caplog.text


def test_the_contract_module_imports_nothing_of_the_project():
    """Every part may depend on the contract because it depends on no part."""
    source = Path(dataset_contract.__file__).read_text()
    imported = [
        node.module if isinstance(node, ast.ImportFrom) else alias.name
        for node in ast.walk(ast.parse(source))
        if isinstance(node, ast.Import | ast.ImportFrom)
        for alias in node.names
    ]
    project = [
        name
        for name in imported
        if name is None or name.split(".")[0] in ("lerobot_autotraces", "conversion")
    ]
    assert not project and all(
        node.level == 0 for node in ast.walk(ast.parse(source)) if isinstance(node, ast.ImportFrom)
    )
