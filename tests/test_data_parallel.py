"""Data-parallel training: stock lerobot-train under torchrun (gloo, 2 CPU processes), stages 1 and 2.

Each rank writes the trainable weights its policy ends with (the launcher script below records the
policy lerobot-train builds and saves it after `main()` returns); DDP must keep the ranks identical.
"""

import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from lerobot_autotraces.cot.annotate import run
from lerobot_autotraces.cot.configuration_annotate import AnnotateConfig, AnnotateDatasetConfig
from tests.fixtures import TRAIN_ARGS, inference_batch

RECORD_EACH_RANK = """
import os, sys
from pathlib import Path
from safetensors.torch import save_file
import lerobot_autotraces.modeling_autotraces as modeling

out, sys.argv = Path(sys.argv[1]), ["lerobot-train", *sys.argv[2:]]
built = []
init = modeling.AutoTracesPolicy.__init__

def recording_init(self, *args, **kwargs):
    init(self, *args, **kwargs)
    built.append(self)

modeling.AutoTracesPolicy.__init__ = recording_init
from lerobot.scripts.lerobot_train import main
main()
weights = {n: p.detach().contiguous() for n, p in built[-1].named_parameters() if p.requires_grad}
save_file(weights, str(out / f"rank{os.environ['RANK']}.safetensors"))
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _torchrun(tmp_path: Path, ranks_dir: Path, *args: str) -> None:
    launcher = tmp_path / "record_each_rank.py"
    launcher.write_text(RECORD_EACH_RANK)
    ranks_dir.mkdir()
    command = [
        str(Path(sys.executable).parent / "torchrun"),
        "--nproc_per_node=2",
        f"--master_port={_free_port()}",
        str(launcher),
        str(ranks_dir),
        "--policy.backbone=tiny",
        "--policy.video_frames=2",
        *TRAIN_ARGS,
        "--steps=3",
        "--save_freq=3",
        *args,
    ]
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1", PYTHONPATH=str(Path(__file__).parents[1]))
    result = subprocess.run(command, capture_output=True, text=True, timeout=900, env=env)
    log = result.stdout + result.stderr
    assert result.returncode == 0, log[-4000:]
    # Two processes in one process group (not two lone runs, which would agree by their shared seed).
    assert "Effective batch size: 2 x 2 = 4" in log, log[-4000:]


def _assert_ranks_agree(ranks_dir: Path) -> dict[str, torch.Tensor]:
    first, second = (load_file(ranks_dir / f"rank{r}.safetensors") for r in (0, 1))
    assert first.keys() == second.keys() and first
    for name, value in first.items():
        assert torch.equal(value, second[name]), name
    return first


@pytest.mark.slow
def test_two_processes_train_both_stages_and_keep_identical_weights(sample_dataset_root, tmp_path):
    root = Path(shutil.copytree(sample_dataset_root, tmp_path / "dataset"))
    run(AnnotateConfig(dataset=AnnotateDatasetConfig(root=root, repo_id="x"), progress=False))
    data = ["--dataset.repo_id=x", f"--dataset.root={root}"]

    _torchrun(
        tmp_path, tmp_path / "ranks1", "--policy.type=autotraces", "--policy.stage=1", *data,
        f"--output_dir={tmp_path / 'stage1'}",
    )  # fmt: skip
    _assert_ranks_agree(tmp_path / "ranks1")
    stage1 = tmp_path / "stage1" / "checkpoints" / "last" / "pretrained_model"

    _torchrun(
        tmp_path, tmp_path / "ranks2", f"--policy.path={stage1}", "--policy.stage=2", *data,
        f"--output_dir={tmp_path / 'stage2'}",
    )  # fmt: skip
    trained = _assert_ranks_agree(tmp_path / "ranks2")

    # The checkpoint rank 0 wrote reloads to exactly the weights both ranks hold, and it predicts.
    from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_autotraces import AutoTracesPolicy

    checkpoint = tmp_path / "stage2" / "checkpoints" / "last" / "pretrained_model"
    policy = AutoTracesPolicy.from_pretrained(checkpoint)
    policy.train()  # the unmerged weights, as training left them
    reloaded = dict(policy.named_parameters())
    for name, value in trained.items():
        assert torch.equal(reloaded[name].detach(), value), name
    policy.eval()
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    meta = LeRobotDatasetMetadata("x", root=root)
    dataset = LeRobotDataset("x", root=root, delta_timestamps=resolve_delta_timestamps(policy.config, meta))
    prediction = policy.predict_trajectory(pre(inference_batch(dataset, [3, 11], [4, 4])))
    assert prediction.waypoints.shape == (2, 4, 2) and torch.isfinite(prediction.waypoints).all()
