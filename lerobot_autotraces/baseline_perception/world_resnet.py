"""A ResNet-18 pretrained on the world's renderings: perception LeRobot's ACT and Diffusion can start from.

Both build their camera encoder as torchvision's ResNet-18 and load its weights only by a torchvision
weights name, which downloads ImageNet weights (unreachable offline); from scratch they see as little as
the embedded VLM's random tower did. This trains the same ResNet-18 on the corpus and targets the embedded
tower is pretrained on (`backbones/world_vision.py`: free distance and person flag along rays across the
frame, training families only, seeds no suite uses), read by a linear probe on the `layer4` feature map
both policies take. Deterministic for a seed; cached.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict
from pathlib import Path

import torch
import torchvision
from lerobot.utils.constants import IMAGENET_STATS
from safetensors.torch import load_file, save_file
from torch import nn

from ..backbones.world_vision import (
    COLUMNS,
    VisionPretrainingConfig,
    fit_on_corpus,
    probe_loss,
    render_corpus,
    settings_key,
    split_corpus,
)
from ..dataset_contract import IMAGE_SHAPE
from ..utils.cache_folders import cache_root, publish_folder

logger = logging.getLogger(__name__)

WORLD_RESNET_VERSION = 1  # bump whenever the architecture, corpus or targets change
WEIGHTS = "resnet18.safetensors"
REPORT = "resnet18.json"


def world_resnet_dir(config: VisionPretrainingConfig) -> Path:
    """Keyed by the settings (the corpus is rendered from them) and WORLD_RESNET_VERSION."""
    return cache_root() / f"world-resnet18-v{WORLD_RESNET_VERSION}-{settings_key(config)}"


def resnet18_trunk() -> nn.Sequential:
    """torchvision's ResNet-18 up to `layer4`, random (its `fc` and pooling are what neither policy uses)."""
    model = torchvision.models.resnet18(weights=None)
    return nn.Sequential(*list(model.children())[:-2])


TRUNK_NAMES = ("conv1", "bn1", "relu", "maxpool", "layer1", "layer2", "layer3", "layer4")


def torchvision_name(key: str) -> str:
    """A trunk key under torchvision's names: `nn.Sequential` indices (`4.0.conv1.weight`, as Diffusion
    keeps its trunk) become `layer1.0.conv1.weight`; named keys (ACT's) are already so."""
    head, rest = key.split(".", 1)
    return f"{TRUNK_NAMES[int(head)]}.{rest}" if head.isdigit() else key


class _Probe(nn.Module):
    """A linear read-out of the whole `layer4` map: ACT reads every cell of it as a token."""

    def __init__(self, cells: int):
        super().__init__()
        self.linear = nn.Linear(cells, COLUMNS * 2)

    def forward(self, feature_map: torch.Tensor) -> torch.Tensor:
        return self.linear(feature_map.flatten(1)).reshape(-1, COLUMNS, 2)


def pretrain_world_resnet(cfg: VisionPretrainingConfig) -> tuple[dict[str, torch.Tensor], dict]:
    """Train a random ResNet-18 trunk on the world corpus; its torchvision-named weights and the report.

    Frames are normalised by ImageNet's mean and std, as `lerobot-train` normalises every camera by default
    (`--dataset.use_imagenet_stats=true`).
    """
    started = time.time()
    frames, targets = render_corpus(cfg, crop_width=IMAGE_SHAPE[1])  # both policies see the whole frame
    pixels = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0
    pixels = (pixels - torch.tensor(IMAGENET_STATS["mean"])) / torch.tensor(IMAGENET_STATS["std"])
    targets_t = torch.from_numpy(targets)
    train, val = split_corpus(len(frames), cfg)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        trunk = resnet18_trunk()
        with torch.no_grad():
            cells = trunk(pixels[:1]).numel()
        probe = _Probe(cells)

    def validate() -> dict[str, float]:
        """In eval mode: ACT freezes the BatchNorm statistics, so the running ones are what counts."""
        training = trunk.training
        trunk.eval()
        with torch.no_grad():
            outputs = torch.cat([probe(trunk(pixels[val[i : i + 128]])) for i in range(0, len(val), 128)])
        trunk.train(training)
        _, depth, person = probe_loss(outputs, targets_t[val])
        return {"log_depth_l1": float(depth), "person_bce": float(person)}

    baseline = (targets_t[val][..., 0] - targets_t[train][..., 0].median()).abs().mean()
    trunk.train()
    fit_on_corpus(
        lambda batch: probe_loss(probe(trunk(pixels[batch])), targets_t[batch])[0],
        [*trunk.parameters(), *probe.parameters()],
        train,
        cfg,
        validate,
        "Pretraining ResNet-18 on world renderings",
    )
    trunk.eval()
    report = {
        "config": asdict(cfg),
        "frames": len(frames),
        "validation": validate(),
        "validation_log_depth_l1_of_the_median": float(baseline),
        "normalisation": "ImageNet mean and std (lerobot-train's default for cameras)",
        "seconds": round(time.time() - started, 1),
    }
    logger.info("ResNet-18 pretrained on world renderings: %s", json.dumps(report["validation"]))
    state = {torchvision_name(k): v.contiguous() for k, v in trunk.state_dict().items()}
    return state, report


def ensure_world_resnet(config: VisionPretrainingConfig | None = None) -> Path:
    """The cache folder of `config`'s pretrained ResNet-18, pretraining it there once when it is missing."""
    config = config or VisionPretrainingConfig()
    target = world_resnet_dir(config)
    if not (target / WEIGHTS).is_file():
        logger.info("Pretraining ResNet-18 on world renderings into %s (once)", target)
        state, report = pretrain_world_resnet(config)

        def write(tmp: Path) -> None:
            save_file(state, str(tmp / WEIGHTS))
            (tmp / REPORT).write_text(json.dumps(report, indent=2) + "\n")

        publish_folder(target, write)
    return target


def load_world_resnet(folder: Path) -> dict[str, torch.Tensor]:
    """The torchvision-named ResNet-18 trunk weights of a cache folder (safetensors: no pickle)."""
    weights = load_file(str(folder / WEIGHTS))
    if not any(k.startswith("layer4.") for k in weights):
        raise ValueError(f"{folder / WEIGHTS} holds no ResNet-18 trunk (no layer4 weights)")
    return weights
