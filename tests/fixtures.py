"""What many tests share: tiny policies and real dataset batches, stock LeRobot command lines, refusals,
episode-end checks of written datasets, tiny hub-style backbones and navigation samples.

Import from here as `from tests.fixtures import ...`; pytest fixtures live in conftest.py.
"""

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.utils.collate import lerobot_collate_fn
from transformers import (
    CLIPVisionConfig,
    LlavaOnevisionConfig,
    LlavaOnevisionForConditionalGeneration,
    LlavaOnevisionImageProcessor,
    LlavaOnevisionProcessor,
    LlavaOnevisionVideoProcessor,
    Qwen2Config,
)

from conversion.merge import EPISODE_SOURCES
from conversion.recording import Recording
from lerobot_autotraces import AutoTracesConfig
from lerobot_autotraces.backbones import tiny as tiny_module
from lerobot_autotraces.backbones.llava import MEDIA_TOKENS
from lerobot_autotraces.cot.samples import NavigationSample
from lerobot_autotraces.dataset_contract import to_frame
from lerobot_autotraces.geometry import compose_actions

# ----- Build a tiny AutoTraces policy, its processors and real dataset batches the way lerobot-train does.

TINY = dict(
    backbone="tiny",
    device="cpu",
    push_to_hub=False,
    video_frames=2,
    lora_r=4,
    lora_alpha=8,
    lora_dropout=0.0,
    point_encoder_hidden=32,
    point_head_hidden=32,
    max_horizon=8,
    train_horizon_range=(2, 5),
    inference_horizon=4,
)


# A tiny ACT for stock lerobot-train runs: no pretrained ResNet (offline), chunks of 10, small layers.
TINY_ACT_ARGS = [
    "--policy.type=act",
    "--policy.pretrained_backbone_weights=null",
    "--policy.chunk_size=10",
    "--policy.n_action_steps=10",
    "--policy.dim_model=64",
    "--policy.n_encoder_layers=1",
    "--policy.n_decoder_layers=1",
    "--policy.dim_feedforward=128",
]


def tiny_config(**overrides) -> AutoTracesConfig:
    return AutoTracesConfig(**{**TINY, **overrides})


def build(root: str, **overrides):
    """(policy, preprocessor, postprocessor, dataset) for a tiny config on the dataset at `root`."""
    cfg = tiny_config(**overrides)
    meta = LeRobotDatasetMetadata("local/sample", root=root)
    policy = make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    dataset = LeRobotDataset("local/sample", root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    return policy, pre, post, dataset


def raw_batch(dataset, indices, extra: dict | None = None) -> dict:
    samples = [dict(dataset[i], **(extra or {})) for i in indices]
    return lerobot_collate_fn(samples)


def inference_batch(dataset, indices, horizons) -> dict:
    """A batch as a deployed robot would send it: observations and task, no action."""
    batch = raw_batch(dataset, indices)
    keep = {k: v for k, v in batch.items() if k.startswith("observation.") or k == "task"}
    keep["info"] = {"horizon": torch.tensor(horizons)}
    return keep


def overfit(policy, pre, dataset, indices, steps=60, lr=3e-3):
    """A few optimiser steps on one batch so that greedy decoding emits `<point>` structure."""
    policy.train()
    optimizer = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=lr)
    raw = raw_batch(dataset, indices)
    for _ in range(steps):
        loss, _ = policy.forward(pre(dict(raw)))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    policy.eval()


# ----- Stock LeRobot command lines as a user runs them: the installed entry points, offline, on the CPU.

BIN = Path(sys.executable).parent
# What every test run of lerobot-train passes (a later flag of the same name wins).
TRAIN_ARGS = ("--policy.device=cpu", "--policy.push_to_hub=false", "--num_workers=0", "--batch_size=2")


