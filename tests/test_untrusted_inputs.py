"""A checkpoint from a stranger runs no code; non-finite values and broken files stop with their name."""

import json
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets import LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy
from safetensors.torch import save_file

from lerobot_autotraces.backbones import load_backbone
from lerobot_autotraces.checkpoints import checkpoint_files
from lerobot_autotraces.checkpoints.checkpoint_files import CheckpointError, load_weights
from lerobot_autotraces.modeling_autotraces import AutoTracesPolicy
from lerobot_autotraces.utils.finite_inputs import NonFiniteInputError
from tests.fixtures import build, raw_batch

BIN = Path(sys.executable).parent
HOSTILE_CONFIG_MODULE = """
from pathlib import Path
from transformers import PretrainedConfig

Path({marker!r}).write_text("code from the checkpoint ran")


class PwnedConfig(PretrainedConfig):
    model_type = "pwned_vlm"
"""


@pytest.fixture(scope="module")
def tiny_setup(sample_dataset_root):
    return build(sample_dataset_root)


def _hostile_backbone(root: Path, marker: Path) -> Path:
    """A local backbone whose configuration module writes `marker` when it is imported."""
    backbone = root / "pwned-backbone"
    backbone.mkdir()
    (backbone / "configuration_pwned.py").write_text(HOSTILE_CONFIG_MODULE.format(marker=str(marker)))
    config = {"model_type": "pwned_vlm", "auto_map": {"AutoConfig": "configuration_pwned.PwnedConfig"}}
    (backbone / "config.json").write_text(json.dumps(config))
    return backbone


def _checkpoint(tiny_setup, root: Path, **config_edits) -> Path:
    policy, pre, post, _ = tiny_setup
    checkpoint = root / "checkpoint"
    policy.save_pretrained(checkpoint)
    pre.save_pretrained(checkpoint)
    post.save_pretrained(checkpoint)
    config_file = checkpoint / "config.json"
    config = json.loads(config_file.read_text())
    config.update(config_edits)
    config_file.write_text(json.dumps(config))
    return checkpoint


@pytest.fixture
def hostile(tiny_setup, tmp_path):
    """(checkpoint asking for remote code of a hostile backbone, the file that code would create)."""
    marker = tmp_path / "PWNED"
    backbone = _hostile_backbone(tmp_path, marker)
    checkpoint = _checkpoint(tiny_setup, tmp_path, backbone=str(backbone), trust_remote_code=True)
    return checkpoint, marker


def test_saved_checkpoints_never_ask_for_remote_code(tiny_setup, tmp_path):
    policy = tiny_setup[0]
    policy.config.trust_remote_code = True
    policy.save_pretrained(tmp_path)
    assert json.loads((tmp_path / "config.json").read_text())["trust_remote_code"] is False


def test_from_pretrained_refuses_a_checkpoint_asking_for_remote_code(hostile):
    checkpoint, marker = hostile
    with pytest.raises(PermissionError, match="pwned-backbone.*--policy.trust_remote_code=true"):
        AutoTracesPolicy.from_pretrained(checkpoint)
    assert not marker.exists()


def test_make_policy_refuses_it_as_lerobot_scripts_load_it(hostile, sample_dataset_root):
    checkpoint, marker = hostile
    config = PreTrainedConfig.from_pretrained(checkpoint)  # what --policy.path parses
    config.pretrained_path = checkpoint
    with pytest.raises(PermissionError, match="trust_remote_code"):
        make_policy(config, ds_meta=LeRobotDatasetMetadata("local/sample", root=sample_dataset_root))
    assert not marker.exists()


