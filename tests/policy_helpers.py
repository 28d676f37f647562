"""Build a tiny AutoTraces policy, its processors and real dataset batches the way lerobot-train does."""

import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.utils.collate import lerobot_collate_fn

from lerobot_autotraces import AutoTracesConfig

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