def run_cli(
    tool: str, *args: str, timeout: int = 600, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """An installed LeRobot (or AutoTraces) command, offline, its output captured; `env` adds variables."""
    env = dict(os.environ, HF_HUB_OFFLINE="1", **(env or {}))
    return subprocess.run([str(BIN / tool), *args], capture_output=True, text=True, env=env, timeout=timeout)


def lerobot_train(
    *args: str, check: bool = True, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """Stock lerobot-train with TRAIN_ARGS; with `check`, a failure fails the test with the log's tail."""
    result = run_cli("lerobot-train", *TRAIN_ARGS, *args, env=env)
    if check:
        assert result.returncode == 0, (result.stdout + result.stderr)[-4000:]
    return result


def train_checkpoint(output_dir: Path, *args: str) -> Path:
    """Two steps of lerobot-train into `output_dir`; the last checkpoint's pretrained_model folder."""
    lerobot_train(*args, "--steps=2", "--save_freq=2", f"--output_dir={output_dir}")
    return output_dir / "checkpoints" / "last" / "pretrained_model"


# ----- How the `autotraces-*` commands refuse bad input: one line on stderr, exit status 2.


def refusal(capsys, main, *args) -> str:
    """Run `main(*args)`, which must refuse; returns the one line it printed."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main(*args)
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines, "the command refused without saying why"
    return lines[-1]


# ----- Checks of written datasets against the contract's episode ends: every `action` is a real motion.


def episodes(root: Path | str) -> dict[int, dict[str, np.ndarray]]:
    """Per episode, its rows of state, action and pose, in frame order."""
    keys = ["observation.state", "action", "pose", "episode_index", "frame_index"]
    data = LeRobotDataset("local/check", root=root).hf_dataset.select_columns(keys).with_format("numpy")[:]
    out = {}
    for episode in np.unique(data["episode_index"]):
        rows = np.flatnonzero(data["episode_index"] == episode)
        rows = rows[np.argsort(data["frame_index"][rows])]
        out[int(episode)] = {key: np.asarray(data[key][rows], dtype=np.float64) for key in keys[:3]}
    return out


def episode_sources(root: Path | str) -> list[dict]:
    """The converters' meta/episode_sources.jsonl, one dict per episode in episode order."""
    return [json.loads(line) for line in (Path(root) / EPISODE_SOURCES).read_text().splitlines()]


def _angle(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * a))


def assert_actions_reach_next_poses(
    root: Path | str, final_pose_of: Callable[[int], np.ndarray], atol: float = 1e-4
) -> int:
    """Composing action t from pose t gives pose t+1 for every frame, and each episode's last frame reaches
    `final_pose_of(episode)` (its dropped final pose, (x, y, yaw) from the raw data); the last frame's
    goal is that pose too. Returns the number of frames checked."""
    checked = 0
    for episode, data in episodes(root).items():
        poses, actions, states = data["pose"], data["action"], data["observation.state"]
        final = np.asarray(final_pose_of(episode), dtype=np.float64)
        following = np.concatenate([poses[1:], final[None]])
        cos, sin = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        stepped = np.stack(
            [
                poses[:, 0] + cos * actions[:, 0] - sin * actions[:, 1],
                poses[:, 1] + sin * actions[:, 0] + cos * actions[:, 1],
                poses[:, 2] + actions[:, 2],
            ],
            axis=-1,
        )
        np.testing.assert_allclose(stepped[:, :2], following[:, :2], atol=atol, err_msg=f"episode {episode}")
        assert np.abs(_angle(stepped[:, 2] - following[:, 2])).max() < atol, f"episode {episode} yaw"
        # The whole episode: its composed actions, seen from its first pose, visit every later pose.
        chain = compose_actions(torch.from_numpy(actions))[:, :2].numpy()
        np.testing.assert_allclose(chain, to_frame(following[:, :2], poses[0]), atol=10 * atol)
        np.testing.assert_allclose(states[-1, -2:], actions[-1, :2], atol=atol)  # the goal: the final pose
        assert (np.linalg.norm(actions[:, :2], axis=1) > 0).all(), f"episode {episode}: a zero action"
        checked += len(actions)
    return checked


def interpolate_pose(times: np.ndarray, poses: np.ndarray, at: float) -> np.ndarray:
    """The raw odometry (x, y, yaw) at time `at`, linear (yaw along the shorter arc)."""
    order = np.argsort(times)
    times, poses = times[order], poses[order]
    yaw = np.unwrap(poses[:, 2])
    return np.array(
        [np.interp(at, times, poses[:, 0]), np.interp(at, times, poses[:, 1]), np.interp(at, times, yaw)]
    )


def final_poses(root: Path | str, pose_at: Callable[[str, float], np.ndarray]) -> Callable[[int], np.ndarray]:
    """Each converted episode's dropped final pose: `pose_at(recording, end_s)` from its raw data."""
    ends = {e["episode_index"]: (e["recording"], e["end_s"]) for e in episode_sources(root)}
    return lambda episode: pose_at(*ends[episode])


def raw_odometry(recordings: dict[str, Recording]) -> Callable[[str, float], np.ndarray]:
    """`pose_at` for `final_poses` from the readers' own odometry streams (read once each)."""
    streams = {name: recording.read_streams() for name, recording in recordings.items()}
    return lambda name, at: interpolate_pose(streams[name].pose_times, streams[name].poses, at)


# ----- Tiny hub-style backbone folders of the other supported families, saved as on the Hub

CHATML_TOKENS = ("<|im_start|>", "<|im_end|>")
# LLaVA-OneVision's chat template (ChatML), as transformers' conversion script writes it.
_PARTS = "{% for content in message['content'] | selectattr('type', 'equalto', '"
ONEVISION_CHAT_TEMPLATE = (
    "{% for message in messages %}{{'<|im_start|>' + message['role'] + '\\n'}}"
    f"{_PARTS}image') %}}{{{{ '<image>\\n' }}}}{{% endfor %}}"
    f"{_PARTS}video') %}}{{{{ '<video>\\n' }}}}{{% endfor %}}"
    f"{_PARTS}text') %}}{{{{ content['text'] }}}}{{% endfor %}}"
    "{{'<|im_end|>' + '\\n'}}{% endfor %}"
    "{% if add_generation_prompt %}{{ '<|im_start|>assistant\\n' }}{% endif %}"
)


def save_tiny_onevision(folder: Path, chat_template: str | None = None) -> Path:
    """A random LLaVA-OneVision (Qwen2 language model) with the tiny tokenizer, saved to `folder`."""
    tokenizer = tiny_module.tiny_tokenizer()
    tokenizer.add_tokens([*MEDIA_TOKENS, *CHATML_TOKENS], special_tokens=True)  # Qwen2's has these
    size = {"height": 56, "width": 56}
    processor = LlavaOnevisionProcessor(
        image_processor=LlavaOnevisionImageProcessor(size=size, image_grid_pinpoints=[[56, 56]]),
        tokenizer=tokenizer,
        video_processor=LlavaOnevisionVideoProcessor(size=size),
        num_image_tokens=16,
        vision_feature_select_strategy="default",
        chat_template=chat_template,
    )
    text = Qwen2Config(hidden_size=64, intermediate_size=128, num_hidden_layers=2, num_attention_heads=4)
    text.vocab_size, text.num_key_value_heads = len(tokenizer), 2
    config = LlavaOnevisionConfig(
        vision_config=CLIPVisionConfig(**tiny_module.VISION_CONFIG),
        text_config=text,
        video_token_index=processor.video_token_id,
        image_token_index=processor.image_token_id,
        vision_feature_layer=-2,
        vision_feature_select_strategy="default",
        image_grid_pinpoints=[[56, 56]],
    )
    LlavaOnevisionForConditionalGeneration(config).save_pretrained(folder)
    processor.save_pretrained(folder)
    return folder


# ----- Navigation samples for the rationale tests


def navigation_sample(future: np.ndarray, goal=None) -> NavigationSample:
    history = np.stack([np.linspace(-8, -1, 8), np.zeros(8)], axis=1)
    goal = future[-1] if goal is None and len(future) else np.zeros(2) if goal is None else np.asarray(goal)
    return NavigationSample(0, 0, 10, history, goal, future, 1.0)


STRAIGHT = np.stack([np.arange(1, 11, dtype=float), np.zeros(10)], axis=1)
_ARC = np.arange(1, 11, dtype=float)
LEFT_TURN = np.stack([5 * np.sin(_ARC / 5), 5 * (1 - np.cos(_ARC / 5))], axis=1)