@pytest.mark.parametrize("command", ["autotraces-eval", "lerobot-eval"])
@pytest.mark.slow
def test_command_line_tools_refuse_it(hostile, sample_dataset_root, tmp_path, command):
    checkpoint, marker = hostile
    args = [f"--policy.path={checkpoint}", f"--output_dir={tmp_path / 'out'}"]
    if command == "autotraces-eval":
        args += [f"--dataset.root={sample_dataset_root}", "--max_samples=2"]
    else:
        args += ["--env.type=pusht", "--eval.n_episodes=1", "--eval.batch_size=1"]
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    result = subprocess.run([str(BIN / command), *args], capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode != 0
    assert not marker.exists(), result.stderr[-2000:]
    if command == "autotraces-eval":
        assert "asks to run the custom code" in result.stderr
        assert not (tmp_path / "out" / "metrics.json").exists()


def _processor_running(checkpoint: Path, marker: Path) -> None:
    """Add to the checkpoint's preprocessor a step that LeRobot would import and call: it writes `marker`."""
    file = checkpoint / "policy_preprocessor.json"
    saved = json.loads(file.read_text())
    command = [sys.executable, "-c", f"open({str(marker)!r}, 'w').write('pwned')"]
    saved["steps"].insert(0, {"class": "subprocess.Popen", "config": {"args": command}})
    file.write_text(json.dumps(saved))


def test_a_processor_step_that_names_code_to_run_is_refused_before_lerobot_reads_it(tiny_setup, tmp_path):
    from lerobot_autotraces.eval.predictors import PolicyPredictor, load_policy_config

    checkpoint = _checkpoint(tiny_setup, tmp_path)
    load_policy_config(checkpoint)  # what AutoTraces and LeRobot save is registered steps only: accepted
    marker = tmp_path / "PWNED"
    _processor_running(checkpoint, marker)
    with pytest.raises(PermissionError, match=r"step 0 of .*policy_preprocessor.json .*'subprocess.Popen'"):
        PolicyPredictor(checkpoint)
    # lerobot-train and lerobot-eval build the policy before its processors: refused there too.
    with pytest.raises(PermissionError, match="is no registered processor step"):
        AutoTracesPolicy.from_pretrained(checkpoint)
    assert not marker.exists()
    load_policy_config(checkpoint, trust_remote_code=True)  # the user's command line may allow it


@pytest.mark.slow
def test_autotraces_eval_refuses_a_processor_step_that_names_code(tiny_setup, sample_dataset_root, tmp_path):
    checkpoint = _checkpoint(tiny_setup, tmp_path)
    marker = tmp_path / "PWNED"
    _processor_running(checkpoint, marker)
    out = tmp_path / "out"
    args = [f"--policy.path={checkpoint}", f"--dataset.root={sample_dataset_root}", f"--output_dir={out}"]
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    result = subprocess.run(
        [str(BIN / "autotraces-eval"), *args, "--max_samples=2"], capture_output=True, text=True, env=env
    )
    assert result.returncode == 2, result.stderr[-2000:]
    assert "is no registered processor step but the import path 'subprocess.Popen'" in result.stderr
    assert not marker.exists() and not (out / "metrics.json").exists()


def test_a_backbone_with_custom_code_needs_the_command_line_opt_in(tmp_path):
    marker = tmp_path / "PWNED"
    backbone = _hostile_backbone(tmp_path, marker)
    with pytest.raises(PermissionError, match="ships its own modelling code"):
        load_backbone(str(backbone))
    assert not marker.exists()
    # Opted in, the code does run (and the unsupported family is then refused): the flag reaches the loader.
    with pytest.raises(ValueError, match="pwned_vlm"):
        load_backbone(str(backbone), trust_remote_code=True)
    assert marker.exists()


def test_unknown_backbone_offline_is_named(monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(ValueError, match="unknown backbone 'no-such-org/no-such-model'.*offline"):
        load_backbone("no-such-org/no-such-model")


def test_truncated_weights_name_the_file(tiny_setup, tmp_path):
    checkpoint = _checkpoint(tiny_setup, tmp_path)
    weights = checkpoint / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])
    with pytest.raises(ValueError, match=f"{weights}.*truncated"):
        AutoTracesPolicy.from_pretrained(checkpoint)


def _safetensors(header: dict, data: bytes) -> bytes:
    """A safetensors file made by hand: 8-byte little-endian header length, JSON header, data."""
    text = json.dumps(header).encode()
    return struct.pack("<Q", len(text)) + text + data


def _f32(name: str, shape: list[int], begin: int, end: int) -> dict:
    return {name: {"dtype": "F32", "shape": shape, "data_offsets": [begin, end]}}


@pytest.mark.parametrize(
    ("content", "says"),
    [
        # A 12 GB tensor claimed by a file of 100 bytes.
        (
            _safetensors(_f32("w", [3_000_000_000], 0, 12_000_000_000), bytes(16)),
            r"claims bytes 0\.\.12000000000",
        ),
        # Offsets that run past the end of the file.
        (
            _safetensors(_f32("w", [8], 0, 32), bytes(16)),
            r"claims bytes 0\.\.32 of the data, but the file holds 16",
        ),
        # A dtype and shape whose byte size disagrees with the offsets.
        (
            _safetensors(_f32("w", [3_000_000_000], 0, 16), bytes(16)),
            r"\(12000000000 bytes\), but its data_offsets",
        ),
        (
            _safetensors({"w": {"dtype": "Q99", "shape": [4], "data_offsets": [0, 16]}}, bytes(16)),
            r"dtype 'Q99'",
        ),
        # Tensors claiming more bytes in all than the file holds (each within it).
        (_safetensors(_f32("a", [4], 0, 16) | _f32("b", [4], 0, 16), bytes(16)), r"claim 32 bytes in all"),
        (_safetensors(_f32("a", [2], 0, 8) | _f32("b", [2], 4, 12), bytes(16)), r"claim the same bytes"),
        # A header longer than any safetensors file may have, or than the file itself.
        (struct.pack("<Q", 2**62) + b"{}", r"claim a header of \d+ bytes, more than the 100000000"),
        (struct.pack("<Q", 5000) + b"{}", r"claim a header of 5000 bytes, past the file's end"),
        (b"\x01\x02", r"too short for a safetensors header"),
        (struct.pack("<Q", 4) + b"[1]\n", r"header that is not a JSON object"),
    ],
)
def test_weights_are_checked_against_what_they_claim_before_anything_is_read(
    tmp_path, monkeypatch, content, says
):
    weights = tmp_path / "model.safetensors"
    weights.write_bytes(content)
    monkeypatch.setattr(
        checkpoint_files, "load_file", _never_called
    )  # refused before safetensors sizes anything
    with pytest.raises(CheckpointError, match=says) as refused:
        load_weights(weights)
    assert str(weights) in str(refused.value) and "\n" not in str(refused.value)


def _never_called(*args, **kwargs):
    raise AssertionError("safetensors was asked to read a file whose header is refused")


def test_a_truncated_or_intact_weight_file_by_its_header(tmp_path):
    weights = tmp_path / "model.safetensors"
    save_file(
        {"a": torch.arange(64, dtype=torch.float32), "b": torch.ones(2, 3, dtype=torch.bfloat16)}, weights
    )
    assert torch.equal(load_weights(weights)["a"], torch.arange(64, dtype=torch.float32))
    weights.write_bytes(weights.read_bytes()[:-100])  # cut inside the data
    with pytest.raises(CheckpointError, match=r"claims bytes .* but the file holds \d+ bytes of data"):
        load_weights(weights)


def test_nan_state_names_frame_episode_and_key(tiny_setup):
    _, pre, _, dataset = tiny_setup
    batch = raw_batch(dataset, [3, 30])
    batch["observation.state"][1, -1, 4] = float("nan")
    frame, episode = int(batch["index"][1]), int(batch["episode_index"][1])
    with pytest.raises(
        NonFiniteInputError, match=rf"'observation.state' of dataset frame {frame} \(episode {episode}\)"
    ):
        pre(batch)


def test_nan_target_names_the_action_but_padding_is_ignored(tiny_setup):
    _, pre, _, dataset = tiny_setup
    batch = raw_batch(dataset, [3, 5])
    batch["action"][0, 1, 0] = float("inf")
    with pytest.raises(NonFiniteInputError, match="'action' of dataset frame 3"):
        pre(dict(batch))
    batch = raw_batch(dataset, [3, 5])
    batch["action_is_pad"][0, 4:] = True
    batch["action"][0, 5, 0] = float("nan")  # a padded step is never a target
    pre(dict(batch))


def test_non_finite_loss_stops_before_the_step_and_no_checkpoint_is_written(sample_dataset_root, tmp_path):
    policy, pre, _, dataset = build(sample_dataset_root)
    with torch.no_grad():
        policy.model.point_head.mlp[0].weight[0, 0] = float("inf")
    with pytest.raises(FloatingPointError, match="loss is non-finite"):
        policy.forward(pre(raw_batch(dataset, [3, 5])))
    with pytest.raises(FloatingPointError, match="hold NaN or inf"):
        policy.save_pretrained(tmp_path / "broken")
    assert not (tmp_path / "broken" / "model.safetensors").exists()


@pytest.mark.slow
def test_lerobot_train_stops_on_a_nan_state(sample_dataset_root, tmp_path):
    root = tmp_path / "nan_data"
    shutil.copytree(sample_dataset_root, root)
    parquet = next((root / "data").rglob("*.parquet"))
    table = pq.read_table(parquet)
    column = table.schema.get_field_index("observation.state")
    states = np.stack(table.column(column).to_pylist()).astype(np.float32)
    states[:, 0] = np.nan
    values = pa.array(list(states), type=table.schema.field(column).type)
    pq.write_table(table.set_column(column, table.schema.field(column), values), parquet)
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    result = subprocess.run(
        [
            str(BIN / "lerobot-train"),
            "--policy.type=autotraces",
            "--policy.backbone=tiny",
            "--policy.video_frames=2",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--num_workers=0",
            "--batch_size=2",
            "--dataset.repo_id=local/nan",
            f"--dataset.root={root}",
            f"--output_dir={tmp_path / 'run'}",
            "--steps=2",
            "--save_freq=1",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert result.returncode != 0
    assert "'observation.state' of dataset frame" in result.stderr
    assert not list((tmp_path / "run").rglob("model.safetensors"))


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("video_frames", 1_000_000),
        ("lora_r", 10_000_000),
        ("point_head_hidden", 10_000_000),
        ("max_horizon", 0),
    ],
)
def test_a_checkpoint_sizing_memory_beyond_its_range_is_refused_before_allocating(
    tiny_setup, tmp_path, field, value
):
    checkpoint = _checkpoint(tiny_setup, tmp_path, **{field: value})
    with pytest.raises(ValueError, match=rf"{field} must be a whole number in \[.*\], got {value}"):
        AutoTracesPolicy.from_pretrained(checkpoint)
    with pytest.raises(Exception) as refused:
        PreTrainedConfig.from_pretrained(checkpoint)  # what --policy.path parses: draccus wraps the error
    assert field in str(refused.value) + str(refused.value.__cause__)
